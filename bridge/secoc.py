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

- **Classical CAN** (8 bytes, full already): per set a node sends at once (a tick's SYNC + sensor frames, a
  tick's command frames, one heartbeat), frames of its own: first, *tag frames* (:data:`TAG_OF`: on an ID just below
  the set's lowest, so that they go first on a bus that sends by priority too), one per :data:`TAG_CHUNK` frames of
  the set (:func:`chunks`) — byte 0 the set's counter (low nibble) and which of the set's tag frames it is (high
  nibble, ``Tag_Part``), bytes 1–2 FV low 16 bits, then 26 bits: the *tag* of each frame it names (26 // frames bits
  each, in set order: the truncated MAC of (label, authenticator ID, the frame's ID, length and payload), so a third
  party cannot make a frame with the tag of a genuine one), and 14 bits: its *check*, the truncated MAC of (another
  label, authenticator ID, full FV, byte 0, the tags), so that a tag frame verifies on its own, bound to its set's
  FV (a forged one is refused as it arrives, but for 2^-14 of them; a genuine one sent again under another FV too);
  then the set's frames; after them the *authenticator frame* (:data:`AUTH_IDS`): byte 0 = the set's counter (the
  protection's, which must fit the low nibble, ``Auth_Counter``) and its number of frames (high nibble,
  ``Auth_Frames``), bytes 1–2 = FV low 16 bits (little endian), bytes 3–7 = the 40-bit MAC over (authenticator ID,
  full FV, byte 0, then each frame's ID, length and payload, in set order). The receiver tags each protected frame
  once as it arrives and holds it per (ID, counter); the tag frames name which copy of each ID is the set's — a
  lookup, not a search over combinations of held frames (but for tags that collide by chance: at most TRIES_MAX
  sets tried a call) — and, since they come first, which copies a full hold must keep: a forged copy is named only
  by chance (2^-13), so a flood of them around a genuine frame evicts only forgeries. The set's MAC is computed once
  when its frames are all held and matched against the authenticator by its bytes (:class:`Verifier`). The tags
  only choose; the 40-bit MAC authenticates.
- **CAN FD**: the authenticator rides in the frame, a 7-byte trailer (FV low 16 bits, 40-bit MAC) at
  the end of each protected frame; the stream is the frame's ID; the MAC is over (ID, full FV, the
  payload with a zero trailer and its E2E CRC), and the E2E CRC is then computed over the whole frame.

**Freshness bound to the tick.** A per-tick set's FV is its tick (:attr:`Streams.ticked`): the plant's set of
tick n (SYNC(n) + sensors) carries FV n — its SYNC's Tick, which the receiver checks — and the command set
answering tick n carries FV n. Tick n's set carries n's counter; the plant says its tick to its verifier
(:meth:`Verifier.expect`): in lockstep a command set verifies only with freshness n, in realtime only within
the hold span (the protection's ``counter_window``) behind n; the controller takes a sensor set only within
the hold span behind the newest it verified. So a set the receiver never saw is never applied later as
another tick's: its MAC binds its own tick. Heartbeat streams keep their own freshness (a count per stream,
which their E2E counter carries too): a heartbeat is taken only if newer than the newest taken.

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
                        verifies; classical: a tag or authenticator frame is judged by its FV first, as the
                        frames it covered are long gone);
- ``stale_freshness`` — an FV older than the acceptance window (:data:`WINDOW` values behind the
                        newest accepted), or a per-tick set's that is not its tick's (not the plant's tick in
                        lockstep, beyond the hold span, not its counter's);
- ``bad_mac``         — the MAC does not verify against the frames received (forged, corrupted, another
                        key);
- ``unauthenticated`` — (classical) a protected frame no valid authenticator covered: a forgery, a
                        replayed old frame, or a genuine frame whose authenticator was lost;
- ``incomplete``      — (classical) a tag or authenticator frame whose set never all arrived (lost on
                        the way, or a forgery for a slot nobody sent frames in);

and only the frames of a verified set go on to E2E's counter supervision, so a forged frame with a
valid CRC and the expected counter never disturbs it. The window accepts an FV not yet seen up to
:data:`WINDOW` behind the newest (frames reordered or delayed by the bus still verify; E2E then judges
their counters). Every rejected frame is counted once: held frames when their slot passes (a newer set
verified, or the hold is full) or, for what is still held when the node ends, in :meth:`figures`.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import itertools
import os
import stat
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import can

from bridge.errors import BadInput, RunFailed

if TYPE_CHECKING:
    from collections.abc import Iterator

    from cryptography.hazmat.primitives.cmac import CMAC

FV_BITS = 16
MAC_BITS = 40
TRAILER_BYTES = (FV_BITS + MAC_BITS) // 8  # CAN FD: FV + MAC at the end of each protected frame
WINDOW = 64  # FVs this far behind the newest accepted may still arrive (once)
HOLD_MAX = 64  # protected frames held per (ID, counter) waiting for their set's authenticator
WAITING_MAX = 16  # authenticator frames (and tag frames per tag frame of a set) held per slot for their set
CHECK_FAILED_MAX = 64  # (stream, counter, FV) whose tag frame failed its check, remembered (MAC failures once a set)
TRIES_MAX = 4  # new sets tried for one (slot, FV) a call (copies whose tags collide: 2^-13 per forged frame)
# the MACs one received frame can cost the verifier (classical): a data frame its own tag, and TRIES_MAX set MACs
# for each FV of its slot whose tag frames are all here and name held frames (at most WAITING_MAX: a slot keeps
# WAITING_MAX tag frames per tag frame of a set); a tag frame its check and the sets its FV's name; an authenticator
# frame none but the sets its FV's tag frames name (it is matched by its bytes)
MACS_PER_FRAME = 1 + WAITING_MAX * TRIES_MAX
REASONS = ("bad_mac", "replay", "stale_freshness", "unauthenticated", "incomplete")
SCOPES = ("all", "commands")
MACS = {"aes-cmac": 16, "hmac-sha256": 32}  # algorithm -> key bytes
ENV_KEY_FILE = "MTJSIM_KEY_FILE"
KEY_MISMATCH_FAILURES = 3  # start-up: this many of the peer's authenticators failing, none verifying

ID_AUTH_PLANT = 0x1F0  # authenticates SYNC(n) + SENSOR_k of tick n
ID_AUTH_CTRL = 0x2F0  # authenticates COMMAND_k of tick n
ID_AUTH_PLANT_STATUS = 0x702
ID_AUTH_CTRL_STATUS = 0x703
# classical CAN: each set's tag frames (one keyed tag per frame of the set), on an ID just below the lowest of the
# set's frames: sent before them, and first too where a bus sends what is queued by priority (lowest ID first)
ID_TAG_PLANT = 0x07F  # below SYNC
ID_TAG_CTRL = 0x1FF  # below COMMAND_1
ID_TAG_PLANT_STATUS = 0x6FE  # below PLANT_STATUS
ID_TAG_CTRL_STATUS = 0x6FF  # below CTRL_STATUS
TAG_OF = {ID_AUTH_PLANT: ID_TAG_PLANT, ID_AUTH_CTRL: ID_TAG_CTRL, ID_AUTH_PLANT_STATUS: ID_TAG_PLANT_STATUS,
          ID_AUTH_CTRL_STATUS: ID_TAG_CTRL_STATUS}
STATUS_TAG_IDS = (ID_TAG_PLANT_STATUS, ID_TAG_CTRL_STATUS)
AUTH_IDS = (ID_AUTH_PLANT, ID_AUTH_CTRL, ID_AUTH_PLANT_STATUS, ID_AUTH_CTRL_STATUS, *TAG_OF.values())
AUTH_SIGNALS = (("Auth_Counter", 0, 4), ("Auth_Frames", 4, 4), ("Auth_FV", 8, 16), ("Auth_MAC", 24, 40))
TAG_SIGNALS = (("Tag_Counter", 0, 4), ("Tag_Part", 4, 4), ("Tag_FV", 8, 16), ("Tag_Tags", 24, 26),
               ("Tag_Check", 50, 14))
TAG_FIELD_BITS = 26  # the tags of a tag frame's frames share its first 26 bits from byte 3: 26 // frames bits each
TAG_CHECK_BITS = 14  # a tag frame's own check: the truncated MAC of its stream, full FV, byte 0 and tags
TAG_CHUNK = 2  # frames a tag frame names at most (13-bit tags): a larger set has a tag frame per 2 of its frames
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


def _tag_input(stream: int, frame_id: int, payload: bytes) -> bytes:
    """What a frame's tag is the MAC of (a label first: never the input of a set's MAC)."""
    return b"mtjsim tag\0" + stream.to_bytes(2, "little") + frame_id.to_bytes(2, "little") + bytes([len(payload)]) \
        + payload


def _tag_check_input(stream: int, fv: int, head: bytes, tags: int) -> bytes:
    """What a tag frame's check is the MAC of: its stream, its set's full FV, its byte 0 and its tags (another
    label: never a set's or a frame's MAC input), so that it verifies on its own, bound to its FV."""
    return b"mtjsim tag frame\0" + stream.to_bytes(2, "little") + fv.to_bytes(8, "little") + head + \
        tags.to_bytes(4, "little")


def tag_check(mac: Mac, stream: int, fv: int, head: bytes, tags: int) -> int:
    """A tag frame's check (TAG_CHECK_BITS)."""
    full = int.from_bytes(mac.tag(_tag_check_input(stream, fv, head, tags)), "little")
    return full & ((1 << TAG_CHECK_BITS) - 1)


def tag_field(data: bytes) -> tuple[int, int]:
    """A tag frame's tags (TAG_FIELD_BITS) and its check, from bytes 3–7."""
    field = int.from_bytes(data[3:8], "little")
    return field & ((1 << TAG_FIELD_BITS) - 1), field >> TAG_FIELD_BITS


def tag_bits(frames: int) -> int:
    """The bits of each frame's tag in a tag frame naming `frames` frames."""
    return TAG_FIELD_BITS // max(1, frames)


def chunks(n: int) -> list[range]:
    """The frames of a set of `n` frames each of its tag frames names, by position in the set."""
    return [range(i, min(i + TAG_CHUNK, n)) for i in range(0, max(n, 1), TAG_CHUNK)]


def _head(counter: int, frames: int) -> bytes:
    """Byte 0 of an authenticator frame: the set's counter and its number of frames (truncated to its field)."""
    return bytes([(counter & AUTH_COUNTER_MASK) | ((frames & AUTH_FRAMES_MASK) << AUTH_COUNTER_BITS)])


def sync_tick(payload: bytes) -> int:
    """SYNC's Tick signal (32 bits from bit 16, little endian: bridge.dbc), read without the codec."""
    return int.from_bytes(payload[2:6], "little")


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
    # the per-tick streams (their FV is the tick): stream (auth ID; CAN FD: frame ID) -> "plant" (SYNC-led: the
    # FV is its SYNC's Tick) | "command" (the FV is the tick the set answers)
    ticked: dict = field(default_factory=dict)

    @classmethod
    def of(cls, scope: str, fd: bool, sensor_ids, command_ids) -> Streams:
        from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, ID_SYNC

        sets = {ID_AUTH_CTRL: tuple(command_ids), ID_AUTH_CTRL_STATUS: (ID_CTRL_STATUS,)}
        ticked = {ID_AUTH_CTRL: "command"}
        if scope == "all":
            sets[ID_AUTH_PLANT] = (ID_SYNC, *sensor_ids)
            sets[ID_AUTH_PLANT_STATUS] = (ID_PLANT_STATUS,)
            ticked[ID_AUTH_PLANT] = "plant"
        protected = frozenset(i for ids in sets.values() for i in ids)
        if fd:  # each frame its own stream
            ticked = {i: kind for a, kind in ticked.items() for i in sets[a]}
        return cls(scope, fd, {} if fd else sets, protected, ticked)

    def auth_ids(self, sender_ids) -> frozenset:
        """The authenticator and tag frame IDs a sender of `sender_ids` uses (classical)."""
        auths = [a for a, ids in self.sets.items() if ids and ids[0] in sender_ids]
        return frozenset(auths + [TAG_OF[a] for a in auths])

    def auth_of(self, frame_id: int) -> int | None:
        """The authenticator of the set `frame_id` is in (classical), else None."""
        return self._auth_of.get(frame_id)

    @functools.cached_property
    def _auth_of(self) -> dict[int, int]:
        return {i: a for a, ids in self.sets.items() for i in ids}


# -- sending ------------------------------------------------------------------------------------------


class Signer:
    """A node's sending side: secures each batch of frames it sends (before the modelled bus)."""

    def __init__(self, mac: Mac, streams: Streams, protection):
        self.mac, self.streams, self.protection = mac, streams, protection
        self._fv: Counter[int] = Counter()
        self.signed = 0  # authenticators made (frames or trailers)

    def _next(self, stream: int, tick: int | None) -> int:
        """The stream's next FV: the tick for a per-tick stream (when the tick is known), else its own count."""
        if tick is not None and stream in self.streams.ticked:
            self._fv[stream] = max(self._fv[stream], tick + 1)
            return tick
        fv = self._fv[stream]
        self._fv[stream] += 1
        return fv

    def secure(self, frames: list[can.Message], tick: int | None = None) -> list[can.Message]:
        """The frames as they go on the bus: with their tag frames (classical, before the set they name) and
        authenticator frames (after all the frames) or with the trailer filled in (CAN FD). Unprotected frames
        pass unchanged. `tick`: the tick the batch belongs to (a per-tick set's FV); a batch with a SYNC is its
        SYNC's tick."""
        from bridge.dbc import ID_SYNC

        s = self.streams
        if tick is None:
            tick = next((sync_tick(bytes(m.data)) for m in frames if m.arbitration_id == ID_SYNC), None)
        if s.fd:
            return [self._trailer(m, tick) if m.arbitration_id in s.protected else m for m in frames]
        groups: dict[int, list[can.Message]] = {}
        auths = [s.auth_of(m.arbitration_id) for m in frames]
        for m, auth in zip(frames, auths, strict=True):
            if auth is not None:
                groups.setdefault(auth, []).append(m)
        secured = {auth: self._authenticator(auth, group, tick) for auth, group in groups.items()}
        out: list[can.Message] = []
        for m, auth in zip(frames, auths, strict=True):  # each set's tag frames before its first frame, its
            if auth is not None and m is groups[auth][0]:  # authenticator after all the frames
                out.extend(secured[auth][0])
            out.append(m)
        out.extend(secured[auth][1] for auth in groups)
        return out

    def _authenticator(self, auth: int, group: list[can.Message], tick: int | None
                       ) -> tuple[list[can.Message], can.Message]:
        """The set's tag frames (each frame's keyed tag, up to TAG_CHUNK frames a tag frame: which copy of each ID
        is the set's; each with its own check) and its authenticator frame (the set's MAC)."""
        fv = self._next(auth, tick)
        counter = self.protection.counter(group[0].data)
        head = _head(counter, len(group))  # the set's size, truncated to its field (the MAC covers it all)
        fv16 = (fv & 0xFFFF).to_bytes(2, "little")
        tag_frames = []
        for j, part in enumerate(chunks(len(group))):
            tag_head = _head(counter, j)  # a tag frame's byte 0: the counter and which of the set's tag frames
            bits = tag_bits(len(part))
            tags = 0
            for k, i in enumerate(part):
                m = group[i]
                t = int.from_bytes(self.mac.tag(_tag_input(auth, m.arbitration_id, bytes(m.data))), "little")
                tags |= (t & ((1 << bits) - 1)) << (k * bits)
            field = tags | tag_check(self.mac, auth, fv, tag_head, tags) << TAG_FIELD_BITS  # bound to the FV
            data = tag_head + fv16 + field.to_bytes(5, "little")
            tag_frames.append(can.Message(arbitration_id=TAG_OF[auth], data=data, is_extended_id=False))
        mac = self.mac.tag(_mac_input(auth, fv, head, ((m.arbitration_id, bytes(m.data)) for m in group)))
        self.signed += 1
        return tag_frames, can.Message(arbitration_id=auth, data=head + fv16 + mac, is_extended_id=False)

    def _trailer(self, m: can.Message, tick: int | None) -> can.Message:
        fid = m.arbitration_id
        fv = self._next(fid, tick)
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


@dataclass
class _Waiting:
    """A tag frame (its check verified) held until its set verifies (or its slot passes): its FV, which of its set's
    tag frames it is and the tags it carries, and whether the frames it names are all held."""

    fv: int
    part: int  # which of its set's tag frames it is (the frames it names: chunks())
    tags: int  # the tags it carries
    named: bool = False  # the frames it names are all held


@dataclass
class _Tagged:
    """The tag frames held for one (stream, counter) and FV, by part of the set (almost always one a part)."""

    parts: list[dict[bytes, _Waiting]]
    named: set[int] = field(default_factory=set)  # the parts with a tag frame that names held frames

    def __len__(self) -> int:
        return sum(map(len, self.parts))

    def items(self) -> Iterator[tuple[bytes, _Waiting]]:
        for part in self.parts:
            yield from part.items()


class Verifier:
    """A node's receiving side: holds protected frames until their set's authenticator covers them (classical) or
    checks each frame's trailer (CAN FD); counts every rejection by reason.

    Classical CAN, by a set's frames (its tag frames, data frames, its authenticator frame, in any order, though
    sent in that one): each tag frame's check is verified as it arrives (one MAC; a forgery is refused there); each
    data frame is tagged once as it arrives (the MAC of its stream, ID and payload, truncated) and held per (ID,
    counter), a full hold giving up first the oldest copy no held tag frame names; each tag frame names, by tag, the
    copy of each of its frames that is the set's, so the frames are found without trying combinations (a forged
    frame carries the tag named with probability 2^-tag_bits); the set's MAC is computed once when they are all held
    and kept, under its FV, for the authenticator frame to match by its bytes. So the MACs per received frame are
    bounded (:data:`MACS_PER_FRAME`) whatever else is held, and a genuine set verifies when its frames arrive,
    whatever was held before them or came between them."""

    def __init__(self, mac: Mac, streams: Streams, protection, peer_ids):
        self.mac, self.streams, self.protection = mac, streams, protection
        self.peer_sets = {a: ids for a, ids in streams.sets.items() if ids and ids[0] in peer_ids}
        self.peer_tags = {TAG_OF[a]: a for a in self.peer_sets}
        self._stream_of = {i: a for a, ids in self.peer_sets.items() for i in ids}
        self.rejected: Counter[str] = Counter({r: 0 for r in REASONS})
        self.verified = 0  # authenticators that verified
        self.mac_failures = 0  # sets (or trailers) that failed against the frames received: another key, forgeries
        self.macs = 0  # MAC computations (the work the verifier does)
        self._failed: set[bytes] = set()  # held authenticators that failed against a complete set
        self.held_repeats = 0  # copies of a frame already held (a repeat, like Link's)
        self.early = 0  # sets verified when their last frame came after the authenticator (reordered)
        self._windows: dict[int, FreshnessWindow] = {}
        self._held: dict[tuple[int, int], dict[bytes, int]] = {}  # (frame ID, counter) -> payload: its tag
        self._tags: dict[tuple[int, int], dict[int, _Tagged]] = {}  # (stream, counter) -> FV -> tag frames held
        self._parts = {a: chunks(len(ids)) for a, ids in self.peer_sets.items()}  # the frames each tag frame names
        # frame ID -> (which of its set's tag frames names it, its tag's shift in it, the tag's mask)
        self._position = {i: (k // TAG_CHUNK, (k % TAG_CHUNK) * tag_bits(len(parts[k // TAG_CHUNK])),
                              (1 << tag_bits(len(parts[k // TAG_CHUNK]))) - 1)
                          for a, ids in self.peer_sets.items() for parts in (self._parts[a],)
                          for k, i in enumerate(ids)}
        self._exhausted: set[tuple[int, int, int]] = set()  # (stream, counter, FV) whose last try hit TRIES_MAX
        self._check_failed: dict[tuple[int, int, int], None] = {}  # (stream, counter, FV) whose tag frame failed
        # its check (the newest CHECK_FAILED_MAX): a MAC failure once a set, its authenticator's too
        self._tried: dict[tuple[int, int, int], set] = {}  # (stream, counter, FV) -> the sets tried for it
        self._auth_held: dict[tuple[int, int], dict[bytes, int]] = {}  # (stream, counter) -> authenticator: FV
        self._sets: dict[tuple[int, int], dict[tuple[int, bytes], tuple]] = {}  # (stream, counter) ->
        # (FV, the set's MAC) -> (its frames, its tag frames): complete sets waiting for their authenticator
        self.recent: dict[int, dict[bytes, tuple]] = {}  # auth ID -> its last verified authenticators (the
        # protection's counter_window of them): (FV, counter, the frames they covered)
        self._recent_tags: dict[int, dict[bytes, None]] = {}  # auth ID -> the tag frames of those sets
        self.refused: set[tuple[int, bytes]] = set()  # verified authenticators whose frames E2E refused
        self.released_by: tuple[int, bytes] | None = None  # the authenticator of the last set released
        # the tag and authenticator frames of the last set released (classical): the peer's, for its log
        self.released_aux: list[tuple[int, bytes]] = []
        self._trailer_ok: dict[int, bytes] = {}  # CAN FD: frame ID -> the last frame whose trailer verified
        self._now: tuple[int, bool] | None = None  # the receiver's tick, and whether it is lockstep

    def is_authenticator(self, frame_id: int) -> bool:
        return frame_id in self.peer_sets or frame_id in self.peer_tags

    def protects(self, frame_id: int) -> bool:
        return frame_id in self.streams.protected

    def window(self, stream: int) -> FreshnessWindow:
        w = self._windows.get(stream)
        if w is None:
            w = self._windows[stream] = FreshnessWindow()
        return w

    def expect(self, tick: int, lockstep: bool) -> None:
        """The receiver is at `tick` (the plant, before it sends tick n's frames): a command set verifies only
        with freshness n in lockstep, and in realtime with a freshness of the hold span up to n."""
        self._now = (tick, lockstep)

    def _tag(self, data: bytes) -> bytes:
        self.macs += 1
        return self.mac.tag(data)

    def fresh(self, stream: int, fv: int, counter: int) -> str | None:
        """None if a set (or frame) of `stream` with this FV and counter may still be accepted, else the reason
        not. Every stream: an FV not seen, within the window. A per-tick stream's FV is its tick: it carries that
        tick's counter, and is the receiver's tick (the plant in lockstep), or within the hold span (the
        protection's counter_window) behind it (in realtime) or behind the newest accepted (the controller)."""
        reason = self.window(stream).verdict(fv)
        return reason if reason is not None else self._tick_rule(stream, fv, counter)

    def _tick_rule(self, stream: int, fv: int, counter: int) -> str | None:
        """:meth:`fresh` without the window: also what a retransmission of a verified set must meet. A heartbeat
        stream keeps its own freshness (a count): a heartbeat is taken only if newer than the newest taken (one the
        receiver never got stays old)."""
        w = self.window(stream)
        kind = self.streams.ticked.get(stream)
        p = self.protection
        if p.counter_for(fv) != counter:  # (a heartbeat's counter is its count too: one FV per heartbeat)
            return "stale_freshness"
        if kind is None:  # a heartbeat (never sent again, nor delayed): newer than the newest, or it is old
            return "stale_freshness" if fv <= w.newest else None
        if kind == "command" and self._now is not None:
            now, lockstep = self._now
            ok = fv == now if lockstep else 0 <= now - fv < p.counter_window
            return None if ok else "stale_freshness"
        if w.newest >= 0 and fv <= w.newest - p.counter_window:
            return "stale_freshness"
        return None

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
        # the freshness of an authentic frame (an old one sent again is a replay, or stale; SYNC's is its tick)
        mac = self._tag(_mac_input(frame_id, fv, b"", ((frame_id, bytes(zeroed)),)))
        if not hmac.compare_digest(mac, data[-TRAILER_BYTES + 2:]):
            self.rejected["bad_mac"] += 1
            self.mac_failures += 1
            return False
        reason = self.fresh(frame_id, fv, self.protection.counter(data))
        if reason is None and frame_id == _id_sync() and frame_id in self.streams.ticked and \
                sync_tick(data) != fv:
            reason = "stale_freshness"
        if reason is not None:
            self.rejected[reason] += 1
            return False
        w.accept(fv)
        self.verified += 1
        self._trailer_ok[frame_id] = data
        return True

    # classical: sets, their tag frames and their authenticators
    def hold(self, frame_id: int, data: bytes) -> list[tuple[int, bytes]]:
        """A protected frame arrived: tagged and held; returns the frames of a set it completes (with its tag
        frames and authenticator held), in set order."""
        stream = self._stream_of.get(frame_id)
        if stream is None:  # (one of ours, not the peer's: never held)
            return []
        counter = self.protection.counter(data)
        slot = (stream, counter)
        held = self._held.setdefault((frame_id, counter), {})
        if data in held:  # the same frame again (a retransmission of one still held): kept once; its set is tried
            self.held_repeats += 1  # further only if copies whose tags collide by chance held it back
            return self._retry(stream, counter)
        tag = held[data] = int.from_bytes(self._tag(_tag_input(stream, frame_id, data)), "little")
        if len(held) > HOLD_MAX:
            self._evict(stream, frame_id, counter, held)
        waiting = self._tags.get(slot)
        if not waiting:
            return []
        j, shift, mask = self._position[frame_id]
        want = tag & mask
        for fv, tagged in list(waiting.items()):  # only a copy a tag frame names can complete a set (a forged one:
            if any((w.tags >> shift) & mask == want for w in tagged.parts[j].values()):  # 2^-13), and only its FV's
                released = self._resolve(stream, counter, fv, part=j)
                if released:
                    return released
        return []

    def _retry(self, stream: int, counter: int, fv: int | None = None, arriving: bytes | None = None
               ) -> list[tuple[int, bytes]]:
        """The slot's sets tried further, for the FVs (or `fv`) whose last try stopped at TRIES_MAX (copies whose
        tags collide held them back): the work a repeat or an authenticator frame may cost, nothing otherwise."""
        for key in [k for k in self._exhausted if k[:2] == (stream, counter) and (fv is None or k[2] == fv)]:
            released = self._resolve(stream, counter, key[2], arriving=arriving)
            if released:
                return released
        return []

    def _protected(self, stream: int, frame_id: int) -> set[bytes]:
        """The copies of `frame_id` a full hold must keep whatever else: those of a verified set that E2E refused (a
        lockstep resend offers them again, :meth:`again`, and its tag frames are repeats, never held again)."""
        out: set[bytes] = set()
        for s, auth in self.refused:
            if s == stream and auth in self.recent.get(s, {}):
                out.update(p for i, p in self.recent[s][auth][2] if i == frame_id)
        return out

    def _evict(self, stream: int, frame_id: int, counter: int, held: dict[bytes, int]) -> None:
        """The hold of (ID, counter) is full: the oldest copy that no tag frame held for its slot names goes (a
        forged copy carries a named tag only by chance, 2^-13), so a genuine copy whose tag frame came before it
        (the sender sends tag frames first) is never the one evicted, whatever the flood around it — nor one of a
        verified set E2E refused, which a resend offers again; if every copy is named, the newest (beyond
        HOLD_MAX named copies: some 2^19 forged ones, before the genuine)."""
        j, shift, mask = self._position[frame_id]
        wanted = {(w.tags >> shift) & mask for t in self._tags.get((stream, counter), {}).values()
                  for w in t.parts[j].values()}
        keep = self._protected(stream, frame_id) if self.refused else set()
        victim = next((c for c, t in held.items() if t & mask not in wanted and c not in keep), next(reversed(held)))
        del held[victim]
        self.rejected["unauthenticated"] += 1

    def is_recent(self, ident: int, data: bytes) -> bool:
        """`data` is one of the stream's last verified authenticators (or their tag frames), byte for byte."""
        if ident in self.peer_tags:
            return data in self._recent_tags.get(self.peer_tags[ident], ())
        return data in self.recent.get(ident, ())

    def again(self, ident: int, data: bytes) -> list[tuple[int, bytes]]:
        """A recently verified authenticator once more, byte for byte: a lockstep retransmission (the plant
        resends tick n's frames unchanged; a delayed set may have verified in between), not a replay.
        If the frames it covered are held again (their first copies were refused by E2E's counter check after a
        gap, so they were never accepted), they are released again, for E2E to judge once more (its rule for
        the same frame sent again after a gap); otherwise it is a plain repeat (empty). No MAC: the frames are
        the very ones it verified, byte for byte."""
        if ident in self.peer_tags or (ident, data) not in self.refused:  # its frames were accepted: a repeat
            return []
        fv, counter, frames = self.recent[ident][data]
        if self._tick_rule(ident, fv, counter) is not None:  # no longer its tick: never offered again
            return []
        if not all(payload in self._held.get((i, counter), ()) for i, payload in frames):
            return []
        for i, payload in frames:
            held = self._held[(i, counter)]
            del held[payload]
            if not held:
                del self._held[(i, counter)]
        self.released_by = (ident, data)
        self.released_aux = [(ident, data)]
        return list(frames)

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

    def _head_ok(self, ident: int, stream: int, data: bytes) -> bool:
        """Byte 0's high nibble: the set's number of frames (an authenticator), which of its tag frames (a tag)."""
        if ident != stream:
            return data[0] >> AUTH_COUNTER_BITS < len(self._parts[stream])
        return data[0] >> AUTH_COUNTER_BITS == len(self.peer_sets[stream]) & AUTH_FRAMES_MASK

    def authenticator(self, ident: int, data: bytes) -> list[tuple[int, bytes]]:
        """An authenticator (or tag) frame arrived: the frames of its set if it completes one."""
        stream = self.peer_tags.get(ident, ident)
        if len(data) != 8:
            self.rejected["bad_mac"] += 1
            return []
        fv = self.window(stream).reconstruct(int.from_bytes(data[1:3], "little"))
        counter = data[0] & AUTH_COUNTER_MASK
        reason = self.fresh(stream, fv, counter)
        if reason is not None:
            self.rejected[reason] += 1
            return []
        if not self._head_ok(ident, stream, data):
            self.rejected["bad_mac"] += 1
            return []
        slot = (stream, counter)
        if ident != stream:  # a tag frame: its check (a forgery fails it, a copy sent again under another FV too),
            part = data[0] >> AUTH_COUNTER_BITS  # then held, and the set it names looked for
            waiting = self._tags.get(slot, {})
            if any(data in t.parts[part] for t in waiting.values()):
                self.held_repeats += 1
                return []
            tags, check = tag_field(data)
            self.macs += 1
            if tag_check(self.mac, stream, fv, data[:1], tags) != check:
                self.rejected["bad_mac"] += 1
                key = (stream, counter, fv)
                if key not in self._check_failed:  # (once a set, resent or not: another key, or forged)
                    self.mac_failures += 1
                    self._check_failed[key] = None
                    if len(self._check_failed) > CHECK_FAILED_MAX:
                        del self._check_failed[next(iter(self._check_failed))]
                return []
            waiting = self._tags.setdefault(slot, {})
            tagged = waiting.get(fv)
            if tagged is None:
                tagged = waiting[fv] = _Tagged([{} for _ in self._parts[stream]])
            tagged.parts[part][data] = _Waiting(fv, part, tags)
            if sum(map(len, waiting.values())) > WAITING_MAX * len(self._parts[stream]):  # the oldest that names
                # no held frames goes first (only a forgery whose check held by chance, 2^-14, or an old set's)
                held = [(t, w) for f in waiting.values() for t, w in f.items()]
                t, w = next(((t, w) for t, w in held if not w.named), held[0])
                del waiting[w.fv].parts[w.part][t]
                if not waiting[w.fv]:
                    del waiting[w.fv]
                self.rejected["incomplete"] += 1
                if t == data:  # it was this one (every other names held frames): given up, counted
                    return []
            return self._resolve(stream, counter, fv, fresh=True, part=part)
        complete = self._sets.get(slot, {})
        found = complete.get((fv, data[3:8]))
        if found is not None:
            return self._release(stream, counter, data, fv, *found)
        if any(f == fv for f, _ in complete):
            self.mac_failures += 1  # its set is here, and the MAC is not its set's
            self._failed.add(data)
        elif (stream, counter, fv) in self._check_failed and fv not in self._tags.get(slot, {}):
            self._failed.add(data)  # its set's tag frames failed their check (counted so once), and none passed
            # it: another key (a forged tag frame beside a genuine one makes no genuine authenticator a bad_mac)
        pending = self._auth_held.setdefault(slot, {})
        if data in pending:  # the same authenticator again while it waits for its frames: kept once
            self.held_repeats += 1
            return self._retry(stream, counter, fv, arriving=data)
        pending[data] = fv
        if len(pending) > WAITING_MAX:
            self._give_up(next(iter(pending)))
            del pending[next(iter(pending))]
            if data not in pending:
                return []
        return self._retry(stream, counter, fv, arriving=data)

    def _resolve(self, stream: int, counter: int, fv: int, fresh: bool = False, arriving: bytes | None = None,
                 part: int | None = None) -> list[tuple[int, bytes]]:
        """What the tag frames held for FV `fv` name: each tag frame is marked as naming held frames as soon as all
        the frames it names are held (so that it outlives those that name none), and once every tag frame of the set
        is here, the sets they name are tried — one tag frame per part, each frame's copies those its part's tag
        frame names — their MAC computed (at most TRIES_MAX new sets a call) and kept for the authenticator; the set
        released if that is held already (`arriving`: the authenticator frame that just came; `part`: a frame of that
        part of the set came, so only its tag frames may name more than they did)."""
        slot = (stream, counter)
        self._exhausted.discard((stream, counter, fv))
        waiting = self._tags.get(slot, {})
        mine = waiting.get(fv)
        if mine is None:
            return []
        ids, parts = self.peer_sets[stream], self._parts[stream]
        for j in range(len(parts)) if part is None else (part,):  # (only the tag frames of `part` can name more
            for w in mine.parts[j].values():  # than they did: a frame of it came)
                if not w.named and self._named(stream, counter, w) is not None:
                    w.named = True  # every frame it names is held, with the tag it names
                    mine.named.add(j)
        if len(mine.named) < len(parts):
            return []  # not every part of the set has a tag frame naming held frames yet: nothing to try
        reason = None if fresh else self.fresh(stream, fv, counter)  # (`fresh`: judged so just now)
        if reason is not None:  # fresh when they came, no longer (the receiver's tick moved on): never completed
            del waiting[fv]
            self.rejected[reason] += len(mine)
            for a in [a for a, f in self._auth_held.get(slot, {}).items() if f == fv]:
                del self._auth_held[slot][a]
                self.rejected[reason] += 1
            self._tried.pop((stream, counter, fv), None)
            return []
        naming: list[list[tuple[bytes, list[list[bytes]]]]] = [[] for _ in parts]  # per part: (tag frame, copies)
        for t, w in mine.items():
            named = self._named(stream, counter, w) if w.named else None
            if named is not None:
                naming[w.part].append((t, named))
        if not all(naming):
            return []
        kind = self.streams.ticked.get(stream)
        head = _head(counter, len(ids))
        tried = self._tried.setdefault((stream, counter, fv), set())
        tries = 0
        for choice in itertools.product(*naming):  # one tag frame per part (almost always the one there is)
            copies: list[list[bytes]] = [[] for _ in ids]
            for (_, named), span in zip(choice, parts, strict=True):
                for i, c in zip(span, named, strict=True):
                    copies[i] = c
            for combo in itertools.product(*copies):
                if combo in tried:
                    continue
                if tries == TRIES_MAX:
                    self._exhausted.add((stream, counter, fv))  # (tried further by the next frame of the slot)
                    return []
                tries += 1
                tried.add(combo)
                if kind == "plant" and sync_tick(combo[0]) != fv:
                    continue  # tick n's set verifies with freshness n only
                frames = tuple(zip(ids, combo, strict=True))
                mac = self._tag(_mac_input(stream, fv, head, frames))
                tag_frames = tuple(t for t, _ in choice)
                self._sets.setdefault(slot, {})[(fv, mac)] = (frames, tag_frames)
                for a, f in self._auth_held.get(slot, {}).items():
                    if f == fv and a[3:8] == mac:
                        self.early += a != arriving  # its authenticator came first: the set arrived out of order
                        return self._release(stream, counter, a, fv, frames, tag_frames)
        return []

    def _named(self, stream: int, counter: int, w: _Waiting) -> list[list[bytes]] | None:
        """For each frame the tag frame names, the held copies with the tag it names (None: one of them has no such
        copy held yet)."""
        ids = self.peer_sets[stream]
        part = self._parts[stream][w.part]
        bits = tag_bits(len(part))
        mask = (1 << bits) - 1
        out = []
        for k, i in enumerate(part):
            want = (w.tags >> (k * bits)) & mask
            copies = [c for c, t in self._held.get((ids[i], counter), {}).items() if t & mask == want]
            if not copies:
                return None
            out.append(copies)
        return out

    def _release(self, stream: int, counter: int, auth: bytes, fv: int, frames: tuple,
                 tag_frames: tuple) -> list[tuple[int, bytes]]:
        self.window(stream).accept(fv)
        self.verified += 1
        self._failed.discard(auth)
        recent = self.recent.setdefault(stream, {})
        recent[auth] = (fv, counter, frames)
        tags = self._recent_tags.setdefault(stream, {})
        tags.update(dict.fromkeys(tag_frames))
        window = self.protection.counter_window
        while len(recent) > window:
            oldest = next(iter(recent))
            self.refused.discard((stream, oldest))
            del recent[oldest]
        while len(tags) > window * len(tag_frames):
            del tags[next(iter(tags))]
        self.released_by = (stream, auth)
        self.released_aux = [*((TAG_OF[stream], t) for t in tag_frames), (stream, auth)]
        slot = (stream, counter)
        pending = self._auth_held.pop(slot, {})
        pending.pop(auth, None)
        for a in pending:  # others for this slot: never authentic
            self._give_up(a)
        waiting = self._tags.pop(slot, {})
        mine = waiting.get(fv)
        for t in tag_frames:
            if mine is None or mine.parts[t[0] >> AUTH_COUNTER_BITS].pop(t, None) is None:
                self.rejected["incomplete"] -= 1  # counted when it was evicted: it was its set's after all
        self.rejected["incomplete"] += sum(map(len, waiting.values()))
        self._sets.pop(slot, None)
        for key in [k for k in self._tried if k[:2] == slot]:
            del self._tried[key]
        self._exhausted = {k for k in self._exhausted if k[:2] != slot}
        for i, payload in frames:  # (a frame evicted since its set's MAC was computed is released all the same)
            held = self._held.pop((i, counter), {})
            if held.pop(payload, None) is None:
                self.rejected["unauthenticated"] -= 1  # counted when it was evicted: it was authentic after all
            self.rejected["unauthenticated"] += len(held)  # others of this slot: never authentic
        self._expire(stream, counter)
        return list(frames)

    def _give_up(self, data: bytes) -> None:
        """A held authenticator that never verified: bad_mac if it failed against a complete set, else
        incomplete (its frames never all arrived)."""
        if data in self._failed:
            self._failed.discard(data)
            self.rejected["bad_mac"] += 1
        else:
            self.rejected["incomplete"] += 1

    def _expire(self, stream: int, counter: int) -> None:
        """A set with `counter` verified: what is held of that stream for old ticks is given up."""
        ids = self.peer_sets[stream]
        recent = self.protection.counter_recent
        for key in [k for k in self._held if k[0] in ids and not recent(k[1], counter)]:
            self.rejected["unauthenticated"] += len(self._held.pop(key))
        for slot in [k for k in self._auth_held if k[0] == stream and not recent(k[1], counter)]:
            for a in self._auth_held.pop(slot):
                self._give_up(a)
        for slot in [k for k in self._tags if k[0] == stream and not recent(k[1], counter)]:
            self.rejected["incomplete"] += sum(map(len, self._tags.pop(slot).values()))
        for slot in [k for k in self._sets if k[0] == stream and not recent(k[1], counter)]:
            del self._sets[slot]
        for tried in [k for k in self._tried if k[0] == stream and not recent(k[1], counter)]:
            del self._tried[tried]
        self._exhausted = {k for k in self._exhausted if k[0] != stream or recent(k[1], counter)}

    def pending(self) -> dict[str, int]:
        held = [a for v in self._auth_held.values() for a in v]
        failed = sum(a in self._failed for a in held)
        tags = sum(len(t) for v in self._tags.values() for t in v.values())
        return {"unauthenticated": sum(len(v) for v in self._held.values()), "bad_mac": failed,
                "incomplete": len(held) - failed + tags}

    def figures(self) -> dict:
        """Rejections by reason; what is still held (never verified) is counted as rejected."""
        rejected = Counter(self.rejected)
        pending = self.pending()
        for reason, n in pending.items():
            rejected[reason] += n
        return {"verified": self.verified, "mac_failures": self.mac_failures, "reordered_sets": self.early,
                "rejected": dict(rejected),
                # of those, still held when the node ended (never verified: forged, or a set still arriving)
                "held_at_end": sum(pending.values()),
                "rejected_total": sum(rejected.values())}


def _id_sync() -> int:
    from bridge.dbc import ID_SYNC

    return ID_SYNC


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
