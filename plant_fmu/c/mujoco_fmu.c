/*
 * FMI 2.0 Co-Simulation around the MuJoCo C API, generic over the MJCF model it is built with.
 *
 * Build-time configuration, in mtj_config.h (the builder, plant_fmu/build.py, writes it; see
 * sources/BUILD.md in the FMU):
 *   MODEL_IDENTIFIER  model identifier, e.g. two_link; the model file is resources/MODEL_IDENTIFIER.xml
 *   MTJ_GUID          GUID string of modelDescription.xml (a content hash of model + source)
 *   MTJ_NQ, MTJ_NV    size of the model's qpos and qvel (checked against the loaded model)
 *   MTJ_DEFAULT_H     default of the parameter h, s (plant_fmu.model_description.DEFAULT_H)
 *   MTJ_VR_H, MTJ_VR_Q0, MTJ_VR_QD0, MTJ_VR_TAU, MTJ_VR_Q, MTJ_VR_QD
 *                     first value reference of each variable group, from
 *                     plant_fmu.model_description.ModelInterface.value_references (the layout that
 *                     modelDescription.xml declares; checked below against the one implemented here)
 *
 * Variables (value references):
 *   VR_H = 0                  h       internal integrator step, s (parameter, fixed)
 *   VR_Q0  .. +NQ-1           q0[i]   initial generalised coordinates (parameter, fixed)
 *   VR_QD0 .. +NV-1           qd0[i]  initial generalised velocities (parameter, fixed)
 *   VR_TAU .. +NV-1           tau[i]  generalised forces -> mjData.qfrc_applied (input)
 *   VR_Q   .. +NQ-1           q[i]    mjData.qpos (output)
 *   VR_QD  .. +NV-1           qd[i]   mjData.qvel (output)
 *
 * The integrator is MuJoCo's RK4 with a step of at most h: a communication step H is split into
 * n = ceil(H/h) equal substeps, so every doStep ends exactly at t + H whatever H is.
 * MuJoCo errors (mju_error) are caught with a thread-local log handler and longjmp and turned into
 * fmi2Error of the instance whose call raised them, also with instances stepped concurrently on
 * several threads; nothing in here calls exit() or aborts the importer.
 */
#include <math.h>
#include <pthread.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "fmi2Functions.h"
#include "mtj_config.h"

#ifndef MODEL_IDENTIFIER
#error "MODEL_IDENTIFIER must be defined"
#endif
#ifndef MTJ_GUID
#error "MTJ_GUID must be defined"
#endif
#ifndef MTJ_NQ
#error "MTJ_NQ must be defined"
#endif
#ifndef MTJ_NV
#error "MTJ_NV must be defined"
#endif
#ifndef MTJ_DEFAULT_H
#error "MTJ_DEFAULT_H must be defined"
#endif
#if !defined(MTJ_VR_H) || !defined(MTJ_VR_Q0) || !defined(MTJ_VR_QD0) || !defined(MTJ_VR_TAU) || \
    !defined(MTJ_VR_Q) || !defined(MTJ_VR_QD)
#error "MTJ_VR_H, MTJ_VR_Q0, MTJ_VR_QD0, MTJ_VR_TAU, MTJ_VR_Q and MTJ_VR_QD must be defined"
#endif

#define STR2(x) #x
#define STR(x) STR2(x)

enum {
  NQ = MTJ_NQ,
  NV = MTJ_NV,
  VR_H = MTJ_VR_H,
  VR_Q0 = MTJ_VR_Q0,
  VR_QD0 = MTJ_VR_QD0,
  VR_TAU = MTJ_VR_TAU,
  VR_Q = MTJ_VR_Q,
  VR_QD = MTJ_VR_QD,
  VR_END = VR_QD + NV
};

/* fmi2GetReal and fmi2SetReal look value references up by range, for this layout: from 0, without
 * gaps, h then q0[NQ], qd0[NV], tau[NV], q[NQ], qd[NV]. */
#define LAYOUT_MSG "mtj_config.h: the value references written from model_description.py are not the layout " \
                   "h, q0[NQ], qd0[NV], tau[NV], q[NQ], qd[NV] (from 0, without gaps) that this source implements"
_Static_assert(VR_H == 0, LAYOUT_MSG);
_Static_assert(VR_Q0 == VR_H + 1, LAYOUT_MSG);
_Static_assert(VR_QD0 == VR_Q0 + NQ, LAYOUT_MSG);
_Static_assert(VR_TAU == VR_QD0 + NV, LAYOUT_MSG);
_Static_assert(VR_Q == VR_TAU + NV, LAYOUT_MSG);
_Static_assert(VR_QD == VR_Q + NQ, LAYOUT_MSG);

static const double DEFAULT_H = MTJ_DEFAULT_H;
/* Relative tolerance when comparing communication points with the FMU's own time. */
static const double TIME_TOL = 1e-9;

typedef enum {
  MODE_INSTANTIATED = 1,
  MODE_INIT = 2,
  MODE_STEP_COMPLETE = 4,
  MODE_TERMINATED = 8,
  MODE_ERROR = 16
} Mode;

typedef struct {
  char *name;
  fmi2CallbackFunctions cb;
  int logging_on;
  Mode mode;
  mjModel *m;
  mjData *d;
  double h;
  double q0[NQ];
  double qd0[NV];
  double q0_default[NQ];
  double qd0_default[NV];
  double tau[NV];
  double t_start;
  int warnings_seen[mjNWARNING];
} Instance;

/* A saved FMU state: the instance's values and MuJoCo's full integration state. */
#define STATE_MAGIC 0x4d544a53u /* "MTJS" */
typedef struct {
  uint32_t magic;
  uint32_t nq, nv;
  uint32_t mode;
  uint32_t nstate;
  double h;
  double t_start;
  double q0[NQ];
  double qd0[NV];
  double tau[NV];
  double mjstate[]; /* mj_getState(..., mjSTATE_INTEGRATION) */
} SavedState;

/* ---------------------------------------------------------------- logging and MuJoCo errors -- */

static void log_msg(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
  if (!inst || !inst->cb.logger) return;
  if (status == fmi2OK && !inst->logging_on) return;
  char buf[1024];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  /* The logger's message is a printf format: pass the text itself with '%' doubled, so that importers
   * which cannot read variadic arguments (ctypes callbacks) still see the whole message. */
  char escaped[2 * sizeof buf];
  size_t j = 0;
  for (size_t i = 0; buf[i] && j + 2 < sizeof escaped; i++) {
    if (buf[i] == '%') escaped[j++] = '%';
    escaped[j++] = buf[i];
  }
  escaped[j] = 0;
  inst->cb.logger(inst->cb.componentEnvironment, inst->name, status, category, escaped);
}

#define LOG_ERROR(inst, ...) log_msg((inst), fmi2Error, "logStatusError", __VA_ARGS__)
#define LOG_WARN(inst, ...) log_msg((inst), fmi2Warning, "logStatusWarning", __VA_ARGS__)
#define LOG_CALL(inst, ...) log_msg((inst), fmi2OK, "logCalls", __VA_ARGS__)

/* MuJoCo errors and warnings, thread by thread.
 *
 * MuJoCo hands every message to the calling thread's log handler if it has one, else to the
 * process-wide one (mju_setLogHandler; by default that one calls the legacy mju_user_error /
 * mju_user_warning, or prints and exit()s on an error). A process-wide handler of ours would have to
 * be swapped in and out around each call, and with two instances stepped on two threads (libcosim
 * does this) one thread would put the host's back while the other is inside mj_step; two copies of
 * this binary in one process (two FMUs, or FMPy loading one FMU per instance from its own directory)
 * do not even share a counter that could order the swaps. So the handler is installed for the
 * calling thread only, for the duration of each guarded call, the way MuJoCo's compiler and its
 * Python bindings catch errors: with _mjPRIVATE_setTlsLogHandler, exported by libmujoco (declared in
 * its src/engine/engine_util_errmem.h and python/mujoco/private.h, not in the installed headers;
 * the FMU ships the very libmujoco it was linked against, and links with -z defs so that a
 * libmujoco without it fails the build, not the importer). Messages of MuJoCo calls on threads
 * where no guarded call of ours runs never reach us: they go to whatever the host installed.
 *
 * A guarded call records its instance and its jmp_buf in a thread-local Guard; the handler jumps back
 * to it on an error (mju_error must not return, or MuJoCo exit()s) and logs a warning to its
 * instance. */
MJAPI mjfLogHandler _mjPRIVATE_setTlsLogHandler(mjfLogHandler handler);
MJAPI mjfLogHandler _mjPRIVATE_getGlobalLogHandler(void);

typedef struct Guard {
  Instance *inst;
  jmp_buf jump;
  mjfLogHandler outer_handler; /* this thread's log handler before ours (NULL: the process-wide one) */
  struct Guard *outer;         /* the guarded call of ours this one runs inside, on this thread */
} Guard;

static _Thread_local Guard *mj_guard = NULL;
static _Thread_local char mj_message[512];

/* MuJoCo's legacy text of a message, "function: subject", what mju_user_error/warning receive (MuJoCo
 * formats it into 2048 bytes); cut to `size`. */
static size_t append(char *out, size_t size, size_t j, const char *s) {
  while (*s && j + 1 < size) out[j++] = *s++;
  out[j] = 0;
  return j;
}

static void legacy_text(const mjLogMessage *msg, char *out, size_t size) {
  size_t j = 0;
  if (msg->func) j = append(out, size, append(out, size, 0, msg->func), ": ");
  append(out, size, j, msg->subject);
}

static void on_mj_log(const mjLogMessage *msg) {
  Guard *g = mj_guard; /* never NULL while this thread's handler is ours: see MJ_GUARDED */
  if (g && msg->level == mjLOG_ERROR) {
    legacy_text(msg, mj_message, sizeof mj_message);
    longjmp(g->jump, 1);
  }
  if (g && msg->level == mjLOG_WARNING) {
    char text[2048];
    legacy_text(msg, text, sizeof text);
    LOG_WARN(g->inst, "MuJoCo: %s", text);
    return;
  }
  /* Info and debug messages (timing diagnostics, opt-in through MUJOCO_LOG_TOPICS) go where they
   * would have gone without us. */
  mjfLogHandler next = g && g->outer_handler ? g->outer_handler : _mjPRIVATE_getGlobalLogHandler();
  if (next) next(msg);
}

/* MuJoCo's timer callback is process-wide too, and only profiles: MuJoCo's Python bindings (which may
 * share this libmujoco: same SONAME) install one, mjcb_time, that doubles the cost of a step. Every
 * guarded call takes it out of mjcb_time (an atomic exchange, as another copy of this binary may be
 * doing the same under its own lock) and this binary holds it while any of its guarded calls runs, on
 * any thread (a count under a mutex); when the count is back to 0 it is put back, unless someone set
 * another meanwhile (a compare-and-swap from NULL). So the host's timer is always either in mjcb_time
 * or held by exactly one copy, which puts it back. A host thread stepping a model of its own while an
 * FMU call runs profiles without a timer (zero times), or an FMU step runs with one (slower): no more. */
static pthread_mutex_t timer_lock = PTHREAD_MUTEX_INITIALIZER;
static long timer_users = 0;
static mjfTime held_timer = NULL;

static void timer_off(void) {
  pthread_mutex_lock(&timer_lock);
  timer_users++;
  if (__atomic_load_n(&mjcb_time, __ATOMIC_RELAXED)) {
    mjfTime t = __atomic_exchange_n(&mjcb_time, NULL, __ATOMIC_ACQ_REL);
    if (t) held_timer = t; /* (one taken again after it was put back, or a newer one of the host) */
  }
  pthread_mutex_unlock(&timer_lock);
}

static void timer_back(void) {
  pthread_mutex_lock(&timer_lock);
  if (--timer_users == 0 && held_timer) {
    mjfTime none = NULL;
    __atomic_compare_exchange_n(&mjcb_time, &none, held_timer, 0, __ATOMIC_ACQ_REL, __ATOMIC_RELAXED);
    held_timer = NULL;
  }
  pthread_mutex_unlock(&timer_lock);
}

/* Runs `body` with MuJoCo errors turned into a jump to `on_error` (which may return; `body` must not).
 * Guarded calls nest (on one thread, last in first out), also across copies of this binary. */
#define MJ_GUARDED(inst, body, on_error)                              \
  do {                                                                \
    Guard g_;                                                         \
    g_.inst = (inst);                                                 \
    g_.outer = mj_guard;                                              \
    timer_off();                                                      \
    mj_guard = &g_;                                                   \
    g_.outer_handler = _mjPRIVATE_setTlsLogHandler(on_mj_log);        \
    if (setjmp(g_.jump) == 0) {                                       \
      body;                                                           \
      GUARD_END();                                                    \
    } else {                                                          \
      GUARD_END();                                                    \
      on_error;                                                       \
    }                                                                 \
  } while (0)

#define GUARD_END()                                                   \
  do {                                                                \
    _mjPRIVATE_setTlsLogHandler(g_.outer_handler);                    \
    mj_guard = g_.outer;                                              \
    timer_back();                                                     \
  } while (0)

/* ------------------------------------------------------------------------------ helpers -- */

static int check_instance(fmi2Component c, const char *fn, int allowed) {
  Instance *inst = (Instance *)c;
  if (!inst) return 0;
  if (!(inst->mode & allowed)) {
    static const char *names[] = {"", "instantiated", "initializationMode", "", "stepComplete", "", "", "",
                                  "terminated"};
    const char *mode = inst->mode == MODE_ERROR ? "error" : (inst->mode < 9 ? names[inst->mode] : "?");
    LOG_ERROR(inst, "%s: not allowed in state %s", fn, mode);
    return 0;
  }
  return 1;
}

static fmi2Status fail(Instance *inst, const char *fn, const char *what) {
  LOG_ERROR(inst, "%s: %s", fn, what);
  return fmi2Error;
}

/* Copies the instance's initial state into MuJoCo's data and recomputes derived quantities. */
static int apply_initial_state(Instance *inst) {
  int ok = 1;
  MJ_GUARDED(inst, {
    mj_resetData(inst->m, inst->d);
    memcpy(inst->d->qpos, inst->q0, sizeof inst->q0);
    memcpy(inst->d->qvel, inst->qd0, sizeof inst->qd0);
    memcpy(inst->d->qfrc_applied, inst->tau, sizeof inst->tau);
    inst->d->time = inst->t_start;
    mj_forward(inst->m, inst->d);
    for (int w = 0; w < mjNWARNING; w++) inst->warnings_seen[w] = inst->d->warning[w].number;
  }, {
    LOG_ERROR(inst, "initial state: MuJoCo error: %s", mj_message);
    ok = 0;
  });
  return ok;
}

static void reset_values(Instance *inst) {
  inst->h = DEFAULT_H;
  memcpy(inst->q0, inst->q0_default, sizeof inst->q0);
  memcpy(inst->qd0, inst->qd0_default, sizeof inst->qd0);
  memset(inst->tau, 0, sizeof inst->tau);
  inst->t_start = 0.0;
}

/* Reads resources/<id>.xml from an fmi2Instantiate resource location ("file:///dir" or "file:/dir"). */
static char *model_path_from_uri(const char *uri) {
  if (!uri) return NULL;
  const char *p = uri;
  if (strncmp(p, "file://", 7) == 0) {
    p += 7;
    if (strncmp(p, "localhost/", 10) == 0) p += 9;
  } else if (strncmp(p, "file:", 5) == 0) {
    p += 5;
  } else {
    return NULL;
  }
  size_t n = strlen(p);
  char *path = malloc(n + strlen(STR(MODEL_IDENTIFIER)) + 8);
  if (!path) return NULL;
  /* percent-decode */
  size_t j = 0;
  for (size_t i = 0; i < n; i++) {
    if (p[i] == '%' && i + 2 < n) {
      char hex[3] = {p[i + 1], p[i + 2], 0};
      path[j++] = (char)strtol(hex, NULL, 16);
      i += 2;
    } else {
      path[j++] = p[i];
    }
  }
  while (j > 1 && path[j - 1] == '/') j--;
  path[j] = 0;
  strcat(path, "/" STR(MODEL_IDENTIFIER) ".xml");
  return path;
}

static char *copy_string(const char *s) {
  size_t n = strlen(s) + 1;
  char *c = malloc(n);
  if (c) memcpy(c, s, n);
  return c;
}

static mjModel *load_model(Instance *inst, const char *path, char *err, int err_size) {
  mjModel *m = NULL;
  MJ_GUARDED(inst, { m = mj_loadXML(path, NULL, err, err_size); }, {
    snprintf(err, (size_t)err_size, "%s", mj_message);
    return NULL;
  });
  return m;
}

static mjData *make_data(Instance *inst) {
  mjData *d = NULL;
  MJ_GUARDED(inst, { d = mj_makeData(inst->m); }, { return NULL; });
  return d;
}

static void free_instance_memory(Instance *inst) {
  if (!inst) return;
  if (inst->d) mj_deleteData(inst->d);
  if (inst->m) mj_deleteModel(inst->m);
  free(inst->name);
  free(inst);
}

/* ------------------------------------------------------------------- FMI common functions -- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
  Instance *inst = (Instance *)c;
  if (!inst) return fmi2Error;
  (void)nCategories;
  (void)categories;
  inst->logging_on = loggingOn ? 1 : 0;
  return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
  (void)visible;
  Instance *inst = calloc(1, sizeof(Instance));
  if (!inst) return NULL;
  inst->name = copy_string(instanceName ? instanceName : "");
  if (functions) inst->cb = *functions;
  inst->logging_on = loggingOn ? 1 : 0;

  if (fmuType != fmi2CoSimulation) {
    LOG_ERROR(inst, "fmi2Instantiate: this FMU supports Co-Simulation only");
    free_instance_memory(inst);
    return NULL;
  }
  if (!fmuGUID || strcmp(fmuGUID, MTJ_GUID) != 0) {
    LOG_ERROR(inst, "fmi2Instantiate: GUID mismatch: got '%s', this binary is '%s'", fmuGUID ? fmuGUID : "(null)",
              MTJ_GUID);
    free_instance_memory(inst);
    return NULL;
  }
  char *path = model_path_from_uri(fmuResourceLocation);
  if (!path) {
    LOG_ERROR(inst, "fmi2Instantiate: resource location '%s' is not a file: URI",
              fmuResourceLocation ? fmuResourceLocation : "(null)");
    free_instance_memory(inst);
    return NULL;
  }
  char err[1024] = "";
  inst->m = load_model(inst, path, err, sizeof err);
  if (!inst->m) {
    LOG_ERROR(inst, "fmi2Instantiate: cannot load model '%s': %s", path, err);
    free(path);
    free_instance_memory(inst);
    return NULL;
  }
  if (inst->m->nq != NQ || inst->m->nv != NV) {
    LOG_ERROR(inst, "fmi2Instantiate: model '%s' has nq=%d nv=%d, this binary was built for nq=%d nv=%d", path,
              (int)inst->m->nq, (int)inst->m->nv, NQ, NV);
    free(path);
    free_instance_memory(inst);
    return NULL;
  }
  free(path);
  inst->m->opt.integrator = mjINT_RK4;
  inst->d = make_data(inst);
  if (!inst->d) {
    LOG_ERROR(inst, "fmi2Instantiate: cannot allocate MuJoCo data: %s", mj_message);
    free_instance_memory(inst);
    return NULL;
  }
  /* Default initial state: the model's first keyframe if it has one, otherwise qpos0 at rest. */
  if (inst->m->nkey > 0) {
    memcpy(inst->q0_default, inst->m->key_qpos, sizeof inst->q0_default);
    memcpy(inst->qd0_default, inst->m->key_qvel, sizeof inst->qd0_default);
  } else {
    memcpy(inst->q0_default, inst->m->qpos0, sizeof inst->q0_default);
    memset(inst->qd0_default, 0, sizeof inst->qd0_default);
  }
  reset_values(inst);
  inst->mode = MODE_INSTANTIATED;
  LOG_CALL(inst, "fmi2Instantiate: MuJoCo %s, nq=%d, nv=%d", mj_versionString(), NQ, NV);
  return inst;
}

void fmi2FreeInstance(fmi2Component c) {
  Instance *inst = (Instance *)c;
  if (!inst) return;
  LOG_CALL(inst, "fmi2FreeInstance");
  free_instance_memory(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  (void)toleranceDefined;
  (void)tolerance;
  (void)stopTimeDefined;
  (void)stopTime;
  if (!check_instance(c, "fmi2SetupExperiment", MODE_INSTANTIATED)) return fmi2Error;
  Instance *inst = (Instance *)c;
  if (!isfinite(startTime)) return fail(inst, "fmi2SetupExperiment", "startTime is not finite");
  inst->t_start = startTime;
  return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  if (!check_instance(c, "fmi2EnterInitializationMode", MODE_INSTANTIATED)) return fmi2Error;
  Instance *inst = (Instance *)c;
  if (!apply_initial_state(inst)) {
    inst->mode = MODE_ERROR;
    return fmi2Error;
  }
  inst->mode = MODE_INIT;
  return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  if (!check_instance(c, "fmi2ExitInitializationMode", MODE_INIT)) return fmi2Error;
  Instance *inst = (Instance *)c;
  if (!apply_initial_state(inst)) {
    inst->mode = MODE_ERROR;
    return fmi2Error;
  }
  inst->mode = MODE_STEP_COMPLETE;
  return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
  if (!check_instance(c, "fmi2Terminate", MODE_STEP_COMPLETE | MODE_ERROR)) return fmi2Error;
  ((Instance *)c)->mode = MODE_TERMINATED;
  return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
  Instance *inst = (Instance *)c;
  if (!inst) return fmi2Error;
  reset_values(inst);
  MJ_GUARDED(inst, { mj_resetData(inst->m, inst->d); }, {
    LOG_ERROR(inst, "fmi2Reset: MuJoCo error: %s", mj_message);
    inst->mode = MODE_ERROR;
    return fmi2Error;
  });
  inst->mode = MODE_INSTANTIATED;
  return fmi2OK;
}

/* ---------------------------------------------------------------------- getting values -- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  if (!check_instance(c, "fmi2GetReal", MODE_INIT | MODE_STEP_COMPLETE | MODE_TERMINATED | MODE_ERROR))
    return fmi2Error;
  Instance *inst = (Instance *)c;
  if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2GetReal", "NULL array");
  for (size_t i = 0; i < nvr; i++) {
    fmi2ValueReference r = vr[i];
    if (r == VR_H) value[i] = inst->h;
    else if (r >= VR_Q0 && r < VR_QD0) value[i] = inst->q0[r - VR_Q0];
    else if (r >= VR_QD0 && r < VR_TAU) value[i] = inst->qd0[r - VR_QD0];
    else if (r >= VR_TAU && r < VR_Q) value[i] = inst->tau[r - VR_TAU];
    else if (r >= VR_Q && r < VR_QD) value[i] = inst->d->qpos[r - VR_Q];
    else if (r >= VR_QD && r < VR_END) value[i] = inst->d->qvel[r - VR_QD];
    else {
      LOG_ERROR(inst, "fmi2GetReal: unknown value reference %u", (unsigned)r);
      return fmi2Error;
    }
  }
  return fmi2OK;
}

static fmi2Status no_variables(fmi2Component c, const char *fn, size_t nvr, const fmi2ValueReference vr[]) {
  Instance *inst = (Instance *)c;
  if (!inst) return fmi2Error;
  if (nvr == 0) return fmi2OK;
  LOG_ERROR(inst, "%s: unknown value reference %u (this FMU declares Real variables only)", fn,
            vr ? (unsigned)vr[0] : 0u);
  return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  (void)value;
  return no_variables(c, "fmi2GetInteger", nvr, vr);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
  (void)value;
  return no_variables(c, "fmi2GetBoolean", nvr, vr);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
  (void)value;
  return no_variables(c, "fmi2GetString", nvr, vr);
}

/* ---------------------------------------------------------------------- setting values -- */

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  if (!check_instance(c, "fmi2SetReal", MODE_INSTANTIATED | MODE_INIT | MODE_STEP_COMPLETE)) return fmi2Error;
  Instance *inst = (Instance *)c;
  if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2SetReal", "NULL array");
  const int can_set_parameters = inst->mode & (MODE_INSTANTIATED | MODE_INIT);
  /* Validate everything first so that a rejected call changes nothing. */
  for (size_t i = 0; i < nvr; i++) {
    fmi2ValueReference r = vr[i];
    if (r >= VR_END) {
      LOG_ERROR(inst, "fmi2SetReal: unknown value reference %u", (unsigned)r);
      return fmi2Error;
    }
    if (r >= VR_Q) {
      LOG_ERROR(inst, "fmi2SetReal: value reference %u is an output and cannot be set", (unsigned)r);
      return fmi2Error;
    }
    if (!isfinite(value[i])) {
      LOG_ERROR(inst, "fmi2SetReal: value reference %u: value %g is not finite (rejected)", (unsigned)r, value[i]);
      return fmi2Error;
    }
    if (r < VR_TAU && !can_set_parameters) {
      LOG_ERROR(inst, "fmi2SetReal: value reference %u is a fixed parameter, settable only before "
                      "fmi2ExitInitializationMode", (unsigned)r);
      return fmi2Error;
    }
    if (r == VR_H && !(value[i] > 0.0)) {
      LOG_ERROR(inst, "fmi2SetReal: h = %g must be > 0", value[i]);
      return fmi2Error;
    }
  }
  int initial_changed = 0;
  for (size_t i = 0; i < nvr; i++) {
    fmi2ValueReference r = vr[i];
    if (r == VR_H) inst->h = value[i];
    else if (r < VR_QD0) { inst->q0[r - VR_Q0] = value[i]; initial_changed = 1; }
    else if (r < VR_TAU) { inst->qd0[r - VR_QD0] = value[i]; initial_changed = 1; }
    else inst->tau[r - VR_TAU] = value[i];
  }
  /* In initialisation mode the outputs follow the parameters at once (they are initial unknowns). */
  if (initial_changed && inst->mode == MODE_INIT && !apply_initial_state(inst)) {
    inst->mode = MODE_ERROR;
    return fmi2Error;
  }
  return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
  (void)value;
  return no_variables(c, "fmi2SetInteger", nvr, vr);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
  (void)value;
  return no_variables(c, "fmi2SetBoolean", nvr, vr);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
  (void)value;
  return no_variables(c, "fmi2SetString", nvr, vr);
}

/* --------------------------------------------------------------------------- FMU state -- */

static size_t saved_state_size(const Instance *inst) {
  return sizeof(SavedState) + sizeof(double) * (size_t)mj_stateSize(inst->m, mjSTATE_INTEGRATION);
}

static void save_into(const Instance *inst, SavedState *s) {
  s->magic = STATE_MAGIC;
  s->nq = NQ;
  s->nv = NV;
  s->mode = (uint32_t)inst->mode;
  s->nstate = (uint32_t)mj_stateSize(inst->m, mjSTATE_INTEGRATION);
  s->h = inst->h;
  s->t_start = inst->t_start;
  memcpy(s->q0, inst->q0, sizeof s->q0);
  memcpy(s->qd0, inst->qd0, sizeof s->qd0);
  memcpy(s->tau, inst->tau, sizeof s->tau);
  mj_getState(inst->m, inst->d, s->mjstate, mjSTATE_INTEGRATION);
}

static const char *state_problem(const Instance *inst, const SavedState *s) {
  if (s->magic != STATE_MAGIC) return "not a state of this FMU";
  if (s->nq != NQ || s->nv != NV) return "state was saved by an FMU of another size";
  if (s->nstate != (uint32_t)mj_stateSize(inst->m, mjSTATE_INTEGRATION)) return "MuJoCo state size differs";
  if (s->mode != MODE_INSTANTIATED && s->mode != MODE_INIT && s->mode != MODE_STEP_COMPLETE &&
      s->mode != MODE_TERMINATED)
    return "state has an invalid mode";
  return NULL;
}

static fmi2Status restore_from(Instance *inst, const SavedState *s, const char *fn) {
  const char *problem = state_problem(inst, s);
  if (problem) return fail(inst, fn, problem);
  inst->h = s->h;
  inst->t_start = s->t_start;
  memcpy(inst->q0, s->q0, sizeof s->q0);
  memcpy(inst->qd0, s->qd0, sizeof s->qd0);
  memcpy(inst->tau, s->tau, sizeof s->tau);
  MJ_GUARDED(inst, {
    mj_setState(inst->m, inst->d, s->mjstate, mjSTATE_INTEGRATION);
    mj_forward(inst->m, inst->d);
  }, {
    LOG_ERROR(inst, "%s: MuJoCo error: %s", fn, mj_message);
    inst->mode = MODE_ERROR;
    return fmi2Error;
  });
  for (int w = 0; w < mjNWARNING; w++) inst->warnings_seen[w] = inst->d->warning[w].number;
  inst->mode = (Mode)s->mode;
  return fmi2OK;
}

#define STATE_MODES (MODE_INSTANTIATED | MODE_INIT | MODE_STEP_COMPLETE | MODE_TERMINATED)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
  if (!check_instance(c, "fmi2GetFMUstate", STATE_MODES)) return fmi2Error;
  Instance *inst = (Instance *)c;
  if (!FMUstate) return fail(inst, "fmi2GetFMUstate", "NULL state pointer");
  SavedState *s = (SavedState *)*FMUstate;
  if (!s) {
    s = malloc(saved_state_size(inst));
    if (!s) return fail(inst, "fmi2GetFMUstate", "out of memory");
  } else if (state_problem(inst, s)) {
    return fail(inst, "fmi2GetFMUstate", "the state passed in to be overwritten is not a state of this FMU");
  }
  save_into(inst, s);
  *FMUstate = s;
  return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
  if (!check_instance(c, "fmi2SetFMUstate", STATE_MODES)) return fmi2Error;
  Instance *inst = (Instance *)c;
  if (!FMUstate) return fail(inst, "fmi2SetFMUstate", "NULL state");
  return restore_from(inst, (const SavedState *)FMUstate, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
  if (!c) return fmi2Error;
  if (!FMUstate) return fmi2OK;
  free(*FMUstate);
  *FMUstate = NULL;
  return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
  Instance *inst = (Instance *)c;
  if (!inst) return fmi2Error;
  if (!FMUstate || !size) return fail(inst, "fmi2SerializedFMUstateSize", "NULL argument");
  *size = saved_state_size(inst);
  return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
  Instance *inst = (Instance *)c;
  if (!inst) return fmi2Error;
  if (!FMUstate || !serializedState) return fail(inst, "fmi2SerializeFMUstate", "NULL argument");
  if (size < saved_state_size(inst)) return fail(inst, "fmi2SerializeFMUstate", "buffer too small");
  memcpy(serializedState, FMUstate, saved_state_size(inst));
  return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
  Instance *inst = (Instance *)c;
  if (!inst) return fmi2Error;
  if (!serializedState || !FMUstate) return fail(inst, "fmi2DeSerializeFMUstate", "NULL argument");
  if (size != saved_state_size(inst)) return fail(inst, "fmi2DeSerializeFMUstate", "wrong size for this FMU");
  SavedState *s = malloc(size);
  if (!s) return fail(inst, "fmi2DeSerializeFMUstate", "out of memory");
  memcpy(s, serializedState, size);
  const char *problem = state_problem(inst, s);
  if (problem) {
    free(s);
    return fail(inst, "fmi2DeSerializeFMUstate", problem);
  }
  if (*FMUstate) free(*FMUstate);
  *FMUstate = s;
  return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
  (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
  if (!c) return fmi2Error;
  return fail((Instance *)c, "fmi2GetDirectionalDerivative", "not provided (providesDirectionalDerivative=false)");
}

/* ------------------------------------------------------------------- Co-Simulation -- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
  (void)vr, (void)order, (void)value;
  if (!c) return fmi2Error;
  if (nvr == 0) return fmi2OK;
  return fail((Instance *)c, "fmi2SetRealInputDerivatives", "not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
  (void)vr, (void)order, (void)value;
  if (!c) return fmi2Error;
  if (nvr == 0) return fmi2OK;
  return fail((Instance *)c, "fmi2GetRealOutputDerivatives", "not supported (maxOutputDerivativeOrder=0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real H, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
  (void)noSetFMUStatePriorToCurrentPoint;
  if (!check_instance(c, "fmi2DoStep", MODE_STEP_COMPLETE)) return fmi2Error;
  Instance *inst = (Instance *)c;
  if (!isfinite(t) || !isfinite(H) || !(H > 0.0)) {
    LOG_ERROR(inst, "fmi2DoStep: invalid step t=%g H=%g (H must be finite and > 0)", t, H);
    return fmi2Error;
  }
  const double now = inst->d->time;
  if (fabs(t - now) > TIME_TOL * fmax(1.0, fabs(now))) {
    LOG_ERROR(inst, "fmi2DoStep: currentCommunicationPoint %.17g differs from the FMU's time %.17g", t, now);
    return fmi2Error;
  }
  /* n equal substeps of at most h: the step ends exactly at t + H. */
  double ratio = H / inst->h;
  long n = (long)ceil(ratio - TIME_TOL * fmax(1.0, ratio));
  if (n < 1) n = 1;
  const double sub = H / (double)n;
  memcpy(inst->d->qfrc_applied, inst->tau, sizeof inst->tau);
  inst->m->opt.timestep = sub;
  MJ_GUARDED(inst, {
    for (long i = 0; i < n; i++) mj_step(inst->m, inst->d);
  }, {
    LOG_ERROR(inst, "fmi2DoStep: MuJoCo error at t=%.17g: %s", inst->d->time, mj_message);
    inst->mode = MODE_ERROR;
    return fmi2Error;
  });
  inst->d->time = t + H;
  /* MuJoCo resets the data and warns when the state becomes non-finite: that is a failed step. */
  static const int bad[] = {mjWARN_BADQPOS, mjWARN_BADQVEL, mjWARN_BADQACC, mjWARN_BADCTRL};
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    int w = bad[i];
    if (inst->d->warning[w].number != inst->warnings_seen[w]) {
      LOG_ERROR(inst, "fmi2DoStep: simulation diverged in [%.17g, %.17g] (MuJoCo warning %d, info %d)", t, t + H,
                w, inst->d->warning[w].lastinfo);
      for (int k = 0; k < mjNWARNING; k++) inst->warnings_seen[k] = inst->d->warning[k].number;
      inst->mode = MODE_ERROR;
      return fmi2Error;
    }
  }
  return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
  if (!c) return fmi2Error;
  return fail((Instance *)c, "fmi2CancelStep", "doStep is synchronous; there is nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
  (void)s, (void)value;
  if (!c) return fmi2Error;
  return fail((Instance *)c, "fmi2GetStatus", "not supported (doStep is synchronous)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
  Instance *inst = (Instance *)c;
  if (!inst) return fmi2Error;
  if (s == fmi2LastSuccessfulTime && value) {
    *value = inst->d->time;
    return fmi2OK;
  }
  return fail(inst, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is provided");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
  (void)s, (void)value;
  if (!c) return fmi2Error;
  return fail((Instance *)c, "fmi2GetIntegerStatus", "not supported");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
  (void)s, (void)value;
  if (!c) return fmi2Error;
  return fail((Instance *)c, "fmi2GetBooleanStatus", "not supported");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
  (void)s, (void)value;
  if (!c) return fmi2Error;
  return fail((Instance *)c, "fmi2GetStringStatus", "not supported");
}
