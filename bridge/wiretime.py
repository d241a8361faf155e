"""Frames that take time on the wire: when each frame of a tick is on the bus, at a bitrate.

A frame occupies the bus for its bits (:func:`bridge.recorder.wire_bits`: exact, stuffing included, for classical
CAN; ISO 11898-1's layout with a 1.2 stuffing estimate for CAN FD) at ``bitrate``; a CAN FD frame with bit-rate
switching sends its data phase (from ESI to the CRC, the bits after its first :data:`FD_NOMINAL_HEAD` and before its
last :data:`~bridge.recorder.TAIL_BITS`) at ``data_bitrate``. The bus is one non-preemptive server that sends by
priority: whenever it falls idle it takes the lowest ID among the frames queued by then (ties in queue order), and a
frame queued while another is on the wire waits for it (:func:`schedule`). Times are seconds from any origin.

:func:`worst_bits` is a frame's bound (the most stuff bits its length can have, as Linux's ``can/length.h`` counts):
what an analysis that must hold for any payload uses. :meth:`Wire.duration` times the frames of the rig: at their
exact bits, except the classical tag and authenticator frames (:data:`bridge.secoc.AUTH_IDS`), whose bits are MAC
bits, at their bound — a run's key is random, and the time its frames take must not depend on it.

:func:`tick_timing` is one lockstep tick on such a bus: the plant's set queued at t_n, the controller's command set
queued `compute` seconds after the set has arrived; when each arrives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import can

from bridge.recorder import TAIL_BITS, wire_bits
from bridge.secoc import AUTH_IDS

# a CAN FD frame's arbitration phase (SOF, 11-bit ID, RRS, IDE, FDF, res, BRS: 17 bits, with the module's 1.2
# stuffing estimate) and its tail after the CRC (delimiter, ACK, EOF, intermission) go at the nominal bitrate
FD_NOMINAL_HEAD = math.ceil(17 * 1.2)


@dataclass(frozen=True)
class Wire:
    """A bus's bit timing: `bitrate` (bit/s, the nominal / arbitration rate) and, for CAN FD frames with bit-rate
    switching, `data_bitrate` (their data phase; None: the nominal rate throughout)."""

    bitrate: float
    data_bitrate: float | None = None

    def __post_init__(self) -> None:
        for name in ("bitrate", "data_bitrate"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of bit/s, not {value!r}")

    def seconds(self, msg: can.Message) -> float:
        """How long `msg` occupies the bus."""
        return self.seconds_of(wire_bits(msg.arbitration_id, bytes(msg.data), extended=msg.is_extended_id,
                                         remote=msg.is_remote_frame, fd=msg.is_fd, dlc=msg.dlc),
                               msg.is_fd and msg.bitrate_switch)

    def duration(self, msg: can.Message) -> float:
        """How long the rig's `msg` is taken to occupy the bus: :meth:`seconds`, at :func:`worst_bits` for a
        classical tag or authenticator frame (module docstring)."""
        if msg.arbitration_id in AUTH_IDS and not msg.is_fd:
            return self.seconds_of(worst_bits(len(msg.data), extended=msg.is_extended_id), False)
        return self.seconds(msg)

    def seconds_of(self, bits: int, switched: bool) -> float:
        """Seconds for a frame of `bits` bits; `switched`: a CAN FD frame with bit-rate switching."""
        if not switched or self.data_bitrate is None:
            return bits / self.bitrate
        nominal = FD_NOMINAL_HEAD + TAIL_BITS
        return nominal / self.bitrate + (bits - nominal) / self.data_bitrate


def worst_bits(length: int, fd: bool = False, extended: bool = False) -> int:
    """The most bits a data frame of `length` bytes can occupy: classical CAN with every stuff bit its bits allow
    (one after the first five equal bits, then one per four: N + ⌊(N − 1) / 4⌋ over the N bits from SOF to the
    CRC), CAN FD as :func:`bridge.recorder.wire_bits` estimates it (its stuffing is not data-dependent there)."""
    if fd:
        return wire_bits(0, bytes(length), extended=extended, fd=True)
    n = (39 if extended else 19) + 8 * length + 15  # SOF … DLC, data, CRC-15
    return n + (n - 1) // 4 + TAIL_BITS


class OnWire(NamedTuple):
    """One frame's time on the bus: queued, on the wire from `start`, received by all at `end`."""

    frame: can.Message
    queued: float
    start: float
    end: float


def schedule(queued: list[tuple[float, can.Message]], wire: Wire, busy_until: float = float("-inf"),
             durations: list[float] | None = None) -> list[OnWire]:
    """When each frame goes: `queued` is (queue time, frame) in the order they were queued (one node's transmit
    queue, or several merged); the bus is busy until `busy_until`. Returns one :class:`OnWire` per frame, in the
    order they go on the wire. `durations` (seconds per frame, in `queued`'s order) replaces :meth:`Wire.seconds`,
    e.g. with :func:`worst_bits`."""
    times = durations if durations is not None else [wire.seconds(m) for _, m in queued]
    if len(times) != len(queued):
        raise ValueError(f"{len(times)} durations for {len(queued)} frames")
    waiting = sorted(range(len(queued)), key=lambda i: (queued[i][0], i))  # by queue time, then queue order
    pending: list[int] = []
    out: list[OnWire] = []
    now, k = busy_until, 0
    while k < len(waiting) or pending:
        if not pending and queued[waiting[k]][0] > now:
            now = queued[waiting[k]][0]  # idle until the next frame is queued
        while k < len(waiting) and queued[waiting[k]][0] <= now:
            pending.append(waiting[k])
            k += 1
        i = min(pending, key=lambda j: (queued[j][1].arbitration_id, queued[j][0], j))
        pending.remove(i)
        at, msg = queued[i]
        out.append(OnWire(msg, at, now, now + times[i]))
        now += times[i]
    return out


class TickTiming(NamedTuple):
    """A lockstep tick on the wire, in seconds after t_n: when the plant's set has arrived (its last frame's end),
    when the command set has (its last frame's, authenticator included), and every frame's time on the bus."""

    sensors: float
    commands: float
    frames: list[OnWire]


def tick_timing(plant_set: list[can.Message], command_set: list[can.Message], wire: Wire,
                compute: float) -> TickTiming:
    """The plant's set queued at 0 (all at once, as the plant sends it), the command set `compute` seconds after
    the last frame of the set arrived, each frame timed by :meth:`Wire.duration`."""
    if not (math.isfinite(compute) and compute >= 0):
        raise ValueError(f"the controller's compute time must be a finite number of seconds ≥ 0, not {compute!r}")
    sent = schedule([(0.0, m) for m in plant_set], wire, durations=[wire.duration(m) for m in plant_set])
    arrived = max((o.end for o in sent), default=0.0)
    answered = schedule([(arrived + compute, m) for m in command_set], wire, busy_until=arrived,
                        durations=[wire.duration(m) for m in command_set])
    return TickTiming(arrived, max((o.end for o in answered), default=arrived + compute), sent + answered)
