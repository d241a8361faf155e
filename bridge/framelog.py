"""Every frame a node puts on the bus or takes off it, recorded by the node itself, and the bus log
merged from both nodes' records.

A third socket that listens to the bus (a recorder) loses frames when it does not keep up (a
udp_multicast socket has no backpressure); the nodes never miss what they send themselves. So each
node appends a fixed-size record per frame it sends (``tx``) and per frame it reads that is not its
own (``rx``) to a file of its own, flushed with its tick log (a crashed node leaves what it had). The
runner merges: every ``tx`` record of both nodes, plus the ``rx`` records that neither node sent
(frames of a third party: a forged frame, a ``cansend``), matched by (ID, bytes) — the bus log is
complete by construction, and :func:`merge` says whether it is.
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path
from typing import NamedTuple

import can

_RECORD = struct.Struct("<dIBB64s")  # timestamp, arbitration ID, flags, length, data
FLAG_TX, FLAG_FD, FLAG_BRS = 1, 2, 4
FLUSH_BYTES = 1 << 18  # records kept in memory before they are written, at most


class FrameRecords:
    """A node's record of frames: in memory, streamed to `path` on :meth:`flush`."""

    def __init__(self, path: Path | None = None):
        self.path = path
        self._buf = bytearray()
        self._file = path.open("wb") if path is not None else None
        self.tx = 0
        self.rx = 0

    def add(self, msg: can.Message, tx: bool, timestamp: float) -> None:
        flags = (FLAG_TX if tx else 0) | (FLAG_FD if msg.is_fd else 0) | (FLAG_BRS if msg.bitrate_switch else 0)
        data = bytes(msg.data)
        self._buf += _RECORD.pack(timestamp, msg.arbitration_id, flags, len(data), data)
        if len(self._buf) >= FLUSH_BYTES:  # bounded memory whatever the node's ticks (a realtime node that
            self.flush()  # skips ticks, a flood of foreign frames)
        if tx:
            self.tx += 1
        else:
            self.rx += 1

    def flush(self) -> None:
        if self._file is not None and self._buf:
            self._file.write(self._buf)
            self._file.flush()
            self._buf.clear()

    def close(self) -> None:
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

    def message(self) -> can.Message:
        return can.Message(timestamp=self.timestamp, arbitration_id=self.arbitration_id, data=self.data,
                           is_extended_id=False, is_fd=self.is_fd, bitrate_switch=self.bitrate_switch)

    @property
    def key(self) -> tuple[int, bytes]:
        return self.arbitration_id, self.data


_key = attrgetter("arbitration_id", "data")  # Record.key, for the many


def read_records(path: Path) -> list[Record]:
    if not path.exists():
        return []
    raw = path.read_bytes()
    raw = raw[: len(raw) - len(raw) % _RECORD.size]  # a node killed mid-write: the whole records
    return [Record(ts, ident, flags & FLAG_TX != 0, flags & FLAG_FD != 0, flags & FLAG_BRS != 0, data[:n])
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
    for recs in records.values():  # the nodes read disjoint IDs (each its peer's): no frame is seen twice
        rx = [r for r in recs if not r.tx]
        more = {k for k, n in Counter(map(_key, rx)).items() if n > sent[k]}  # more copies than were sent:
        seen: Counter[tuple[int, bytes]] = Counter()
        for r in rx if more else ():  # the copies after the sent ones came from elsewhere
            if r.key in more:
                seen[r.key] += 1
                if seen[r.key] > sent[r.key]:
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
