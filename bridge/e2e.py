"""AUTOSAR E2E profile 2 on our frames: protecting a payload, and the receiver's supervision.

The CRC is AUTOSAR profile 2's as ``cantools.autosar`` computes it (CRC-8/AUTOSAR, polynomial 0x2F,
over bytes 1.. and then the data ID, in byte 0). cantools computes it bit by bit through ``crccheck``
(about 5 µs a frame, seven frames a tick); :func:`crc8_autosar` is the same CRC from a 256-entry table
(under 1 µs), checked against cantools frame for frame in the tests. The counter (low nibble of
byte 1) and its supervision are ours, as no Python library has them:

- CRC wrong                      → rejected, reason ``crc``
- counter equal to the last one  → rejected, ``repeated`` (a duplicate or a replayed frame)
- counter 1..MAX_DELTA ahead     → accepted; ``lost`` counts the frames skipped
- anything else                  → rejected, ``wrong_sequence``; the next frame that continues from it
                                   resynchronises (so one replayed old frame costs one rejection, and a
                                   real gap costs one)

Timeouts are the nodes' to detect (they know what they wait for); they count them here as ``timeout``.
"""

from __future__ import annotations

from collections import Counter

from bridge.dbc import data_id

MAX_DELTA = 3
REASONS = ("crc", "repeated", "wrong_sequence", "timeout", "invalid")


def _table(poly: int) -> bytes:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return bytes(table)


_CRC8_AUTOSAR = _table(0x2F)


def crc8_autosar(data: bytes | bytearray) -> int:
    """CRC-8/AUTOSAR: poly 0x2F, init 0xFF, final XOR 0xFF (= crccheck's Crc8Autosar)."""
    crc = 0xFF
    table = _CRC8_AUTOSAR
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def profile2_crc(frame_id: int, payload: bytes | bytearray) -> int:
    """Profile 2's CRC of a frame: over payload[1:] followed by the message's data ID."""
    return crc8_autosar(bytes(payload[1:]) + bytes([data_id(frame_id)]))


def protect(frame_id: int, payload: bytes, counter: int) -> bytearray:
    """Puts `counter` (mod 16) in byte 1's low nibble and the profile 2 CRC in byte 0."""
    data = bytearray(payload)
    data[1] = (data[1] & 0xF0) | (counter & 0x0F)
    data[0] = profile2_crc(frame_id, data)
    return data


def counter_of(payload: bytes) -> int:
    return payload[1] & 0x0F


class E2EMonitor:
    """Receiver-side supervision of every protected frame, per frame ID; counts rejections by reason."""

    def __init__(self) -> None:
        self.rejected: Counter[str] = Counter({r: 0 for r in REASONS})
        self.lost = 0
        self.accepted = 0
        self._last: dict[int, int] = {}
        self._candidate: dict[int, int] = {}

    def check(self, frame_id: int, payload: bytes) -> bool:
        if len(payload) < 2 or payload[0] != profile2_crc(frame_id, payload):
            self.rejected["crc"] += 1
            return False
        c = counter_of(payload)
        last = self._last.get(frame_id)
        if last is not None:
            delta = (c - last) % 16
            if delta == 0:
                self.rejected["repeated"] += 1
                return False
            if delta > MAX_DELTA:
                candidate = self._candidate.get(frame_id)
                self._candidate[frame_id] = c
                if candidate is None or (c - candidate) % 16 != 1:
                    self.rejected["wrong_sequence"] += 1
                    return False
            else:
                self.lost += delta - 1
        self._candidate.pop(frame_id, None)
        self._last[frame_id] = c
        self.accepted += 1
        return True

    def reject(self, reason: str, n: int = 1) -> None:
        self.rejected[reason] += n

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())

    def figures(self) -> dict:
        return {"accepted": self.accepted, "lost": self.lost, "rejected": dict(self.rejected),
                "rejected_total": self.total_rejected}
