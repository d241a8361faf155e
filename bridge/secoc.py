"""SecOC-style authentication of frames: a truncated MAC over (stream, freshness value, frames).

E2E (:mod:`bridge.e2e`) detects corruption, repetition and loss, but anyone on the bus can compute its
CRC. Authentication adds what a third party cannot compute: a MAC under a key the two nodes share
(AES-128-CMAC through ``cryptography``, the AUTOSAR SecOC choice, or HMAC-SHA256 from the standard
library), truncated to :data:`MAC_BITS`, over the frames and a *freshness value* (FV): a 64-bit counter
per stream, sent truncated to its low :data:`FV_BITS`, that the receiver reconstructs and never
accepts twice. What is protected (``security.scope``): ``commands`` — the frames that can move the
plant (COMMAND_k, and CTRL_STATUS, whose NO_COMMAND fault and state drive the plant's lockstep and
its end); ``all`` (default) — also the plant's SYNC, SENSOR_k and PLANT_STATUS (a forged sensor set
would have the genuine controller compute a command from lies).

Layout, by frame format:

- **Classical CAN** (8 bytes, full already): one *authenticator frame* per set a node sends at once
  (a tick's SYNC + sensor frames, a tick's command frames, one heartbeat), on an ID of its own
  (:data:`AUTH_IDS`): byte 0 = the set's counter (the protection's, which must fit the low nibble,
  ``Auth_Counter``) and its number of frames (high nibble, ``Auth_Frames``), bytes 1–2 = FV low 16
  bits (little endian), bytes 3–7 = the 40-bit MAC over
  (authenticator ID, full FV, byte 0, then each frame's ID, length and payload, in set order). The
  receiver holds a protected frame until an authenticator covers it.
- **CAN FD**: the authenticator rides in the frame, a 7-byte trailer (FV low 16 bits, 40-bit MAC) at
  the end of each protected frame; the stream is the frame's ID; the MAC is over (ID, full FV, the
  payload with a zero trailer and its E2E CRC), and the E2E CRC is then computed over the whole frame.

The receiver, in this order (:class:`bridge.link.Link`): a frame byte-identical to the last one it
accepted on its ID, or an authenticator byte-identical to one of the last that verified on its stream
(the protection's recent window, ``counter_window``: 8 with E2E's 4-bit counter), is a *repeat* (a
lockstep retransmission, which must stay recognisable: the plant resends tick n's frames unchanged and
the controller answers a repeated SYNC(n) again with its same frames, authenticator included) and is
passed on flagged, never as new data (if the frames it covers are held again because E2E refused their
first copies after a gap, they go to E2E once more — only then: a copy of a recent authenticator whose
frames were accepted re-offers nothing); then E2E's stateless CRC check (``crc``); then authentication,
whose rejections are counted by reason (:data:`REASONS`):

- ``replay``          — an FV accepted already: a copy of an earlier authentic frame (CAN FD: its MAC
                        verifies; classical: an authenticator is judged by its FV first, as the frames
                        it covered are long gone);
- ``stale_freshness`` — an FV older than the acceptance window (:data:`WINDOW` values behind the
                        newest accepted);
- ``bad_mac``         — the MAC does not verify against the frames received (forged, corrupted, another
                        key);
- ``unauthenticated`` — (classical) a protected frame no valid authenticator covered: a forgery, a
                        replayed old frame, or a genuine frame whose authenticator was lost;
- ``incomplete``      — (classical) an authenticator whose frames never all arrived (lost on the way, or
                        a forgery for a slot nobody sent frames in);

and only the frames of a verified set go on to E2E's counter supervision, so a forged frame with a
valid CRC and the expected counter never disturbs it. The window accepts an FV not yet seen up to
:data:`WINDOW` behind the newest (frames reordered or delayed by the bus still verify; E2E then judges
their counters). Every rejected frame is counted once: held frames when their slot passes (a newer set
verified, or the hold is full) or, for what is still held when the node ends, in :meth:`figures`.
"""

from __future__ import annotations

import hashlib
import hmac
import itertools
import os
import stat
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import can

from bridge.errors import BadInput, RunFailed

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.cmac import CMAC

FV_BITS = 16
MAC_BITS = 40
TRAILER_BYTES = (FV_BITS + MAC_BITS) // 8  # CAN FD: FV + MAC at the end of each protected frame
WINDOW = 64  # FVs this far behind the newest accepted may still arrive (once)
HOLD_MAX = 32  # protected frames held per (ID, counter) waiting for an authenticator
TRIES_MAX = 64  # combinations of held frames one authenticator is checked against
REASONS = ("bad_mac", "replay", "stale_freshness", "unauthenticated", "incomplete")
SCOPES = ("all", "commands")
MACS = {"aes-cmac": 16, "hmac-sha256": 32}  # algorithm -> key bytes
ENV_KEY_FILE = "MTJSIM_KEY_FILE"
KEY_MISMATCH_FAILURES = 3  # start-up: this many of the peer's authenticators failing, none verifying

ID_AUTH_PLANT = 0x1F0  # authenticates SYNC(n) + SENSOR_k of tick n
ID_AUTH_CTRL = 0x2F0  # authenticates COMMAND_k of tick n
ID_AUTH_PLANT_STATUS = 0x702
ID_AUTH_CTRL_STATUS = 0x703
AUTH_IDS = (ID_AUTH_PLANT, ID_AUTH_CTRL, ID_AUTH_PLANT_STATUS, ID_AUTH_CTRL_STATUS)
AUTH_SIGNALS = (("Auth_Counter", 0, 4), ("Auth_Frames", 4, 4), ("Auth_FV", 8, 16), ("Auth_MAC", 24, 40))
# byte 0 of an authenticator: the set's counter (the protection's, which must fit these bits) | its frames
AUTH_COUNTER_BITS = AUTH_SIGNALS[0][2]
AUTH_COUNTER_MASK = (1 << AUTH_COUNTER_BITS) - 1
AUTH_FRAMES_MASK = (1 << AUTH_SIGNALS[1][2]) - 1


class KeyFileError(BadInput, ValueError):
    """A key file that cannot be used; the message says why (never what the key is)."""


class KeyMismatch(RunFailed):
    """The peer's frames fail authentication at start-up: the two nodes do not share a key."""


class CounterTooWide(BadInput, ValueError):
    """A protection whose counter does not fit an authenticator frame's counter field (classical CAN)."""


def check_protection(streams: Streams | None, protection) -> None:
    """Classical CAN: an authenticator frame names its set by the set's counter, in its Auth_Counter field;
    a protection whose counter is wider cannot be authenticated that way (CAN FD's trailer can)."""
    if streams is not None and not streams.fd and protection.counter_modulus > 1 << AUTH_COUNTER_BITS:
        raise CounterTooWide(
            f"bus.protection = {protection.name}: its {protection.counter_bits}-bit counter does not fit the "
            f"{AUTH_COUNTER_BITS}-bit counter of an authenticator frame (security.auth = secoc on classical CAN); "
            "use bus.fd = true (the authenticator rides in each frame) or security.auth = none")


# -- keys -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Key:
    algorithm: str
    secret: bytes
    source: str = ""  # where it came from, for messages (a path; never the key)

    @property
    def key_id(self) -> str:
        """A fingerprint that names the key in messages and summaries without revealing it."""
        return hashlib.sha256(b"mtjsim key id\0" + self.secret).hexdigest()[:8]

    def __repr__(self) -> str:  # never print the secret, even by accident
        return f"Key({self.algorithm}, id {self.key_id}, from {self.source or '?'})"


def new_key_file(path: Path, algorithm: str = "aes-cmac") -> Path:
    """Writes a fresh random key for `algorithm` to `path` (hex, mode 0600, created, never overwritten)."""
    secret = os.urandom(MACS[algorithm])
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secret.hex() + "\n")
    return Path(path)


def read_key_file(path: str | Path, algorithm: str) -> Key:
    """The key in `path`: hex text (or raw bytes) of the length `algorithm` needs, readable by its owner
    only. KeyFileError naming the file and the reason otherwise."""
    path = Path(path)
    try:
        st = path.stat()
        raw = path.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"cannot read key file {str(path)!r}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"key file {str(path)!r} is not a regular file")
    if st.st_mode & 0o077:
        raise KeyFileError(f"key file {str(path)!r} is readable by others (mode {stat.S_IMODE(st.st_mode):04o}): "
                        f"chmod 600 it")
    need = MACS[algorithm]
    text = raw.strip()
    try:
        secret = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        secret = raw
    if len(secret) != need:
        raise KeyFileError(f"key file {str(path)!r} holds {len(secret)} bytes; {algorithm} needs {need} "
                        f"({2 * need} hex digits; mtjsim key FILE makes one)")
    return Key(algorithm, secret, str(path))


# -- the MAC ------------------------------------------------------------------------------------------


class Mac:
    """The truncated MAC under one key."""

    def __init__(self, key: Key):
        self.key = key
        self.bytes = MAC_BITS // 8
        self._cmac: CMAC | None = None  # (hmac-sha256: none)
        if key.algorithm == "aes-cmac":
            from cryptography.hazmat.primitives.ciphers import algorithms
            from cryptography.hazmat.primitives.cmac import CMAC

            self._cmac = CMAC(algorithms.AES(key.secret))
        elif key.algorithm != "hmac-sha256":
            raise KeyFileError(f"unknown MAC {key.algorithm!r}; valid: {', '.join(MACS)}")

    def tag(self, data: bytes) -> bytes:
        if self._cmac is not None:
            c = self._cmac.copy()
            c.update(data)
            return c.finalize()[: self.bytes]
        return hmac.digest(self.key.secret, data, "sha256")[: self.bytes]

    def verify(self, data: bytes, mac: bytes) -> bool:
        return hmac.compare_digest(self.tag(data), mac)


def _mac_input(stream: int, fv: int, head: bytes, frames) -> bytes:
    parts = [stream.to_bytes(2, "little"), fv.to_bytes(8, "little"), head]
    for frame_id, payload in frames:
        parts += [frame_id.to_bytes(2, "little"), bytes([len(payload)]), payload]
    return b"".join(parts)


# -- freshness ----------------------------------------------------------------------------------------


class FreshnessWindow:
    """The receiver's view of one stream's FVs: the newest accepted, and which of the WINDOW before it."""

    def __init__(self) -> None:
        self.newest = -1
        self._seen: set[int] = set()

    def reconstruct(self, low: int) -> int:
        """The full FV with these low FV_BITS nearest the newest accepted (the first: the low bits)."""
        if self.newest < 0:
            return low
        span = 1 << FV_BITS
        base = (self.newest & ~(span - 1)) | low
        best = min((base - span, base, base + span), key=lambda v: abs(v - self.newest))
        return max(best, 0)

    def verdict(self, fv: int) -> str | None:
        """None if `fv` may be accepted, else the reason it may not."""
        if fv <= self.newest - WINDOW:
            return "stale_freshness"
        if fv in self._seen:
            return "replay"
        return None

    def accept(self, fv: int) -> None:
        self._seen.add(fv)
        if fv > self.newest:
            self.newest = fv
            if len(self._seen) > 4 * WINDOW:
                self._seen = {v for v in self._seen if v > fv - WINDOW}


# -- what is protected ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Streams:
    """Which frames are authenticated, and through which stream: ``sets`` maps an authenticator ID
    (classical) to the IDs of the frames it covers, in order; with ``fd`` each protected frame is its
    own stream."""

    scope: str
    fd: bool
    sets: dict  # auth ID -> tuple of frame IDs
    protected: frozenset  # every frame ID that is authenticated

    @classmethod
    def of(cls, scope: str, fd: bool, sensor_ids, command_ids) -> Streams:
        from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, ID_SYNC

        sets = {ID_AUTH_CTRL: tuple(command_ids), ID_AUTH_CTRL_STATUS: (ID_CTRL_STATUS,)}
        if scope == "all":
            sets[ID_AUTH_PLANT] = (ID_SYNC, *sensor_ids)
            sets[ID_AUTH_PLANT_STATUS] = (ID_PLANT_STATUS,)
        protected = frozenset(i for ids in sets.values() for i in ids)
        return cls(scope, fd, {} if fd else sets, protected)

    def auth_ids(self, sender_ids) -> frozenset:
        """The authenticator IDs a sender of `sender_ids` uses (classical)."""
        return frozenset(a for a, ids in self.sets.items() if ids and ids[0] in sender_ids)

    def auth_of(self, frame_id: int) -> int | None:
        for a, ids in self.sets.items():
            if frame_id in ids:
                return a
        return None


# -- sending ------------------------------------------------------------------------------------------


class Signer:
    """A node's sending side: secures each batch of frames it sends (before the modelled bus)."""

    def __init__(self, mac: Mac, streams: Streams, protection):
        self.mac, self.streams, self.protection = mac, streams, protection
        self._fv: Counter[int] = Counter()
        self.signed = 0  # authenticators made (frames or trailers)

    def _next(self, stream: int) -> int:
        fv = self._fv[stream]
        self._fv[stream] += 1
        return fv

    def secure(self, frames: list[can.Message]) -> list[can.Message]:
        """The frames as they go on the bus: with their authenticator frames (classical, after the set
        they cover) or with the trailer filled in (CAN FD). Unprotected frames pass unchanged."""
        s = self.streams
        if s.fd:
            return [self._trailer(m) if m.arbitration_id in s.protected else m for m in frames]
        out: list[can.Message] = []
        groups: dict[int, list[can.Message]] = {}
        for m in frames:
            out.append(m)
            auth = s.auth_of(m.arbitration_id)
            if auth is not None:
                groups.setdefault(auth, []).append(m)
        for auth, group in groups.items():
            out.append(self._authenticator(auth, group))
        return out

    def _authenticator(self, auth: int, group: list[can.Message]) -> can.Message:
        fv = self._next(auth)
        counter = self.protection.counter(group[0].data)
        # the set's size, truncated to its field (the MAC covers it all)
        head = bytes([(counter & AUTH_COUNTER_MASK) | ((len(group) & AUTH_FRAMES_MASK) << AUTH_COUNTER_BITS)])
        mac = self.mac.tag(_mac_input(auth, fv, head, ((m.arbitration_id, bytes(m.data)) for m in group)))
        self.signed += 1
        data = head + (fv & 0xFFFF).to_bytes(2, "little") + mac
        return can.Message(arbitration_id=auth, data=data, is_extended_id=False)

    def _trailer(self, m: can.Message) -> can.Message:
        fid = m.arbitration_id
        fv = self._next(fid)
        data = bytearray(m.data)
        data[-TRAILER_BYTES:] = bytes(TRAILER_BYTES)
        counter = self.protection.counter(data)
        zeroed = self.protection.protect(fid, bytes(data), counter)
        mac = self.mac.tag(_mac_input(fid, fv, b"", ((fid, bytes(zeroed)),)))
        data[-TRAILER_BYTES:] = (fv & 0xFFFF).to_bytes(2, "little") + mac
        self.signed += 1
        return can.Message(arbitration_id=fid, data=self.protection.protect(fid, bytes(data), counter),
                           is_extended_id=False, is_fd=m.is_fd, bitrate_switch=m.bitrate_switch)


# -- receiving ----------------------------------------------------------------------------------------


class Verifier:
    """A node's receiving side: holds protected frames until an authenticator covers them (classical) or
    checks each frame's trailer (CAN FD); counts every rejection by reason."""

    def __init__(self, mac: Mac, streams: Streams, protection, peer_ids):
        self.mac, self.streams, self.protection = mac, streams, protection
        self.peer_sets = {a: ids for a, ids in streams.sets.items() if ids and ids[0] in peer_ids}
        self.rejected: Counter[str] = Counter({r: 0 for r in REASONS})
        self.verified = 0  # authenticators that verified
        self.mac_failures = 0  # authenticators checked against a complete set (or trailers) that failed
        self._failed: set[bytes] = set()  # held authenticators that failed against a complete set
        self.held_repeats = 0  # copies of a frame already held (a repeat, like Link's)
        self.early = 0  # sets verified when their last frame came after the authenticator (reordered)
        self._windows: dict[int, FreshnessWindow] = {}
        self._held: dict[tuple[int, int], list[bytes]] = {}  # (frame ID, counter) -> frames, oldest first
        self._auth_held: dict[int, list[bytes]] = {}  # auth ID -> authenticators waiting for their frames
        self.recent: dict[int, dict[bytes, int]] = {}  # auth ID -> its last verified authenticators (the
        # protection's counter_window of them): FV
        self.refused: set[tuple[int, bytes]] = set()  # verified authenticators whose frames E2E refused
        self.released_by: tuple[int, bytes] | None = None  # the authenticator of the last set released
        self._trailer_ok: dict[int, bytes] = {}  # CAN FD: frame ID -> the last frame whose trailer verified

    def is_authenticator(self, frame_id: int) -> bool:
        return frame_id in self.peer_sets

    def protects(self, frame_id: int) -> bool:
        return frame_id in self.streams.protected

    def window(self, stream: int) -> FreshnessWindow:
        w = self._windows.get(stream)
        if w is None:
            w = self._windows[stream] = FreshnessWindow()
        return w

    # CAN FD: each frame on its own
    def check_trailer(self, frame_id: int, data: bytes) -> bool:
        if self._trailer_ok.get(frame_id) == data:
            return True  # the last verified frame again (a retransmission E2E refused before): E2E judges again
        if len(data) < TRAILER_BYTES + 2:
            self.rejected["bad_mac"] += 1
            return False
        w = self.window(frame_id)
        fv = w.reconstruct(int.from_bytes(data[-TRAILER_BYTES:-TRAILER_BYTES + 2], "little"))
        zero = bytearray(data)
        zero[-TRAILER_BYTES:] = bytes(TRAILER_BYTES)
        zeroed = self.protection.protect(frame_id, bytes(zero), self.protection.counter(zero))
        # the frame carries all it is judged by: the MAC first (a forgery is bad_mac whatever its FV), then
        # the freshness of an authentic frame (an old one sent again is a replay, or stale)
        if not self.mac.verify(_mac_input(frame_id, fv, b"", ((frame_id, bytes(zeroed)),)), data[-5:]):
            self.rejected["bad_mac"] += 1
            self.mac_failures += 1
            return False
        reason = w.verdict(fv)
        if reason is not None:
            self.rejected[reason] += 1
            return False
        w.accept(fv)
        self.verified += 1
        self._trailer_ok[frame_id] = data
        return True

    # classical: sets and their authenticators
    def hold(self, frame_id: int, data: bytes) -> list[tuple[int, bytes]]:
        """A protected frame arrived: held; returns the frames of a set it completes (with a held
        authenticator), in set order."""
        key = (frame_id, self.protection.counter(data))
        held = self._held.setdefault(key, [])
        if data in held:  # the same frame again (a retransmission of one still held): kept once
            self.held_repeats += 1
            return []
        held.append(data)
        if len(held) > HOLD_MAX:
            held.pop(0)
            self.rejected["unauthenticated"] += 1
        for auth, ids in self.peer_sets.items():
            if frame_id in ids and self._auth_held.get(auth):
                for a in list(self._auth_held[auth]):
                    if a[0] & AUTH_COUNTER_MASK == key[1]:
                        released = self._try(auth, a)
                        if released:
                            self.early += 1  # its authenticator came first: the set arrived out of order
                            return released
        return []

    def is_recent(self, auth: int, data: bytes) -> bool:
        """`data` is one of the stream's last verified authenticators (counter_window), byte for byte."""
        return data in self.recent.get(auth, ())

    def again(self, auth: int, data: bytes) -> list[tuple[int, bytes]]:
        """A recently verified authenticator once more, byte for byte: a lockstep retransmission (the plant
        resends tick n's frames unchanged; a delayed set may have verified in between), not a replay.
        If frames it covers are held again (their first copies were refused by E2E's counter check after a
        gap, so they were never accepted), they are released again, for E2E to judge once more (its rule for
        the same frame sent again after a gap); otherwise it is a plain repeat (empty)."""
        if (auth, data) not in self.refused:  # its frames were accepted: a plain repeat
            return []
        counter = data[0] & AUTH_COUNTER_MASK
        ids = self.peer_sets[auth]
        candidates = [list(reversed(self._held.get((i, counter), []))) for i in ids]
        if not all(candidates):
            return []
        for combo in itertools.islice(itertools.product(*candidates), TRIES_MAX):
            if self.mac.verify(_mac_input(auth, self.recent[auth][data], data[:1], zip(ids, combo, strict=True)),
                               data[3:8]):
                for i, payload in zip(ids, combo, strict=True):
                    self._held[(i, counter)].remove(payload)
                    if not self._held[(i, counter)]:
                        del self._held[(i, counter)]
                self.released_by = (auth, data)
                return list(zip(ids, combo, strict=True))
        return []

    def judged(self, accepted: bool) -> None:
        """E2E's verdict on the set just released: if it refused any frame, a retransmission of that set (the
        same authenticator, byte for byte) may offer its frames once more (:meth:`again`); if not, never."""
        if self.released_by is None:
            return
        if accepted:
            self.refused.discard(self.released_by)
        else:
            self.refused.add(self.released_by)
        self.released_by = None

    def authenticator(self, auth: int, data: bytes) -> list[tuple[int, bytes]]:
        """An authenticator arrived: the frames of its set if it verifies (now or, held, later)."""
        if len(data) != 8:
            self.rejected["bad_mac"] += 1
            return []
        w = self.window(auth)
        fv = w.reconstruct(int.from_bytes(data[1:3], "little"))
        reason = w.verdict(fv)
        if reason is not None:
            self.rejected[reason] += 1
            return []
        if data[0] >> AUTH_COUNTER_BITS != len(self.peer_sets[auth]) & AUTH_FRAMES_MASK:
            self.rejected["bad_mac"] += 1
            return []
        released = self._try(auth, data)
        if released:
            return released
        pending = self._auth_held.setdefault(auth, [])
        if data in pending:  # the same authenticator again while it waits for its frames: kept once
            self.held_repeats += 1
            return []
        pending.append(data)
        if len(pending) > HOLD_MAX:
            self._give_up(pending.pop(0))
        return []

    def _give_up(self, data: bytes) -> None:
        """A held authenticator that never verified: bad_mac if it failed against a complete set, else
        incomplete (its frames never all arrived)."""
        if data in self._failed:
            self._failed.discard(data)
            self.rejected["bad_mac"] += 1
        else:
            self.rejected["incomplete"] += 1

    def _try(self, auth: int, data: bytes) -> list[tuple[int, bytes]]:
        ids = self.peer_sets[auth]
        counter = data[0] & AUTH_COUNTER_MASK
        candidates = [list(reversed(self._held.get((i, counter), []))) for i in ids]  # newest first
        if not all(candidates):
            return []
        w = self.window(auth)
        fv = w.reconstruct(int.from_bytes(data[1:3], "little"))
        if w.verdict(fv) is not None:
            return []
        for combo in itertools.islice(itertools.product(*candidates), TRIES_MAX):
            if self.mac.verify(_mac_input(auth, fv, data[:1], zip(ids, combo, strict=True)), data[3:8]):
                w.accept(fv)
                self.verified += 1
                self._failed.discard(data)
                recent = self.recent.setdefault(auth, {})
                recent[data] = fv
                if len(recent) > self.protection.counter_window:
                    self.refused.discard((auth, next(iter(recent))))
                    del recent[next(iter(recent))]
                self.released_by = (auth, data)
                pending = self._auth_held.get(auth, [])
                if data in pending:
                    pending.remove(data)
                for i, payload in zip(ids, combo, strict=True):
                    held = self._held.pop((i, counter))
                    held.remove(payload)
                    self.rejected["unauthenticated"] += len(held)  # others of this slot: never authentic
                self._expire(auth, counter)
                return list(zip(ids, combo, strict=True))
        self.mac_failures += 1
        self._failed.add(data)
        return []

    def _expire(self, auth: int, counter: int) -> None:
        """A set with `counter` verified: what is held of that stream for old ticks is given up."""
        ids = self.peer_sets[auth]
        recent = self.protection.counter_recent
        for key in [k for k in self._held if k[0] in ids and not recent(k[1], counter)]:
            self.rejected["unauthenticated"] += len(self._held.pop(key))
        pending = self._auth_held.get(auth, [])
        old = [a for a in pending if not recent(c := a[0] & AUTH_COUNTER_MASK, counter) or c == counter]
        for a in old:
            pending.remove(a)
            self._give_up(a)

    def pending(self) -> dict[str, int]:
        held = [a for v in self._auth_held.values() for a in v]
        failed = sum(a in self._failed for a in held)
        return {"unauthenticated": sum(len(v) for v in self._held.values()), "bad_mac": failed,
                "incomplete": len(held) - failed}

    def figures(self) -> dict:
        """Rejections by reason; what is still held (never verified) is counted as rejected."""
        rejected = Counter(self.rejected)
        for reason, n in self.pending().items():
            rejected[reason] += n
        return {"verified": self.verified, "mac_failures": self.mac_failures, "reordered_sets": self.early,
                "rejected": dict(rejected),
                "rejected_total": sum(rejected.values())}


@dataclass
class Security:
    """One node's authentication: its signer and verifier, and what the summary says of it."""

    signer: Signer
    verifier: Verifier
    key: Key
    key_origin: str  # "ephemeral per run" | "file" | "environment"

    def describe(self) -> dict:
        s = self.signer.streams
        return {"auth": "secoc", "mac": self.key.algorithm, "mac_bits": MAC_BITS, "fv_bits": FV_BITS,
                "scope": s.scope, "layout": "in-frame trailer (CAN FD)" if s.fd else "authenticator frame per set",
                "key": self.key_origin, "key_id": self.key.key_id}


def make_security(key: Key, key_origin: str, streams: Streams, protection, peer_ids) -> Security:
    check_protection(streams, protection)
    mac = Mac(key)
    return Security(Signer(mac, streams, protection), Verifier(mac, streams, protection, peer_ids), key, key_origin)
