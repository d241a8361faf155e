"""AUTOSAR E2E profile 2 on our frames: protecting a payload, and the receiver's supervision.

The CRC is AUTOSAR profile 2's as ``cantools.autosar`` computes it (CRC-8/AUTOSAR, polynomial 0x2F,
over bytes 1.. and then the data ID, in byte 0). cantools computes it bit by bit through ``crccheck``
(about 5 µs a frame, seven frames a tick); :func:`crc8_autosar` is the same CRC from a 256-entry table
(under 1 µs), checked against cantools frame for frame in the tests. The counter (low nibble of
byte 1) and its supervision are ours, as no Python library has them:

- CRC wrong                      → rejected, reason ``crc``
- counter equal to the last one  → rejected, ``repeated`` (a duplicate or a replayed frame)
- counter 1..MAX_DELTA ahead     → accepted; ``lost`` counts the frames skipped (heartbeats, which are
                                   never sent again: 1..counter_window − 1)
- anything else                  → rejected, ``wrong_sequence``; the next frame that continues from it
                                   resynchronises (so one replayed old frame costs one rejection, and a
                                   real gap costs one), as does the same frame sent again (a lockstep
                                   retransmission after a gap)

A receiver that knows a slot has passed without a frame (lockstep: a tick without a command) says so
with :meth:`E2EMonitor.advance`, so that the next frame continues from it.

Timeouts are the nodes' to detect (they know what they wait for); they count them here as ``timeout``.
"""

from __future__ import annotations

from collections import Counter

from bridge.counter import RollingCounter
from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, data_id

MAX_DELTA = 3
# Heartbeats are never sent again (a lost one is just lost; lockstep recovers data frames only), so their
# counter may jump further: up to the protection's recent window less one (E2E's 4 bits: 7, so up to 6 lost in
# a row, and an 8-old replay, faults.*_replay, is still refused). E2EMonitor takes it from its protection.
REASONS = ("crc", "repeated", "wrong_sequence", "timeout", "invalid")
COUNTER_BITS = 4  # profile 2's counter: the low nibble of byte 1 (its arithmetic: bridge.counter)
STATUS_IDS = frozenset((ID_PLANT_STATUS, ID_CTRL_STATUS))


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


# per frame ID, the CRC's last step as a table: the register before the data ID -> the CRC (final XOR included)
_LAST_STEP: dict[int, bytes] = {}


def last_step(frame_id: int) -> bytes:
    """The table of profile 2's last step for `frame_id` (its data ID, then the final XOR); ValueError if the
    ID is no mtjsim message. Made once per ID."""
    table = _LAST_STEP.get(frame_id)
    if table is None:
        did = data_id(frame_id)
        table = _LAST_STEP[frame_id] = bytes(_CRC8_AUTOSAR[crc ^ did] ^ 0xFF for crc in range(256))
    return table


def profile2_crc(frame_id: int, payload: bytes | bytearray) -> int:
    """Profile 2's CRC of a frame: over payload[1:] followed by the message's data ID."""
    last = _LAST_STEP.get(frame_id) or last_step(frame_id)
    crc = 0xFF
    table = _CRC8_AUTOSAR
    for b in payload[1:]:
        crc = table[crc ^ b]
    return last[crc]


def protect(frame_id: int, payload: bytes, counter: int, bits: int = COUNTER_BITS) -> bytearray:
    """Puts `counter` (mod 2**bits) in byte 1's low `bits` and the profile 2 CRC in byte 0."""
    mask = (1 << bits) - 1
    data = bytearray(payload)
    data[1] = (data[1] & ~mask & 0xFF) | (counter & mask)
    final = _LAST_STEP.get(frame_id) or last_step(frame_id)
    crc = 0xFF
    table = _CRC8_AUTOSAR
    for b in data[1:]:  # (profile2_crc, inline: this runs for every frame sent)
        crc = table[crc ^ b]
    data[0] = final[crc]
    return data


def counter_of(payload: bytes, bits: int = COUNTER_BITS) -> int:
    return payload[1] & ((1 << bits) - 1)


def plain_counter_mask(protection) -> int | None:
    """The mask that gives `protection`'s counter of a payload from its byte 1 when its counter arithmetic is
    profile 2's own (``counter`` and ``counter_delta`` not overridden: ``payload[1] & mask``, ``(c - last) %
    counter_modulus``), so that a caller may do it inline; else None."""
    kind = type(protection)
    if isinstance(protection, E2EProfile2) and kind.counter is E2EProfile2.counter and \
            kind.counter_delta is RollingCounter.counter_delta:
        return protection.counter_modulus - 1
    return None


class E2EMonitor:
    """Receiver-side supervision of every protected frame, per frame ID; counts rejections by reason.
    `protection` is the protection whose counters it judges (its counter arithmetic, bridge.counter)."""

    def __init__(self, protection: E2EProfile2 | None = None) -> None:
        self.protection = protection = protection or E2EProfile2()
        self._delta = protection.counter_delta
        self._counter = protection.counter
        # the counter's arithmetic inline where it is profile 2's own (None: the protection's methods are called)
        self._mask = plain_counter_mask(protection)
        self._modulus = protection.counter_modulus
        self._status_max_delta = protection.counter_window - 1  # E2E: 7
        self._max_delta = min(MAX_DELTA, self._status_max_delta)
        self.rejected: Counter[str] = Counter({r: 0 for r in REASONS})
        self.lost = 0
        self.accepted = 0
        self._last: dict[int, int] = {}
        self._candidate: dict[int, tuple[int, bytes]] = {}

    def intact(self, frame_id: int, payload: bytes) -> bool:
        """The stateless part of the check (the CRC): True if the frame is intact; a rejection counted if not.
        Used before authentication, which must come before the counter supervision (bridge.secoc)."""
        if len(payload) < 2 or payload[0] != profile2_crc(frame_id, payload):
            self.rejected["crc"] += 1
            return False
        return True

    def check(self, frame_id: int, payload: bytes) -> bool:
        if len(payload) < 2:
            self.rejected["crc"] += 1
            return False
        final = _LAST_STEP.get(frame_id) or last_step(frame_id)
        crc = 0xFF
        table = _CRC8_AUTOSAR
        for b in payload[1:]:  # (profile2_crc, inline: this runs for every frame received)
            crc = table[crc ^ b]
        if payload[0] != final[crc]:
            self.rejected["crc"] += 1
            return False
        mask = self._mask
        c = payload[1] & mask if mask is not None else self._counter(payload)
        last = self._last.get(frame_id)
        if last is not None:
            delta = (c - last) % self._modulus if mask is not None else self._delta(c, last)
            if delta == 0:
                self.rejected["repeated"] += 1
                return False
            if delta > (self._status_max_delta if frame_id in STATUS_IDS else self._max_delta):
                candidate = self._candidate.get(frame_id)
                self._candidate[frame_id] = (c, bytes(payload))
                continues = candidate is not None and self._delta(c, candidate[0]) == 1
                if not continues and candidate != (c, bytes(payload)):
                    self.rejected["wrong_sequence"] += 1
                    return False
            else:
                self.lost += delta - 1
        if self._candidate:
            self._candidate.pop(frame_id, None)
        self._last[frame_id] = c
        self.accepted += 1
        return True

    def advance(self, frame_ids, counter: int) -> None:
        """The slot of `counter` has passed on these IDs without a frame: the next continues from it."""
        for frame_id in frame_ids:
            self._last[frame_id] = self.protection.counter_for(counter)
            self._candidate.pop(frame_id, None)

    def reject(self, reason: str, n: int = 1) -> None:
        self.rejected[reason] += n

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())

    def figures(self) -> dict:
        return {"accepted": self.accepted, "lost": self.lost, "rejected": dict(self.rejected),
                "rejected_total": self.total_rejected}


class E2EProfile2(RollingCounter):
    """The frame protection ``e2e``: AUTOSAR E2E profile 2 (CRC-8 in byte 0, counter in byte 1's low
    nibble), with the supervision above. Detects corruption, repetition and loss; it is not
    authentication (anyone on the bus can compute the CRC). The counter's arithmetic (modulus, recent
    window, tick ↔ counter) is :class:`bridge.counter.RollingCounter`'s, from ``counter_bits``."""

    name = "e2e"
    counter_bits = COUNTER_BITS
    header_bits = 16  # CRC (8) + counter (4) + 4 spare
    header_signals: tuple[tuple[str, int, int], ...] = (("E2E_CRC", 0, 8), ("E2E_Counter", 8, COUNTER_BITS))
    description = "AUTOSAR E2E profile 2: CRC-8 and a 4-bit counter (integrity, freshness; not authenticity)"

    def protect(self, frame_id: int, payload: bytes, counter: int) -> bytearray:
        # (the module's protect, inline: this runs for every frame sent)
        mask = self.counter_modulus - 1
        data = bytearray(payload)
        data[1] = (data[1] & ~mask & 0xFF) | (counter & mask)
        final = _LAST_STEP.get(frame_id) or last_step(frame_id)
        crc = 0xFF
        table = _CRC8_AUTOSAR
        for b in data[1:]:
            crc = table[crc ^ b]
        data[0] = final[crc]
        return data

    def counter(self, payload: bytes) -> int:
        return payload[1] & (self.counter_modulus - 1)

    def supervisor(self) -> E2EMonitor:
        return E2EMonitor(self)
