"""Every frame a node puts on the bus or takes off it, recorded by the node itself, and the bus log
merged from both nodes' records.

A third socket that listens to the bus (a recorder) loses frames when it does not keep up (a
udp_multicast socket has no backpressure); the nodes never miss what they send themselves. So each
node appends a fixed-size record per frame it sends (``tx``) and per frame it reads that is not its
own (``rx``) to a file of its own, flushed with its tick log (a crashed node leaves what it had). The
runner merges: every ``tx`` record of both nodes, plus the ``rx`` records that neither node sent
(frames of a third party: a forged frame, a ``cansend``), matched by (ID, bytes) — the bus log is
complete by construction, and :func:`merge` says whether it is.

What a third party puts on the bus is recorded too, but only up to a cap (``foreign_max`` frames a node,
``bus.foreign_log_max``), then counted by kind (:meth:`FrameRecords.figures`): a flood at the bus's full
rate grows neither a node's records nor the runner's merge nor the output folder beyond it. A node cannot
tell a third party's frame on its peer's IDs from the peer's own when it reads it, only once the frame has
verified (authentication, E2E): so a frame received is *pending* (:meth:`FrameRecords.received`, at most
PENDING_MAX of them in memory) until the link *vouches* for it (:meth:`FrameRecords.vouch`: it verified,
it is the peer's, recorded beyond any cap, as many as the peer sent); a pending frame that never verifies
(rejected, a repeat, or held until it falls out of the pending window) is a third party's as far as the
node knows, and recorded under the cap (``unverified``). Frames on IDs the run does not have (outside the
DBC, extended or remote or error frames) are recorded by the plant alone (``others``: both nodes see
them), under the same cap (``outside_dbc``). A genuine frame that never verified (a lockstep
retransmission, a frame the modelled bus damaged) is in the log anyway, from its sender's records.
"""

from __future__ import annotations

import struct
import time
from collections import Counter, OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path
from typing import NamedTuple

import can

_RECORD = struct.Struct("<dIBB64s")  # timestamp, arbitration ID, flags, length, data
FLAG_TX, FLAG_FD, FLAG_BRS, FLAG_EXT, FLAG_RTR, FLAG_ERR = 1, 2, 4, 8, 16, 32
FLUSH_BYTES = 1 << 18  # records kept in memory before they are written, at most
FOREIGN_MAX = 100_000  # third-party frames a node records by default (bus.foreign_log_max), then counts
FOREIGN_LOG_LIMIT = 10_000_000  # bus.foreign_log_max at most: the runner holds every record it merges (~0.5 kB)
PENDING_MAX = 4096  # received frames waiting to verify, at most: the oldest beyond it is taken as unverified
RECORD_BYTES = _RECORD.size  # one frame in a node's nodes/<name>_frames.bin
NOT_LOGGED_KINDS = ("outside_dbc", "unverified")  # what a node leaves out of its records beyond its cap


def _flags(msg: can.Message, tx: bool) -> int:
    return ((FLAG_TX if tx else 0) | (FLAG_FD if msg.is_fd else 0) | (FLAG_BRS if msg.bitrate_switch else 0)
            | (FLAG_EXT if msg.is_extended_id else 0) | (FLAG_RTR if msg.is_remote_frame else 0)
            | (FLAG_ERR if msg.is_error_frame else 0))


class FrameRecords:
    """A node's record of frames: in memory, streamed to `path` on :meth:`flush` (or, without a path, kept
    no further: a node without an output folder keeps no log, whatever the bus brings).

    :meth:`add` records a frame as it is (what the node sent; a received frame, when the caller vouches for
    it); a receiving link records through :meth:`received`, :meth:`vouch` and :meth:`skipped` (see the
    module): `run_ids` are the run's frame IDs (both nodes', authenticators included), `others` says whether
    this node records the frames on other IDs, `foreign_max` caps the third-party frames it records."""

    def __init__(self, path: Path | None = None, *, run_ids: Iterable[int] = (), others: bool = False,
                 foreign_max: int = FOREIGN_MAX):
        self.path = path
        self._buf = bytearray()
        self._file = path.open("wb") if path is not None else None
        self.tx = 0
        self.rx = 0
        self.run_ids = frozenset(run_ids)
        self.others = others
        self.foreign_max = foreign_max
        self.foreign_logged = 0  # third-party frames recorded (under the cap)
        self.not_logged = dict.fromkeys(NOT_LOGGED_KINDS, 0)  # and those beyond it, by kind
        # received frames not verified yet: (ID, data) -> their (timestamp, flags), oldest first
        self._pending: OrderedDict[tuple[int, bytes], list[tuple[float, int]]] = OrderedDict()
        self._n_pending = 0

    def open(self, path: Path) -> None:
        """Streams the records to `path` from now on (what is buffered included)."""
        if self._file is not None:
            self.flush()
            self._file.close()
        self.path, self._file = path, path.open("wb")

    def _write(self, timestamp: float, ident: int, flags: int, data: bytes, dlc: int = 0) -> None:
        data = data[:64]  # (a remote frame has no data: its length field holds its DLC)
        self._buf += _RECORD.pack(timestamp, ident & 0x1FFFFFFF, flags, dlc & 0xF if flags & FLAG_RTR else len(data),
                                  data)
        if len(self._buf) >= FLUSH_BYTES:  # bounded memory whatever the node's ticks (a realtime node that
            self.flush()  # skips ticks, a flood of foreign frames)

    def add(self, msg: can.Message, tx: bool, timestamp: float) -> None:
        """Records the frame as it is, beyond any cap (what the node sent, or a frame known to be its peer's)."""
        data = msg.data  # (a bytearray, or bytes: what the record packs as it is)
        flags = ((FLAG_TX if tx else 0) | (FLAG_FD if msg.is_fd else 0) | (FLAG_BRS if msg.bitrate_switch else 0)
                 | (FLAG_EXT if msg.is_extended_id else 0) | (FLAG_RTR if msg.is_remote_frame else 0)
                 | (FLAG_ERR if msg.is_error_frame else 0))  # (_flags, inline: every frame sent comes this way)
        if len(data) > 64 or type(data) not in (bytes, bytearray) or flags & FLAG_RTR:
            self._write(timestamp, msg.arbitration_id, flags, bytes(data))
        else:  # (_write, inline: every frame sent comes this way)
            buf = self._buf
            buf += _RECORD.pack(timestamp, msg.arbitration_id & 0x1FFFFFFF, flags, len(data), data)
            if len(buf) >= FLUSH_BYTES:
                self.flush()
        if tx:
            self.tx += 1
        else:
            self.rx += 1

    def _foreign(self, timestamp: float, ident: int, flags: int, data: bytes, kind: str, dlc: int = 0) -> None:
        if self.foreign_logged < self.foreign_max:
            self.foreign_logged += 1
            self._write(timestamp, ident, flags, data, dlc)
        else:
            self.not_logged[kind] += 1

    def received(self, msg: can.Message, timestamp: float, data: bytes | None = None) -> None:
        """A frame on the peer's IDs, read from the bus: pending until :meth:`vouch` (or, never vouched for,
        recorded as a third party's, under the cap). `data`: ``bytes(msg.data)``, when the caller has it."""
        self.pend(msg.arbitration_id, bytes(msg.data) if data is None else data, timestamp,
                  _flags(msg, False) if msg.is_fd or msg.is_extended_id or msg.is_remote_frame else 0)

    def pend(self, ident: int, data: bytes, timestamp: float, flags: int) -> None:
        """:meth:`received` of a frame given by its ID, payload and record flags."""
        self.rx += 1
        key = (ident, data)
        pending = self._pending
        copies = pending.get(key)
        if copies is None:
            pending[key] = [(timestamp, flags)]  # (a list: almost always of one)
        else:
            copies.append((timestamp, flags))
        self._n_pending += 1
        if self._n_pending > PENDING_MAX:
            self._settle_oldest()

    def take(self, ident: int, data: bytes, timestamp: float, flags: int) -> bool:
        """:meth:`pend` and then :meth:`vouch` for the frame at once: the same records, without holding it pending
        when no copy of it is (the usual case). True if copies of it were pending (another vouch may find one)."""
        if (ident, data) in self._pending or self._n_pending >= PENDING_MAX:
            self.pend(ident, data, timestamp, flags)
            self.vouch(ident, data)
            return True
        self.rx += 1
        buf = self._buf
        buf += _RECORD.pack(timestamp, ident, flags, len(data), data)  # (the peer's frames: ≤ 64 bytes)
        if len(buf) >= FLUSH_BYTES:
            self.flush()
        return False

    def vouch(self, ident: int, data: bytes) -> None:
        """The frame (ID, payload) verified: the oldest pending copy of it is the peer's, recorded as such."""
        key = (ident, data)
        copies = self._pending.get(key)
        if not copies:
            return
        timestamp, flags = copies.pop(0)
        self._n_pending -= 1
        if not copies:
            del self._pending[key]
        buf = self._buf
        buf += _RECORD.pack(timestamp, ident, flags, len(data), data)  # (the peer's frames: ≤ 64 bytes)
        if len(buf) >= FLUSH_BYTES:
            self.flush()

    def _settle_oldest(self) -> None:
        """The oldest pending frame never verified: a third party's, as far as this node knows."""
        key, copies = next(iter(self._pending.items()))
        timestamp, flags = copies.pop(0)
        self._n_pending -= 1
        if not copies:
            del self._pending[key]
        self._foreign(timestamp, key[0], flags, key[1], "unverified")

    def skipped(self, msg: can.Message, timestamp: float | None = None) -> None:
        """A frame the link skipped without reading it: not on the peer's IDs. Recorded (by the node that
        records `others`) if it is on no ID of the run, or not a standard data frame: a third party's."""
        if not self.others:
            return
        ident = msg.arbitration_id
        if ident in self.run_ids and not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame):
            return  # the node's own (a loopback), or a frame on its IDs that its peer records
        self._foreign(timestamp or msg.timestamp or time.time(), ident, _flags(msg, False),
                      b"" if msg.is_remote_frame else bytes(msg.data)[:64], "outside_dbc", msg.dlc)

    def figures(self) -> dict:
        """What this node recorded of third parties (``foreign_logged``) and left out beyond the cap (``not_logged``,
        by kind), and the cap."""
        return {"foreign_max": self.foreign_max, "foreign_logged": self.foreign_logged,
                "not_logged": dict(self.not_logged), "pending": self._n_pending}

    def flush(self) -> None:
        if self._buf:
            if self._file is not None:
                self._file.write(self._buf)
                self._file.flush()
            self._buf.clear()

    def close(self) -> None:
        """Settles what is still pending (never verified), writes everything and closes the file."""
        while self._pending:
            self._settle_oldest()
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None


class Record(NamedTuple):  # a tuple: some 80 000 of them are read after a 60 s run
    timestamp: float
    arbitration_id: int
    tx: bool
    is_fd: bool
    bitrate_switch: bool
    data: bytes
    is_extended_id: bool = False  # (a third party's: the run's own frames are standard data frames)
    is_remote_frame: bool = False
    is_error_frame: bool = False
    dlc: int = -1  # a remote frame's (it has no data); -1: the data's length

    def message(self) -> can.Message:
        return can.Message(timestamp=self.timestamp, arbitration_id=self.arbitration_id, data=self.data,
                           is_extended_id=self.is_extended_id, is_fd=self.is_fd, bitrate_switch=self.bitrate_switch,
                           is_remote_frame=self.is_remote_frame, is_error_frame=self.is_error_frame,
                           dlc=self.dlc if self.dlc >= 0 else None)

    @property
    def key(self) -> tuple[int, bytes]:
        return self.arbitration_id, self.data


def _key(r: Record) -> tuple:  # a frame's identity for the merge: an extended frame is not a standard one
    return (r.arbitration_id, r.data) if not (r.is_extended_id or r.is_remote_frame or r.is_error_frame) else \
        (r.arbitration_id, r.data, r.is_extended_id, r.is_remote_frame, r.is_error_frame, r.dlc)


def _third_party(ts: float, ident: int, flags: int, n: int, data: bytes) -> Record:
    """A record of a frame other than a standard data frame (a third party's: extended, remote, error)."""
    tx, fd, brs = flags & FLAG_TX != 0, flags & FLAG_FD != 0, flags & FLAG_BRS != 0
    if flags & FLAG_RTR:
        return Record(ts, ident, tx, fd, brs, b"", flags & FLAG_EXT != 0, True, flags & FLAG_ERR != 0, n)
    return Record(ts, ident, tx, fd, brs, data[:n], flags & FLAG_EXT != 0, False, flags & FLAG_ERR != 0)


def read_records(path: Path) -> list[Record]:
    if not path.exists():
        return []
    raw = path.read_bytes()
    raw = raw[: len(raw) - len(raw) % _RECORD.size]  # a node killed mid-write: the whole records
    return [Record(ts, ident, flags & FLAG_TX != 0, flags & FLAG_FD != 0, flags & FLAG_BRS != 0, data[:n])
            if flags < FLAG_EXT else _third_party(ts, ident, flags, n, data)
            for ts, ident, flags, n, data in _RECORD.iter_unpack(raw)]


@dataclass(frozen=True)
class Merged:
    frames: list[Record]  # in time order: what was on the bus
    sent: int  # frames the nodes sent (their tx records)
    foreign: int  # frames neither node sent, seen by one of them
    sent_by: dict  # node name -> frames it sent


def merge(records: dict[str, list[Record]]) -> Merged:
    """The bus as the nodes saw it: all tx records, plus rx records that match no node's tx."""
    tx = {name: [r for r in recs if r.tx] for name, recs in records.items()}
    frames = [r for recs in tx.values() for r in recs]
    sent = Counter(map(_key, frames))
    foreign: list[Record] = []
    # the nodes read disjoint IDs (each its peer's; the frames on IDs of no node's, the plant alone): no frame is
    # seen twice
    for recs in records.values():
        rx = [r for r in recs if not r.tx]
        more = {k for k, n in Counter(map(_key, rx)).items() if n > sent[k]}  # more copies than were sent:
        seen: Counter[tuple] = Counter()
        if more:  # (in the order they came: a node records a frame once it knows whether it verified)
            rx.sort(key=attrgetter("timestamp"))
        for r in rx if more else ():  # the copies after the sent ones came from elsewhere
            k = _key(r)
            if k in more:
                seen[k] += 1
                if seen[k] > sent[k]:
                    foreign.append(r)
    n_sent = len(frames)
    frames += foreign
    frames.sort(key=attrgetter("timestamp"))
    return Merged(frames, n_sent, len(foreign), {name: len(recs) for name, recs in tx.items()})


def write_log(path: Path, frames: list[Record]) -> int:
    """Writes the frames with can.Logger (the suffix picks the format); returns how many."""
    writer = can.Logger(str(path))
    try:
        for r in frames:
            writer.on_message_received(r.message())
    finally:
        writer.stop()
    return len(frames)
