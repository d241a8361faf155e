/* mtj_ctrl: a controller node for mtjsim's plant (Example 1, the 2-link arm) over SocketCAN, written from
 * docs/interface.md alone: classical CAN, E2E profile 2, the SecOC-style authenticator (tag frames + authenticator
 * frames, AES-128-CMAC or HMAC-SHA256 from libcrypto), lockstep with resends, realtime, heartbeats, start-up and
 * end, the interface version. Received frames are treated as hostile: every refusal is counted, none crashes it.
 * Build: make; run: ./mtj_ctrl --help. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <math.h>
#include <net/if.h>
#include <openssl/core_names.h>
#include <openssl/evp.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

/* ---- the interface (docs/interface.md) ------------------------------------------------------------------- */
enum { ID_AUTH_TAG_PLANT = 0x07F, ID_SYNC = 0x080, ID_SENSOR = 0x100, ID_AUTH_PLANT = 0x1F0,
       ID_AUTH_TAG_CTRL = 0x1FF, ID_COMMAND = 0x200, ID_AUTH_CTRL = 0x2F0, ID_TAG_PLANT_STATUS = 0x6FE,
       ID_TAG_CTRL_STATUS = 0x6FF, ID_PLANT_STATUS = 0x700, ID_CTRL_STATUS = 0x701, ID_AUTH_PLANT_STATUS = 0x702,
       ID_AUTH_CTRL_STATUS = 0x703 };
enum { DID_SYNC = 0x10, DID_SENSOR = 0x20, DID_COMMAND = 0x40, DID_PLANT_STATUS = 0x70, DID_CTRL_STATUS = 0x71 };
enum { ST_INIT, ST_READY, ST_RUNNING, ST_DONE, ST_FAULT, ST_STOPPED };
enum { F_NONE, F_WATCHDOG, F_SENSORS_STALE, F_SENSOR_RANGE, F_PLANT_ERROR, F_INTERNAL, F_NO_COMMAND,
       F_SENSOR_STUCK, F_VERSION_MISMATCH, F_KEY_MISMATCH, F_STARTUP_TIMEOUT, F_MAX = F_STARTUP_TIMEOUT };
#define INTERFACE_VERSION 1
#define NQ 2               /* the 2-link arm: nq = nv = 2, one coordinate per sensor frame, both torques in one */
#define K_SENS 2
#define M_CMD 1
#define TAU_FULL 8388607.0 /* 2^23 - 1 */
#define Q_SCALE 1e-6
#define QD_SCALE 1e-4
#define HB_S 0.1
#define AFTER_LAST_S 2.0
#define CLAIM_SILENCE_S 1.0
#define VERSION_WAIT_S 1.0
#define KEY_MISMATCH_FAILURES 3

typedef struct { uint32_t id; uint8_t len; uint8_t d[8]; } frame_t;

/* ---- options ---------------------------------------------------------------------------------------------- */
static struct {
    const char *channel, *key_file, *out, *mode, *law, *mac;
    int auth, scope_all, version, selftest;
    double dt, duration, startup_timeout, cmd_timeout, stale_timeout, rt_phase, omega, l1, l2;
    double kp[2], kd[2], e_max[2], edot_max[2], tau_range[2], mass[2], com[2];
    long ticks, drop_answer;
} opt = { "vcan0", NULL, "ticks.csv", "lockstep", "tj", "aes-cmac", 1, 1, INTERFACE_VERSION, 0,
          0.01, 10.0, 60.0, 20.0, 1.0, 0.25, 1.0, 1.0, 1.0,
          {30, 30}, {60, 60}, {1000, 1000}, {1000, 1000}, {1000, 1000}, {4, 3}, {0.5, 0.5}, 0, -1 };

/* ---- small helpers ---------------------------------------------------------------------------------------- */
static double now_s(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + t.tv_nsec * 1e-9; }
static void sleep_until(double t) {
    struct timespec ts; double s = floor(t); ts.tv_sec = (time_t)s; ts.tv_nsec = (long)((t - s) * 1e9);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {}
}
static uint64_t get_bits(const uint8_t *d, int start, int len) { /* little endian signal of an 8-byte payload */
    uint64_t p = 0;
    for (int i = 7; i >= 0; i--) p = (p << 8) | d[i];
    return (p >> start) & (len == 64 ? ~0ULL : ((1ULL << len) - 1));
}
static void put_bits(uint8_t *d, int start, int len, uint64_t v) {
    uint64_t p = 0, m = (len == 64 ? ~0ULL : ((1ULL << len) - 1)) << start;
    for (int i = 7; i >= 0; i--) p = (p << 8) | d[i];
    p = (p & ~m) | ((v << start) & m);
    for (int i = 0; i < 8; i++) d[i] = (uint8_t)(p >> (8 * i));
}
static int64_t sign_extend(uint64_t raw, int len) { return (int64_t)(raw << (64 - len)) >> (64 - len); }
static void put_u16(uint8_t *b, unsigned v) { b[0] = v & 0xFF; b[1] = (v >> 8) & 0xFF; }
static void put_u64(uint8_t *b, uint64_t v) { for (int i = 0; i < 8; i++) b[i] = (uint8_t)(v >> (8 * i)); }

/* ---- E2E profile 2 (§2) ------------------------------------------------------------------------------------ */
static uint8_t crc8_2f(const uint8_t *p, size_t n, uint8_t crc) {
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int b = 0; b < 8; b++) crc = (uint8_t)((crc & 0x80) ? (crc << 1) ^ 0x2F : crc << 1);
    }
    return crc;
}
static uint8_t e2e_crc(const uint8_t *d, int len, uint8_t data_id) {
    uint8_t crc = crc8_2f(d + 1, (size_t)len - 1, 0xFF);
    return (uint8_t)(crc8_2f(&data_id, 1, crc) ^ 0xFF);
}
static void e2e_protect(frame_t *f, uint8_t data_id, unsigned counter) {
    f->d[1] = (uint8_t)((f->d[1] & 0xF0) | (counter & 0xF));
    f->d[0] = e2e_crc(f->d, f->len, data_id);
}
static int data_id_of(uint32_t id) {
    if (id == ID_SYNC) return DID_SYNC;
    if (id > ID_SENSOR && id <= ID_SENSOR + 31) return DID_SENSOR + (int)(id - ID_SENSOR);
    if (id > ID_COMMAND && id <= ID_COMMAND + 31) return DID_COMMAND + (int)(id - ID_COMMAND);
    if (id == ID_PLANT_STATUS) return DID_PLANT_STATUS;
    if (id == ID_CTRL_STATUS) return DID_CTRL_STATUS;
    return -1;
}

/* ---- MAC (§3.2) -------------------------------------------------------------------------------------------- */
static EVP_MAC *mac_alg;
static uint8_t key[32];
static size_t key_len;
static int mac_is_hmac;

static int mac5(const uint8_t *msg, size_t n, uint8_t out[5]) {
    OSSL_PARAM params[2];
    if (mac_is_hmac) params[0] = OSSL_PARAM_construct_utf8_string(OSSL_MAC_PARAM_DIGEST, (char *)"SHA256", 0);
    else params[0] = OSSL_PARAM_construct_utf8_string(OSSL_MAC_PARAM_CIPHER, (char *)"AES-128-CBC", 0);
    params[1] = OSSL_PARAM_construct_end();
    EVP_MAC_CTX *ctx = EVP_MAC_CTX_new(mac_alg);
    uint8_t full[64];
    size_t len = 0;
    int ok = ctx && EVP_MAC_init(ctx, key, key_len, params) && EVP_MAC_update(ctx, msg, n) &&
             EVP_MAC_final(ctx, full, &len, sizeof full) && len >= 5;
    EVP_MAC_CTX_free(ctx);
    if (!ok) { fprintf(stderr, "mtj_ctrl: the MAC failed (libcrypto)\n"); exit(2); }
    memcpy(out, full, 5);
    return 0;
}
static uint64_t le40(const uint8_t m[5]) { uint64_t v = 0; for (int i = 4; i >= 0; i--) v = (v << 8) | m[i]; return v; }

static int hexval(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}
/* the key file: hex text (whitespace around it stripped) or the raw bytes, of exactly the algorithm's length; a
 * regular file, no permission bit for group or others */
static int read_key(const char *path, size_t want) {
    struct stat st;
    uint8_t buf[256];
    int fd = open(path, O_RDONLY | O_NOFOLLOW);
    if (fd < 0 || fstat(fd, &st) != 0) { fprintf(stderr, "mtj_ctrl: key file %s: %s\n", path, strerror(errno)); return -1; }
    if (!S_ISREG(st.st_mode) || (st.st_mode & 077)) {
        fprintf(stderr, "mtj_ctrl: key file %s: must be a regular file readable by its owner only\n", path);
        close(fd); return -1;
    }
    ssize_t n = read(fd, buf, sizeof buf);
    close(fd);
    if (n < 0) return -1;
    size_t a = 0, b = (size_t)n;
    while (a < b && strchr(" \t\r\n\v\f", buf[a])) a++;
    while (b > a && strchr(" \t\r\n\v\f", buf[b - 1])) b--;
    int hex = (b - a) == 2 * want;
    for (size_t i = a; hex && i < b; i++) hex = hexval(buf[i]) >= 0;
    if (hex) { for (size_t i = 0; i < want; i++) key[i] = (uint8_t)(hexval(buf[a + 2 * i]) << 4 | hexval(buf[a + 2 * i + 1])); }
    else if ((size_t)n == want) memcpy(key, buf, want);
    else { fprintf(stderr, "mtj_ctrl: key file %s: not a %zu-byte key (hex text or raw bytes)\n", path, want); return -1; }
    key_len = want;
    return 0;
}

/* ---- tag frames and authenticator frames (§3.4) ------------------------------------------------------------- */
static uint64_t frame_tag(unsigned stream, const frame_t *f, int bits) {
    uint8_t in[16 + 8], m[5];
    memcpy(in, "mtjsim tag", 11); /* the label and its 0 byte */
    put_u16(in + 11, stream); put_u16(in + 13, f->id); in[15] = f->len; memcpy(in + 16, f->d, 8);
    mac5(in, sizeof in, m);
    return le40(m) & ((1ULL << bits) - 1);
}
static unsigned tag_check(unsigned stream, uint64_t fv, uint8_t thead, uint32_t tags) {
    uint8_t in[17 + 2 + 8 + 1 + 4], m[5];
    memcpy(in, "mtjsim tag frame", 17);
    put_u16(in + 17, stream); put_u64(in + 19, fv); in[27] = thead;
    for (int i = 0; i < 4; i++) in[28 + i] = (uint8_t)(tags >> (8 * i));
    mac5(in, sizeof in, m);
    return (unsigned)(le40(m) & 0x3FFF);
}
static void set_mac(unsigned stream, uint64_t fv, uint8_t head, const frame_t *fr, int n, uint8_t out[5]) {
    uint8_t in[2 + 8 + 1 + 32 * 11];
    size_t p = 0;
    put_u16(in, stream); put_u64(in + 2, fv); in[10] = head; p = 11;
    for (int i = 0; i < n; i++) { put_u16(in + p, fr[i].id); in[p + 2] = fr[i].len; memcpy(in + p + 3, fr[i].d, 8); p += 11; }
    mac5(in, p, out);
}
/* secures a set: out = tag frames, the frames, the authenticator frame; returns how many */
static int secure_set(unsigned stream, unsigned tag_id, uint64_t fv, const frame_t *fr, int n, frame_t *out) {
    int k = 0, c = fr[0].d[1] & 0xF;
    for (int j = 0; 2 * j < n; j++) {
        int m = (n - 2 * j) >= 2 ? 2 : 1, b = 26 / m;
        uint32_t tags = 0;
        for (int i = 0; i < m; i++) tags |= (uint32_t)frame_tag(stream, &fr[2 * j + i], b) << (b * i);
        frame_t t = { tag_id, 8, {0} };
        t.d[0] = (uint8_t)(c | j << 4); put_u16(t.d + 1, fv & 0xFFFF);
        put_bits(t.d, 24, 26, tags); put_bits(t.d, 50, 14, tag_check(stream, fv, t.d[0], tags));
        out[k++] = t;
    }
    for (int i = 0; i < n; i++) out[k++] = fr[i];
    frame_t a = { stream, 8, {0} };
    a.d[0] = (uint8_t)(c | (n % 16) << 4); put_u16(a.d + 1, fv & 0xFFFF);
    set_mac(stream, fv, a.d[0], fr, n, a.d + 3);
    out[k++] = a;
    return k;
}

/* ---- the receiving side's authentication: one verifier per plant stream ------------------------------------- */
#define COPIES 4
typedef struct {
    unsigned auth_id, tag_id;
    int n, heartbeat;            /* frames in the set; heartbeat stream: FV must be above the newest */
    uint32_t ids[1 + K_SENS];
    frame_t held[1 + K_SENS][16][COPIES]; int nheld[1 + K_SENS][16]; /* data frames per (position, counter) */
    frame_t tag[16][16]; int has_tag[16][16]; uint64_t tag_fv[16][16]; /* verified tag frames per (counter, part) */
    frame_t pend[16]; int has_pend[16]; uint64_t pend_fv[16];           /* authenticators awaiting their frames */
    int64_t newest; uint64_t seen;  /* FVs accepted: the newest, and a bitmap of newest-0 .. newest-63 */
    uint8_t last_auth[8][8]; int last_auth_n;
} verifier_t;
static verifier_t v_set, v_status, v_twin; /* v_twin: our own heartbeat stream, as another node sends it */

static struct { /* what was refused, and why */
    long frames_rx, malformed, crc, repeated, wrong_sequence, bad_mac, replay, stale, unauth, tick_beyond_run,
        bad_enum, version, repeats, verified, mac_failures, resent, sent, no_command, skipped, misses;
} cnt;

static uint64_t fv_reconstruct(const verifier_t *v, unsigned low) {
    if (v->newest < 0) return low;
    int64_t base = (v->newest & ~0xFFFFLL) | low, best = base;
    int64_t cand[3] = { base - 65536, base, base + 65536 };
    for (int i = 0; i < 3; i++)
        if (cand[i] >= 0 && llabs(cand[i] - v->newest) < llabs(best - v->newest)) best = cand[i];
    return (uint64_t)best;
}
/* 0 fresh, else the reason's counter */
static long *fv_refusal(const verifier_t *v, uint64_t fv) {
    if (v->newest >= 0) {
        int64_t age = v->newest - (int64_t)fv;
        if (age >= 64) return &cnt.stale;
        if (age >= 0 && ((v->seen >> age) & 1)) return &cnt.replay;
        if (v->heartbeat ? age >= 0 : age >= 8) return &cnt.stale;
    }
    return NULL;
}
static void fv_accept(verifier_t *v, uint64_t fv) {
    if ((int64_t)fv > v->newest) {
        int64_t up = (int64_t)fv - v->newest;
        v->seen = v->newest < 0 || up >= 64 ? 0 : v->seen << up;
        v->newest = (int64_t)fv;
    }
    v->seen |= 1ULL << (v->newest - (int64_t)fv);
}
static int position_of(const verifier_t *v, uint32_t id) {
    for (int i = 0; i < v->n; i++) if (v->ids[i] == id) return i;
    return -1;
}
static void hold(verifier_t *v, const frame_t *f) {
    int p = position_of(v, f->id), c = f->d[1] & 0xF;
    for (int i = 0; i < v->nheld[p][c]; i++) if (!memcmp(v->held[p][c][i].d, f->d, 8)) return;
    if (v->nheld[p][c] == COPIES) memmove(&v->held[p][c][0], &v->held[p][c][1], sizeof(frame_t) * (COPIES - 1));
    else v->nheld[p][c]++;
    v->held[p][c][v->nheld[p][c] - 1] = *f;
}
static void on_tag(verifier_t *v, const frame_t *f) {
    int c = f->d[0] & 0xF, j = f->d[0] >> 4, parts = (v->n + 1) / 2;
    if (f->len != 8 || j >= parts) { cnt.malformed++; return; }
    uint64_t fv = fv_reconstruct(v, (unsigned)get_bits(f->d, 8, 16));
    long *why = fv_refusal(v, fv);
    if ((fv & 0xF) != (uint64_t)c) why = &cnt.malformed;
    if (why) { if (why != &cnt.replay) (*why)++; return; } /* (a resend's tag frames name an accepted FV) */
    if (tag_check(v->auth_id, fv, f->d[0], (uint32_t)get_bits(f->d, 24, 26)) != get_bits(f->d, 50, 14)) {
        cnt.bad_mac++; cnt.mac_failures++; return;
    }
    v->tag[c][j] = *f; v->tag_fv[c][j] = fv; v->has_tag[c][j] = 1;
}
/* tries to verify counter c's set: its authenticator, all its tag frames and a held copy of each frame that matches
 * its tag; on success the set's frames in `out` and 1 */
static int try_verify(verifier_t *v, int c, frame_t *out, uint64_t *fv_out) {
    if (!v->has_pend[c]) return 0;
    uint64_t fv = v->pend_fv[c];
    *fv_out = fv;
    int parts = (v->n + 1) / 2;
    for (int j = 0; j < parts; j++) if (!v->has_tag[c][j] || v->tag_fv[c][j] != fv) return 0;
    for (int i = 0; i < v->n; i++) {
        int j = i / 2, m = (v->n - 2 * j) >= 2 ? 2 : 1, b = 26 / m, found = 0;
        uint64_t want = (get_bits(v->tag[c][j].d, 24, 26) >> (b * (i % 2))) & ((1ULL << b) - 1);
        for (int k = v->nheld[i][c] - 1; k >= 0 && !found; k--)
            if (frame_tag(v->auth_id, &v->held[i][c][k], b) == want) { out[i] = v->held[i][c][k]; found = 1; }
        if (!found) return 0;
    }
    uint8_t m[5];
    set_mac(v->auth_id, fv, v->pend[c].d[0], out, v->n, m);
    if (memcmp(m, v->pend[c].d + 3, 5)) { cnt.bad_mac++; cnt.mac_failures++; v->has_pend[c] = 0; return 0; }
    if (fv_refusal(v, fv)) { v->has_pend[c] = 0; return 0; }
    fv_accept(v, fv);
    memcpy(v->last_auth[v->last_auth_n++ % 8], v->pend[c].d, 8);
    v->has_pend[c] = 0;
    for (int j = 0; j < parts; j++) v->has_tag[c][j] = 0;
    for (int i = 0; i < v->n; i++) v->nheld[i][c] = 0;
    cnt.verified++;
    return 1;
}
static void on_auth(verifier_t *v, const frame_t *f) {
    int c = f->d[0] & 0xF;
    if (f->len != 8 || (f->d[0] >> 4) != v->n % 16) { cnt.malformed++; return; }
    for (int i = 0; i < 8 && i < v->last_auth_n; i++) if (!memcmp(v->last_auth[i], f->d, 8)) { cnt.repeats++; return; }
    uint64_t fv = fv_reconstruct(v, (unsigned)get_bits(f->d, 8, 16));
    long *why = fv_refusal(v, fv);
    if ((fv & 0xF) != (uint64_t)c) why = &cnt.malformed;
    if (why) { (*why)++; return; }
    v->pend[c] = *f; v->pend_fv[c] = fv; v->has_pend[c] = 1;
}

/* ---- the node ---------------------------------------------------------------------------------------------- */
static int sock = -1;
static volatile sig_atomic_t stop_signal;
static int state = ST_READY, fault = F_NONE;
static long hb_count;
static double tau_scale[2];
/* E2E supervision per received ID: last accepted counter and bytes (repeat detection), resync point */
typedef struct { int has; int last; uint8_t bytes[8]; int resync; } sup_t;
static sup_t sup_sync, sup_sens[K_SENS], sup_status;
/* sets collected by counter (without authentication of the plant's frames) */
typedef struct { long tick; int have; double arrived; frame_t fr[1 + K_SENS]; } set_t;
static set_t coll[16];
static struct { int has; long tick; double arrived; frame_t fr[1 + K_SENS]; } newest;
static long last_tick = -1;
static frame_t answer[8]; static int answer_n = -1; /* the secured frames of last_tick's answer; -1: none (NO_COMMAND) */
static int asked_again;
static int peer_state = ST_INIT, peer_seen;
static double claim_at = -1, last_rx, version_bad_at = -1, active_at;
static int version_bad_peer = -1, version_fatal, twin_seen;
static double mtj_force[2]; static int mtj_has_memory;
static FILE *csv;
static long rows;

static void send_frame(const frame_t *f) {
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = f->id; cf.can_dlc = f->len; memcpy(cf.data, f->d, f->len);
    for (int tries = 0; tries < 200; tries++) {
        if (write(sock, &cf, sizeof cf) == (ssize_t)sizeof cf) { cnt.sent++; return; }
        if (errno != ENOBUFS && errno != EAGAIN && errno != EINTR) break;
        struct pollfd p = { sock, POLLOUT, 0 };
        poll(&p, 1, 5);
    }
    fprintf(stderr, "mtj_ctrl: send 0x%03X failed: %s\n", f->id, strerror(errno));
}
static void send_all(const frame_t *f, int n) { for (int i = 0; i < n; i++) send_frame(&f[i]); }

static void heartbeat(long tick, int f) {
    frame_t s = { ID_CTRL_STATUS, 8, {0} }, out[4];
    put_bits(s.d, 16, 4, (uint64_t)state); put_bits(s.d, 20, 4, (uint64_t)f);
    put_bits(s.d, 24, 32, (uint64_t)tick & 0xFFFFFFFFu); put_bits(s.d, 56, 8, (uint64_t)opt.version & 0xFF);
    e2e_protect(&s, DID_CTRL_STATUS, (unsigned)(hb_count % 16));
    if (opt.auth) send_all(out, secure_set(ID_AUTH_CTRL_STATUS, ID_TAG_CTRL_STATUS, (uint64_t)hb_count, &s, 1, out));
    else send_frame(&s);
    hb_count++;
}

/* E2E supervision of an accepted frame (§2.3); 1: take it */
static int supervise(sup_t *s, const frame_t *f, int max_delta) {
    int c = f->d[1] & 0xF;
    if (!s->has) { s->has = 1; s->last = c; memcpy(s->bytes, f->d, 8); s->resync = -1; return 1; }
    int delta = (c - s->last + 16) % 16;
    if (s->resync >= 0 && (c == s->resync || c == (s->resync + 1) % 16)) delta = 1;
    if (delta == 0) { cnt.repeated++; return 0; }
    if (delta > max_delta) { cnt.wrong_sequence++; s->resync = c; return 0; }
    s->last = c; s->resync = -1; memcpy(s->bytes, f->d, 8);
    return 1;
}

static void on_status(const frame_t *f) {
    int st = (int)get_bits(f->d, 16, 4), fl = (int)get_bits(f->d, 20, 4), ver = (int)get_bits(f->d, 56, 8);
    if (st > ST_STOPPED || fl > F_MAX) { cnt.bad_enum++; return; }
    if (!supervise(&sup_status, f, 7)) return;
    if (ver != opt.version) { /* not its State: a peer of another interface version */
        cnt.version++;
        version_bad_peer = ver;
        if (version_bad_at < 0) version_bad_at = now_s();
        if (opt.auth && opt.scope_all) version_fatal = 1;
        return;
    }
    version_bad_at = -1;
    peer_state = st; peer_seen = 1;
    if (st < ST_DONE) claim_at = -1;
    else if (claim_at < 0) claim_at = now_s();
}

/* a plant set's frames (verified, or E2E-valid without authentication) */
static void on_sync_or_sensor(const frame_t *f, double t) {
    int c = f->d[1] & 0xF;
    set_t *s = &coll[c];
    if (f->id == ID_SYNC) {
        long tick = (long)get_bits(f->d, 16, 32);
        if (tick >= opt.ticks) { cnt.tick_beyond_run++; return; }
        if (s->tick != tick) { s->tick = tick; s->have = 1; } /* a new tick with this counter: its SYNC only */
        s->fr[0] = *f; s->arrived = t;
    } else {
        int k = (int)(f->id - ID_SENSOR);
        s->fr[k] = *f; s->have |= 1 << k;
    }
    if (s->tick >= 0 && s->have == (1 << (1 + K_SENS)) - 1 && (!newest.has || s->tick > newest.tick)) {
        newest.has = 1; newest.tick = s->tick; newest.arrived = s->arrived;
        memcpy(newest.fr, s->fr, sizeof s->fr);
        s->tick = -1; s->have = 0;
    }
}
static int sensor_pos(uint32_t id) { return id == ID_SYNC ? 0 : (id > ID_SENSOR && id <= ID_SENSOR + K_SENS) ? (int)(id - ID_SENSOR) : -1; }

static void take_set_frame(const frame_t *f, double t) { /* E2E supervision then the set */
    int p = sensor_pos(f->id);
    if (!supervise(p == 0 ? &sup_sync : &sup_sens[p - 1], f, 3)) return;
    on_sync_or_sensor(f, t);
}

static void on_frame(const struct can_frame *cf, double t) {
    cnt.frames_rx++;
    uint32_t id = cf->can_id & CAN_SFF_MASK;
    int ours = id == ID_SYNC || sensor_pos(id) > 0 || id == ID_PLANT_STATUS || id == ID_AUTH_PLANT ||
               id == ID_AUTH_TAG_PLANT || id == ID_AUTH_PLANT_STATUS || id == ID_TAG_PLANT_STATUS;
    if (opt.auth && state == ST_READY && (id == ID_CTRL_STATUS || id == ID_TAG_CTRL_STATUS || id == ID_AUTH_CTRL_STATUS)) {
        /* start-up: a heartbeat on our own status ID that verifies under our key is another controller's (the
         * socket never hands us our own frames) */
        if ((cf->can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) || cf->can_dlc != 8) { cnt.malformed++; return; }
        frame_t f = { id, 8, {0} }, out[1];
        uint64_t fv;
        long failures = cnt.mac_failures, verified = cnt.verified; /* (those count the plant's frames) */
        memcpy(f.d, cf->data, 8);
        if (id == ID_TAG_CTRL_STATUS) on_tag(&v_twin, &f);
        else if (id == ID_AUTH_CTRL_STATUS) on_auth(&v_twin, &f);
        else if (e2e_crc(f.d, 8, DID_CTRL_STATUS) == f.d[0]) hold(&v_twin, &f);
        for (int c = 0; c < 16; c++) twin_seen |= try_verify(&v_twin, c, out, &fv);
        cnt.mac_failures = failures; cnt.verified = verified;
        return;
    }
    if (!ours) return; /* our own IDs and strangers' */
    if ((cf->can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) || cf->can_dlc != 8) { cnt.malformed++; return; }
    frame_t f = { id, 8, {0} };
    memcpy(f.d, cf->data, 8);
    last_rx = t;
    int plant_auth = opt.auth && opt.scope_all;
    if (id == ID_AUTH_TAG_PLANT || id == ID_AUTH_PLANT || id == ID_AUTH_PLANT_STATUS || id == ID_TAG_PLANT_STATUS) {
        if (!plant_auth) { cnt.malformed++; return; }
        verifier_t *v = (id == ID_AUTH_TAG_PLANT || id == ID_AUTH_PLANT) ? &v_set : &v_status;
        if (id == v->tag_id) on_tag(v, &f); else on_auth(v, &f);
    } else {
        /* a repeat: byte-identical to the last frame accepted on its ID */
        sup_t *s = id == ID_SYNC ? &sup_sync : id == ID_PLANT_STATUS ? &sup_status : &sup_sens[sensor_pos(id) - 1];
        if (s->has && !memcmp(s->bytes, f.d, 8)) {
            cnt.repeats++;
            if (id == ID_SYNC) {
                long tick = (long)get_bits(f.d, 16, 32);
                if (tick == last_tick) asked_again = 1;
                else if (tick > last_tick && !plant_auth) on_sync_or_sensor(&f, t);
            } else if (!plant_auth && id != ID_PLANT_STATUS) on_sync_or_sensor(&f, t);
            return;
        }
        if (e2e_crc(f.d, 8, (uint8_t)data_id_of(id)) != f.d[0]) { cnt.crc++; return; }
        if (!plant_auth) { if (id == ID_PLANT_STATUS) on_status(&f); else take_set_frame(&f, t); return; }
        verifier_t *v = id == ID_PLANT_STATUS ? &v_status : &v_set;
        hold(v, &f);
    }
    /* something new for a verifier: try the counters it may complete */
    verifier_t *vs[2] = { &v_set, &v_status };
    for (int k = 0; k < 2; k++) {
        frame_t out[1 + K_SENS];
        uint64_t fv;
        for (int c = 0; c < 16; c++) {
            if (!vs[k]->has_pend[c] || !try_verify(vs[k], c, out, &fv)) continue;
            if (vs[k] == &v_status) {
                if ((out[0].d[1] & 0xF) != (fv & 0xF)) { cnt.malformed++; continue; }
                on_status(&out[0]);
                continue;
            }
            long tick = (long)get_bits(out[0].d, 16, 32);
            int ok = (uint64_t)tick == fv;
            for (int i = 0; i < 1 + K_SENS; i++) ok = ok && (out[i].d[1] & 0xF) == c;
            if (!ok) { cnt.malformed++; continue; }
            for (int i = 0; i < 1 + K_SENS; i++) take_set_frame(&out[i], t);
        }
    }
}

/* every frame that comes within `timeout` s (then whatever is queued) */
static void drain(double timeout) {
    struct pollfd p = { sock, POLLIN, 0 };
    int ms = timeout <= 0 ? 0 : (int)ceil(timeout * 1000);
    while (poll(&p, 1, ms) > 0 && (p.revents & POLLIN)) {
        struct can_frame cf;
        ssize_t n = read(sock, &cf, sizeof cf);
        if (n != (ssize_t)sizeof cf) { if (n >= 0) cnt.malformed++; break; }
        on_frame(&cf, now_s());
        ms = 0;
    }
}

/* ---- the law: TJ, eq. (8), and MTJ, eq. (16) with k of eq. (15b); the trajectory of eq. (31) ----------------- */
typedef struct { double tau[2], k[2], e[2]; } law_out_t;
static void reference(double t, double x[2], double xd[2]) {
    double w = opt.omega, r = hypot(opt.l1, opt.l2), a = w * t + M_PI / 4, b = 5 * w * t;
    double ca = cos(a), sa = sin(a), cb = cos(b), sb = sin(b);
    x[0] = r * ca + 0.1 * sb; x[1] = r * sa + 0.1 * sb;
    xd[0] = -r * w * sa + 0.5 * w * cb; xd[1] = r * w * ca + 0.5 * w * cb;
}
/* The arm's kinematics, x and J of the tip, computed the way MuJoCo computes them for the MJCF (each link's
 * orientation a quaternion from the hinge's half angle, normalised, made a matrix; J from the dof axes about the
 * subtree's centre of mass): the same value as l1·(cos q1, sin q1) + l2·(cos(q1+q2), sin(q1+q2)) and its Jacobian,
 * and, step by step in the same order, the same rounding as mtjsim's controller. The masses and centres of mass
 * cancel mathematically; they are there for the rounding. */
static void quat_normalise(double v[4]) {
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
    if (fabs(n - 1) > 1e-15) { double inv = 1 / n; for (int i = 0; i < 4; i++) v[i] *= inv; }
}
static void kinematics(const double q[2], double x[2], double J[2][2]) {
    double h1 = q[0] * 0.5, h2 = q[1] * 0.5;
    double a[4] = { cos(h1), 0, 0, sin(h1) }, b[4], c2 = cos(h2), s2 = sin(h2);
    quat_normalise(a);
    b[0] = a[0] * c2 - a[3] * s2; b[1] = 0; b[2] = 0; b[3] = a[0] * s2 + a[3] * c2;
    quat_normalise(b);
    double r1[2] = { a[0] * a[0] - a[3] * a[3], 2 * (a[0] * a[3]) };   /* first columns of the links' rotations */
    double r2[2] = { b[0] * b[0] - b[3] * b[3], 2 * (b[0] * b[3]) };
    double elbow[2], com[2], xi1[2], xi2[2], m = opt.mass[0] + opt.mass[1];
    for (int k = 0; k < 2; k++) {
        elbow[k] = r1[k] * opt.l1;
        x[k] = r2[k] * opt.l2 + elbow[k];
        xi1[k] = r1[k] * opt.com[0];
        xi2[k] = r2[k] * opt.com[1] + elbow[k];
        com[k] = (xi1[k] * opt.mass[0] + xi2[k] * opt.mass[1]) * (1.0 / m);
    }
    double anchor[2][2] = { { 0, 0 }, { elbow[0], elbow[1] } };
    for (int i = 0; i < 2; i++) {
        J[0][i] = -(com[1] - anchor[i][1]) + -(x[1] - com[1]);
        J[1][i] = (com[0] - anchor[i][0]) + (x[0] - com[0]);
    }
}
static law_out_t law(double t, const double q[2], const double qd[2]) {
    law_out_t o;
    double x[2], J[2][2];
    kinematics(q, x, J);
    double xr[2], xdr[2], f[2];
    reference(t, xr, xdr);
    int mtj = !strcmp(opt.law, "mtj");
    for (int i = 0; i < 2; i++) {
        /* ẋ = J q̇ as mtjsim's NumPy computes a 2×2 matrix times a vector on an x86-64 CPU with FMA: the first
         * product fused into the sum (libm's fma is exact on any CPU; NumPy's kernel on a CPU without FMA rounds
         * otherwise: there τ differs from mtjsim's in the last bits, ~1e-14 N·m) */
        double xd = fma(J[i][0], qd[0], J[i][1] * qd[1]);
        double ed = xdr[i] - xd;
        o.e[i] = xr[i] - x[i];
        f[i] = opt.kp[i] * o.e[i] + opt.kd[i] * ed;
        o.k[i] = 0.0;
        if (mtj && mtj_has_memory) {
            o.k[i] = exp(-(fabs(o.e[i]) / opt.e_max[i] + fabs(ed) / opt.edot_max[i]));
            f[i] = f[i] + o.k[i] * mtj_force[i];
        }
    }
    for (int i = 0; i < 2; i++) { o.tau[i] = J[0][i] * f[0] + J[1][i] * f[1]; mtj_force[i] = f[i]; }
    mtj_has_memory = 1;
    return o;
}

static void fmt(char *b, size_t n, double v) { /* the shortest text that reads back as v */
    for (int p = 1; p <= 17; p++) { snprintf(b, n, "%.*g", p, v); if (strtod(b, NULL) == v) return; }
}

/* runs the law on one set and sends the command set (or says there is none) */
static void step(void) {
    long n = newest.tick;
    double q[2], qd[2];
    for (int i = 0; i < 2; i++) {
        q[i] = (double)sign_extend(get_bits(newest.fr[1 + i].d, 16, 28), 28) * Q_SCALE;
        qd[i] = (double)sign_extend(get_bits(newest.fr[1 + i].d, 44, 20), 20) * QD_SCALE;
    }
    newest.has = 0;
    law_out_t o = law((double)n * opt.dt, q, qd);
    last_tick = n;
    active_at = now_s();
    if (!isfinite(o.tau[0]) || !isfinite(o.tau[1])) {
        answer_n = -1;
        if (!strcmp(opt.mode, "lockstep")) { cnt.no_command++; heartbeat(n, F_NO_COMMAND); }
        return;
    }
    if (fabs(o.tau[0]) > opt.tau_range[0] || fabs(o.tau[1]) > opt.tau_range[1])
        for (int i = 0; i < 2; i++) o.tau[i] = fmin(fmax(o.tau[i], -opt.tau_range[i]), opt.tau_range[i]);
    frame_t c = { ID_COMMAND + 1, 8, {0} };
    for (int i = 0; i < 2; i++) put_bits(c.d, 16 + 24 * i, 24, (uint64_t)(int64_t)rint(o.tau[i] / tau_scale[i]));
    e2e_protect(&c, DID_COMMAND + 1, (unsigned)(n % 16));
    if (opt.auth) answer_n = secure_set(ID_AUTH_CTRL, ID_AUTH_TAG_CTRL, (uint64_t)n, &c, 1, answer);
    else { answer[0] = c; answer_n = 1; }
    static int dropped;
    if (n == opt.drop_answer && !dropped) dropped = 1; /* fault injection: this answer lost once (§4.5 recovers it) */
    else send_all(answer, answer_n);
    if (rows < opt.ticks) {
        char b[7][32];
        snprintf(b[0], 32, "%ld", n);
        for (int i = 0; i < 2; i++) { fmt(b[1 + i], 32, o.tau[i]); fmt(b[3 + i], 32, o.k[i]); fmt(b[5 + i], 32, o.e[i]); }
        fprintf(csv, "%s,%s,%s,%s,%s,%s,%s\n", b[0], b[1], b[2], b[3], b[4], b[5], b[6]);
        rows++;
    }
}
static void answer_again(void) {
    asked_again = 0; active_at = now_s(); cnt.resent++;
    if (answer_n < 0) heartbeat(last_tick, F_NO_COMMAND);
    else send_all(answer, answer_n);
}

/* the plant has said it is over, as far as it is believed (§4.9); NULL if not */
static const char *plant_finished(int sets_stopped) {
    if (peer_state < ST_DONE) return NULL;
    int trusted = opt.auth && opt.scope_all;
    int believed = trusted || sets_stopped || (claim_at >= 0 && now_s() - fmax(claim_at, last_rx) >= CLAIM_SILENCE_S);
    if (peer_state == ST_DONE && (believed || last_tick >= opt.ticks - 1)) return "done";
    if (believed) return peer_state == ST_FAULT ? "plant fault" : peer_state == ST_STOPPED ? "plant stopped" : "plant done";
    return NULL;
}

static char ending[256];
static int startup(void) { /* 0: a complete set came */
    double t0 = now_s(), deadline = t0 + opt.startup_timeout, next_beat = 0;
    int warned = 0;
    while (!newest.has) {
        double t = now_s();
        int mismatch = opt.auth && opt.scope_all && !peer_seen && cnt.verified == 0 && cnt.mac_failures >= KEY_MISMATCH_FAILURES;
        if (stop_signal) { state = ST_STOPPED; snprintf(ending, sizeof ending, "stopped at start-up"); return 1; }
        if (version_bad_at >= 0 && (version_fatal || t - version_bad_at >= VERSION_WAIT_S)) {
            fault = F_VERSION_MISMATCH;
            snprintf(ending, sizeof ending, "startup: interface version mismatch: the plant's heartbeats carry interface "
                     "version %d, this controller speaks version %d", version_bad_peer, opt.version);
            return 1;
        }
        if (twin_seen) {
            fault = F_STARTUP_TIMEOUT;
            snprintf(ending, sizeof ending, "startup: another controller is on this bus (a heartbeat on this node's "
                     "status ID verified under its key, which it never sent)");
            return 1;
        }
        if (t > deadline) {
            fault = mismatch ? F_KEY_MISMATCH : F_STARTUP_TIMEOUT;
            if (mismatch) snprintf(ending, sizeof ending, "startup: key mismatch: %ld frames of the plant failed "
                                   "authentication and none verified within %g s", cnt.mac_failures, opt.startup_timeout);
            else snprintf(ending, sizeof ending, "startup: no sensor frames within %g s", opt.startup_timeout);
            return 1;
        }
        if (mismatch && !warned) {
            warned = 1;
            fprintf(stderr, "mtj_ctrl: warning: %ld frames of the plant failed authentication and none verified: key "
                    "mismatch (or a third party sends forgeries); waiting up to %g s\n", cnt.mac_failures, opt.startup_timeout);
        }
        if (t >= next_beat) { heartbeat(0, F_NONE); next_beat = t + HB_S; }
        drain(0.02);
    }
    return 0;
}

static const char *run_lockstep(void) {
    active_at = now_s();
    for (;;) {
        if (stop_signal) return NULL;
        if (newest.has && newest.tick <= last_tick) newest.has = 0;
        if (newest.has) {
            long n = newest.tick;
            step();
            if (n % 10 == 0) heartbeat(n, F_NONE);
        } else if (asked_again) answer_again();
        const char *e = plant_finished(0);
        if (e) return e;
        int answered_all = last_tick >= opt.ticks - 1;
        double limit = answered_all ? AFTER_LAST_S : opt.cmd_timeout, idle = now_s() - active_at;
        if (idle >= limit && !newest.has && !asked_again) {
            if (answered_all) return "done";
            if ((e = plant_finished(1))) return e;
            fault = F_SENSORS_STALE;
            snprintf(ending, sizeof ending, "sensors stale: nothing for %g s after tick %ld", opt.cmd_timeout, last_tick);
            return ending;
        }
        drain(fmin(fmax(limit - idle, 0.0), 0.05));
    }
}

static const char *run_realtime(void) {
    double start = newest.arrived + (opt.rt_phase - (double)newest.tick) * opt.dt;
    long k = newest.tick;
    active_at = now_s();
    for (;;) {
        if (stop_signal) return NULL;
        double dl = start + (double)k * opt.dt, late = now_s() - dl;
        if (late < 0) { sleep_until(dl); late = now_s() - dl; }
        if (late > opt.dt) { long missed = (long)floor(late / opt.dt); cnt.misses += missed; k += missed; }
        drain(0.0);
        const char *e;
        if (newest.has && newest.tick > last_tick) step();
        else if ((e = plant_finished(0))) return e;
        else {
            cnt.skipped++;
            if (now_s() - active_at > opt.stale_timeout) {
                if (last_tick >= opt.ticks - 1) return "done";
                if ((e = plant_finished(1))) return e;
                fault = F_SENSORS_STALE;
                snprintf(ending, sizeof ending, "sensors stale: nothing for %g s after tick %ld", opt.stale_timeout, last_tick);
                return ending;
            }
        }
        if (k % 10 == 0) heartbeat(last_tick, F_NONE);
        k++;
    }
}

/* ---- the offline self-test: the doc's worked examples (§2.4, §3.7) ----------------------------------------- */
static void hexline(const char *label, const uint8_t *b, int n) {
    printf("%s", label);
    for (int i = 0; i < n; i++) printf(" %02X", b[i]);
    printf("\n");
}
static int selftest(void) {
    static const uint8_t aes[16] = { 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15 };
    const char *check = "123456789";
    printf("crc8 check %02X\n", crc8_2f((const uint8_t *)check, 9, 0xFF) ^ 0xFF);
    frame_t sync = { ID_SYNC, 8, {0} }, s1 = { ID_SENSOR + 1, 8, {0} }, s2 = { ID_SENSOR + 2, 8, {0} },
            cmd = { ID_COMMAND + 1, 8, {0} }, st = { ID_CTRL_STATUS, 8, {0} }, out[8];
    put_bits(sync.d, 16, 32, 1234); e2e_protect(&sync, DID_SYNC, 1234 % 16);
    double qv[2] = { 0.785398, -0.5 }, qdv[2] = { -1.2345, 0.1 };
    frame_t *sf[2] = { &s1, &s2 };
    for (int i = 0; i < 2; i++) {
        put_bits(sf[i]->d, 16, 28, (uint64_t)(int64_t)rint(qv[i] / Q_SCALE));
        put_bits(sf[i]->d, 44, 20, (uint64_t)(int64_t)rint(qdv[i] / QD_SCALE));
        e2e_protect(sf[i], (uint8_t)(DID_SENSOR + 1 + i), 1234 % 16);
    }
    double tv[2] = { 12.5, -3.75 };
    for (int i = 0; i < 2; i++) put_bits(cmd.d, 16 + 24 * i, 24, (uint64_t)(int64_t)rint(tv[i] / tau_scale[i]));
    e2e_protect(&cmd, DID_COMMAND + 1, 1234 % 16);
    put_bits(st.d, 16, 4, ST_RUNNING); put_bits(st.d, 20, 4, F_NO_COMMAND); put_bits(st.d, 24, 32, 1234); put_bits(st.d, 56, 8, INTERFACE_VERSION);
    e2e_protect(&st, DID_CTRL_STATUS, 37 % 16);
    hexline("e2e-sync", sync.d, 8); hexline("e2e-sensor", s1.d, 8); hexline("e2e-command", cmd.d, 8);
    hexline("e2e-status", st.d, 8);
    memcpy(key, aes, 16); key_len = 16; mac_is_hmac = 0;
    if (!(mac_alg = EVP_MAC_fetch(NULL, "CMAC", NULL))) return 2;
    frame_t set[3] = { sync, s1, s2 };
    int n = secure_set(ID_AUTH_PLANT, ID_AUTH_TAG_PLANT, 1234, set, 3, out);
    for (int i = 0; i < n; i++) { char l[32]; snprintf(l, sizeof l, "secoc-plant-set 0x%03x", out[i].id); hexline(l, out[i].d, 8); }
    n = secure_set(ID_AUTH_CTRL, ID_AUTH_TAG_CTRL, 1234, &cmd, 1, out);
    for (int i = 0; i < n; i++) { char l[32]; snprintf(l, sizeof l, "secoc-command-set 0x%03x", out[i].id); hexline(l, out[i].d, 8); }
    frame_t hb = { ID_CTRL_STATUS, 8, {0} };
    put_bits(hb.d, 16, 4, ST_READY); put_bits(hb.d, 56, 8, INTERFACE_VERSION); e2e_protect(&hb, DID_CTRL_STATUS, 0);
    n = secure_set(ID_AUTH_CTRL_STATUS, ID_TAG_CTRL_STATUS, 0, &hb, 1, out);
    for (int i = 0; i < n; i++) { char l[32]; snprintf(l, sizeof l, "secoc-heartbeat 0x%03x", out[i].id); hexline(l, out[i].d, 8); }
    EVP_MAC_free(mac_alg);
    for (int i = 0; i < 32; i++) key[i] = (uint8_t)i;
    key_len = 32; mac_is_hmac = 1;
    if (!(mac_alg = EVP_MAC_fetch(NULL, "HMAC", NULL))) return 2;
    n = secure_set(ID_AUTH_CTRL, ID_AUTH_TAG_CTRL, 1234, &cmd, 1, out);
    for (int i = 0; i < n; i++) { char l[40]; snprintf(l, sizeof l, "secoc-command-set-hmac 0x%03x", out[i].id); hexline(l, out[i].d, 8); }
    /* the verifier takes what secure_set makes, in any order, and refuses a forgery */
    memcpy(key, aes, 16); key_len = 16; mac_is_hmac = 0;
    EVP_MAC_free(mac_alg);
    mac_alg = EVP_MAC_fetch(NULL, "CMAC", NULL);
    n = secure_set(ID_AUTH_PLANT, ID_AUTH_TAG_PLANT, 1234, set, 3, out);
    frame_t got[3];
    uint64_t fv;
    v_set.newest = -1;
    int order[6] = { 5, 3, 0, 2, 4, 1 }, ok = 0;
    for (int i = 0; i < 6; i++) {
        frame_t *f = &out[order[i]];
        if (f->id == ID_AUTH_TAG_PLANT) on_tag(&v_set, f); else if (f->id == ID_AUTH_PLANT) on_auth(&v_set, f); else hold(&v_set, f);
        ok |= try_verify(&v_set, 2, got, &fv);
    }
    printf("verifier reordered set %s\n", ok && !memcmp(got[2].d, s2.d, 8) ? "verified" : "REFUSED");
    /* the same set again is a replay; a set of the next tick with one MAC bit flipped is refused */
    ok = 0;
    for (int i = 0; i < 6; i++) { if (out[i].id == ID_AUTH_PLANT) on_auth(&v_set, &out[i]); ok |= try_verify(&v_set, 2, got, &fv); }
    printf("verifier replayed set %s\n", ok ? "verified" : "refused");
    for (int i = 0; i < 3; i++) { put_bits(set[i].d, 8, 4, 1235 % 16); e2e_protect(&set[i], (uint8_t)data_id_of(set[i].id), 1235 % 16); }
    put_bits(set[0].d, 16, 32, 1235); e2e_protect(&set[0], DID_SYNC, 1235 % 16);
    n = secure_set(ID_AUTH_PLANT, ID_AUTH_TAG_PLANT, 1235, set, 3, out);
    out[n - 1].d[7] ^= 1;
    long failures = cnt.mac_failures;
    for (int i = 0; i < n; i++) {
        frame_t *f = &out[i];
        if (f->id == ID_AUTH_TAG_PLANT) on_tag(&v_set, f); else if (f->id == ID_AUTH_PLANT) on_auth(&v_set, f); else hold(&v_set, f);
        ok |= try_verify(&v_set, 3, got, &fv);
    }
    printf("verifier forged set %s, MAC failures %ld\n", ok ? "verified" : "refused", cnt.mac_failures - failures);
    return 0;
}

/* the law alone, offline: lines "tick q1 q2 qd1 qd2" on stdin, "tau1 tau2 k1 k2 e1 e2" (%.17g) out */
static int law_check(void) {
    long n;
    double q[2], qd[2];
    while (scanf("%ld %lf %lf %lf %lf", &n, &q[0], &q[1], &qd[0], &qd[1]) == 5) {
        law_out_t o = law((double)n * opt.dt, q, qd);
        printf("%.17g %.17g %.17g %.17g %.17g %.17g\n", o.tau[0], o.tau[1], o.k[0], o.k[1], o.e[0], o.e[1]);
    }
    return 0;
}

static void usage(void) {
    printf("usage: mtj_ctrl [options]   (a TJ/MTJ controller for mtjsim's plant example1 over SocketCAN)\n"
           "  --channel IF          CAN interface (vcan0)\n"
           "  --key FILE            key file (default $MTJSIM_KEY_FILE)\n"
           "  --mac aes-cmac|hmac-sha256   --auth secoc|none   --scope all|commands\n"
           "  --mode lockstep|realtime     --law tj|mtj (tj)\n"
           "  --dt S (0.01) --duration S (10) --startup-timeout S (60) --cmd-timeout S (20)\n"
           "  --stale-timeout S (1) --rt-phase F (0.25)\n"
           "  --kp A,B (30,30) --kd A,B (60,60) --e-max A,B --edot-max A,B (1000,1000) --omega W (1)\n"
           "  --l1 M --l2 M (1, 1) --mass M1,M2 (4,3) --com C1,C2 (0.5,0.5: each link's centre of mass from its joint)\n"
           "  --tau-range A,B (1000,1000)\n"
           "  --interface-version N (%d)   --out FILE (ticks.csv)\n"
           "  --drop-answer N: fault injection, tick N's answer is not sent the first time (the plant asks again)\n"
           "  --selftest: the doc's worked examples; --law-check: the law on stdin's \"tick q1 q2 qd1 qd2\" lines\n", INTERFACE_VERSION);
}
static void pair(const char *s, double v[2]) {
    char *e;
    v[0] = strtod(s, &e);
    v[1] = *e == ',' ? strtod(e + 1, &e) : v[0];
    if (*e) { fprintf(stderr, "mtj_ctrl: not a number or pair: %s\n", s); exit(2); }
}
static double num(const char *s) { char *e; double v = strtod(s, &e); if (*e || !*s) { fprintf(stderr, "mtj_ctrl: not a number: %s\n", s); exit(2); } return v; }
static void on_signal(int s) { (void)s; stop_signal = 1; }

int main(int argc, char **argv) {
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--selftest")) { opt.selftest = 1; continue; }
        if (!strcmp(a, "--law-check")) { opt.selftest = 2; continue; }
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) { usage(); return 0; }
        if (!v) { usage(); return 2; }
        i++;
        if (!strcmp(a, "--channel")) opt.channel = v;
        else if (!strcmp(a, "--key")) opt.key_file = v;
        else if (!strcmp(a, "--out")) opt.out = v;
        else if (!strcmp(a, "--mac")) opt.mac = v;
        else if (!strcmp(a, "--auth")) opt.auth = strcmp(v, "none") != 0;
        else if (!strcmp(a, "--scope")) opt.scope_all = strcmp(v, "commands") != 0;
        else if (!strcmp(a, "--mode")) opt.mode = v;
        else if (!strcmp(a, "--law")) opt.law = v;
        else if (!strcmp(a, "--dt")) opt.dt = num(v);
        else if (!strcmp(a, "--duration")) opt.duration = num(v);
        else if (!strcmp(a, "--startup-timeout")) opt.startup_timeout = num(v);
        else if (!strcmp(a, "--cmd-timeout")) opt.cmd_timeout = num(v);
        else if (!strcmp(a, "--stale-timeout")) opt.stale_timeout = num(v);
        else if (!strcmp(a, "--rt-phase")) opt.rt_phase = num(v);
        else if (!strcmp(a, "--omega")) opt.omega = num(v);
        else if (!strcmp(a, "--l1")) opt.l1 = num(v);
        else if (!strcmp(a, "--l2")) opt.l2 = num(v);
        else if (!strcmp(a, "--kp")) pair(v, opt.kp);
        else if (!strcmp(a, "--kd")) pair(v, opt.kd);
        else if (!strcmp(a, "--e-max")) pair(v, opt.e_max);
        else if (!strcmp(a, "--edot-max")) pair(v, opt.edot_max);
        else if (!strcmp(a, "--tau-range")) pair(v, opt.tau_range);
        else if (!strcmp(a, "--mass")) pair(v, opt.mass);
        else if (!strcmp(a, "--com")) pair(v, opt.com);
        else if (!strcmp(a, "--interface-version")) opt.version = (int)num(v);
        else if (!strcmp(a, "--drop-answer")) opt.drop_answer = (long)num(v);
        else { fprintf(stderr, "mtj_ctrl: unknown option %s\n", a); usage(); return 2; }
    }
    for (int i = 0; i < 2; i++) tau_scale[i] = opt.tau_range[i] / TAU_FULL;
    v_set = (verifier_t){ .auth_id = ID_AUTH_PLANT, .tag_id = ID_AUTH_TAG_PLANT, .n = 1 + K_SENS, .newest = -1,
                          .ids = { ID_SYNC, ID_SENSOR + 1, ID_SENSOR + 2 } };
    v_status.auth_id = ID_AUTH_PLANT_STATUS; v_status.tag_id = ID_TAG_PLANT_STATUS; v_status.n = 1;
    v_status.heartbeat = 1; v_status.newest = -1; v_status.ids[0] = ID_PLANT_STATUS;
    if (opt.selftest == 1) return selftest();
    if (opt.selftest == 2) return law_check();
    if (strcmp(opt.law, "tj") && strcmp(opt.law, "mtj")) { fprintf(stderr, "mtj_ctrl: --law tj or mtj\n"); return 2; }
    if (strcmp(opt.mode, "lockstep") && strcmp(opt.mode, "realtime")) { fprintf(stderr, "mtj_ctrl: --mode lockstep or realtime\n"); return 2; }
    if (!(opt.dt > 0) || !(opt.duration > 0) || opt.version < 0 || opt.version > 255) { fprintf(stderr, "mtj_ctrl: bad --dt, --duration or --interface-version\n"); return 2; }
    opt.ticks = (long)rint(opt.duration / opt.dt);
    if (opt.auth) {
        mac_is_hmac = !strcmp(opt.mac, "hmac-sha256");
        if (!mac_is_hmac && strcmp(opt.mac, "aes-cmac")) { fprintf(stderr, "mtj_ctrl: --mac aes-cmac or hmac-sha256\n"); return 2; }
        const char *kf = opt.key_file ? opt.key_file : getenv("MTJSIM_KEY_FILE");
        if (!kf) { fprintf(stderr, "mtj_ctrl: authentication needs a key: --key FILE or $MTJSIM_KEY_FILE\n"); return 2; }
        if (read_key(kf, mac_is_hmac ? 32 : 16)) return 2;
        if (!(mac_alg = EVP_MAC_fetch(NULL, mac_is_hmac ? "HMAC" : "CMAC", NULL))) { fprintf(stderr, "mtj_ctrl: no MAC in libcrypto\n"); return 2; }
    }
    v_twin.auth_id = ID_AUTH_CTRL_STATUS; v_twin.tag_id = ID_TAG_CTRL_STATUS; v_twin.n = 1;
    v_twin.heartbeat = 1; v_twin.newest = -1; v_twin.ids[0] = ID_CTRL_STATUS;
    for (int c = 0; c < 16; c++) coll[c].tick = -1;

    if ((sock = socket(PF_CAN, SOCK_RAW, CAN_RAW)) < 0) { perror("mtj_ctrl: socket"); return 2; }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", opt.channel);
    if (ioctl(sock, SIOCGIFINDEX, &ifr) < 0) { fprintf(stderr, "mtj_ctrl: %s: %s\n", opt.channel, strerror(errno)); return 2; }
    struct sockaddr_can addr = { .can_family = AF_CAN, .can_ifindex = ifr.ifr_ifindex };
    if (bind(sock, (struct sockaddr *)&addr, sizeof addr) < 0) { perror("mtj_ctrl: bind"); return 2; }
    if (!(csv = fopen(opt.out, "w"))) { fprintf(stderr, "mtj_ctrl: %s: %s\n", opt.out, strerror(errno)); return 2; }
    fprintf(csv, "tick,tau_cmd[1],tau_cmd[2],k[1],k[2],e_meas[1],e_meas[2]\n");
    signal(SIGTERM, on_signal); signal(SIGINT, on_signal);
    fprintf(stderr, "mtj_ctrl: %s %s on %s, %ld ticks of %g s, auth %s, interface version %d\n", opt.law, opt.mode,
            opt.channel, opt.ticks, opt.dt, opt.auth ? opt.mac : "none", opt.version);

    const char *e = NULL;
    if (startup() == 0) {
        state = ST_RUNNING;
        heartbeat(0, F_NONE);
        e = !strcmp(opt.mode, "lockstep") ? run_lockstep() : run_realtime();
        if (!e) { state = ST_STOPPED; snprintf(ending, sizeof ending, "stopped at tick %ld", last_tick); e = ending; }
    } else e = ending;
    if (state != ST_STOPPED) state = !strcmp(e, "done") ? ST_DONE : ST_FAULT;
    for (int i = 0; i < 3; i++) { heartbeat(last_tick, fault); usleep(2000); }
    fclose(csv);
    fprintf(stderr, "mtj_ctrl: %s; %ld rows, rx %ld, verified %ld, refused: malformed %ld crc %ld repeated %ld "
            "wrong_sequence %ld bad_mac %ld replay %ld stale %ld tick_beyond_run %ld enum %ld version %ld; repeats %ld, "
            "answers resent %ld, no_command %ld, skipped %ld, deadline misses %ld, tx %ld\n", e, rows, cnt.frames_rx,
            cnt.verified, cnt.malformed, cnt.crc, cnt.repeated, cnt.wrong_sequence, cnt.bad_mac, cnt.replay, cnt.stale,
            cnt.tick_beyond_run, cnt.bad_enum, cnt.version, cnt.repeats, cnt.resent, cnt.no_command, cnt.skipped,
            cnt.misses, cnt.sent);
    return state == ST_DONE ? 0 : 1;
}
