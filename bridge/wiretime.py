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
queued `compute` seconds after the set has arrived; when each arrives. :class:`WireModel` is that for a run's codec,
tick after tick, from the values the frames carry (the plant node and the in-process engine build the same frames
from the same values, so they time them alike); frames that run past the tick's end keep the bus busy into the next.
Heartbeats (every tenth tick, after the command) are not on the modelled wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import can
import numpy as np

from bridge import secoc
from bridge.recorder import TAIL_BITS, wire_bits
from bridge.secoc import AUTH_IDS

# ticks.csv's columns with bus.timing = wire: the sensor set's and the command set's arrival (their last frame's end),
# seconds after t_n (command_at is the command's latency; NaN: no command set that tick). The row's tau acts from
# command_at on, the tick before's until then.
TIMELINE = {"sensors_at": 0, "command_at": 0}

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


class Arrivals(NamedTuple):
    """When a lockstep tick's sets have arrived, in seconds after t_n: the plant's set (its last frame's end) and
    the command set (its last frame's, authenticator included; without a command set, when it would have been
    queued)."""

    sensors: float
    commands: float


class TickTiming(NamedTuple):
    """A lockstep tick on the wire, in seconds after t_n: when the plant's set has arrived (its last frame's end),
    when the command set has (its last frame's, authenticator included), and every frame's time on the bus."""

    sensors: float
    commands: float
    frames: list[OnWire]


def _check_compute(compute: float) -> None:
    if not (math.isfinite(compute) and compute >= 0):
        raise ValueError(f"the controller's compute time must be a finite number of seconds ≥ 0, not {compute!r}")


def tick_timing(plant_set: list[can.Message], command_set: list[can.Message], wire: Wire, compute: float,
                busy_until: float = 0.0, durations: tuple[list[float], list[float]] | None = None) -> TickTiming:
    """The plant's set queued at 0 (all at once, as the plant sends it) on a bus busy until `busy_until`, the
    command set `compute` seconds after the last frame of the set arrived, each frame timed by
    :meth:`Wire.duration` (or by `durations`, seconds per frame of each set)."""
    _check_compute(compute)
    plant_s, command_s = durations or ([wire.duration(m) for m in plant_set], [wire.duration(m) for m in command_set])
    sent = schedule([(0.0, m) for m in plant_set], wire, busy_until=busy_until, durations=plant_s)
    arrived = max((o.end for o in sent), default=0.0)
    answered = schedule([(arrived + compute, m) for m in command_set], wire, busy_until=arrived,
                        durations=command_s)
    return TickTiming(arrived, max((o.end for o in answered), default=arrived + compute), sent + answered)


class WireModel:
    """A run's lockstep ticks on the wire: tick n's plant set and command set built from the values they carry
    (the codec's frames, with the tag and authenticator frames of its authentication, timed at their bound), the
    bus busy into tick n from tick n − 1's frames that ran past t_n. `dt` is the tick, `compute` the controller's
    modelled time from the set's arrival to its command set's queueing."""

    def __init__(self, codec, wire: Wire, compute: float, dt: float):
        _check_compute(compute)
        codec = codec.for_node()  # its own cost counters: building frames to time them is no node's sending
        self.codec, self.wire, self.compute, self.dt = codec, wire, compute, dt
        self.busy = 0.0  # how far into the coming tick the bus is still busy (s after its t_n)
        self.late = 0  # ticks whose command set arrived at or after the tick's end
        nq, nv = codec.layout.nq, codec.layout.nv
        self._plant_extra = self._extras([codec.sync(0), *codec.sensors(0, np.zeros(nq), np.zeros(nv))], None)
        self._command_extra = self._extras(codec.commands(0, np.zeros(nv)), 0)
        self._plant_extra_s = [wire.duration(m) for m in self._plant_extra]
        self._command_extra_s = [wire.duration(m) for m in self._command_extra]

    def _extras(self, frames: list[can.Message], tick: int | None) -> list[can.Message]:
        """The frames authentication adds to a set (the tag and authenticator frames; none on CAN FD, whose
        trailer is inside each frame): their IDs and lengths, from the set secured once under a throwaway key."""
        if self.codec.auth is None:
            return []
        signer = secoc.Signer(secoc.Mac(secoc.Key("aes-cmac", bytes(16), "wire timing")), self.codec.auth,
                              self.codec.protection)
        return [m for m in signer.secure(list(frames), tick=tick) if m.arbitration_id in AUTH_IDS]

    def tick_bound(self) -> float:
        """The most time one tick's frames (set and command set) can occupy the bus: every frame at its bound."""
        codec, nq, nv = self.codec, self.codec.layout.nq, self.codec.layout.nv
        frames = [codec.sync(0), *codec.sensors(0, np.zeros(nq), np.zeros(nv)), *self._plant_extra,
                  *codec.commands(0, np.zeros(nv)), *self._command_extra]
        return sum(self.wire.seconds_of(worst_bits(len(m.data), m.is_fd, m.is_extended_id),
                                        m.is_fd and m.bitrate_switch) for m in frames)

    def sets(self, n: int, q: np.ndarray, qd: np.ndarray, tau: np.ndarray | None
             ) -> tuple[list[can.Message], list[can.Message], tuple[list[float], list[float]]]:
        """Tick n's plant set (readings q, q̇) and command set (`tau`; None: there is none, an empty set) as the
        model times them, and each frame's time on the wire."""
        codec, wire = self.codec, self.wire
        q, qd, _ = codec.clamp_sensors(q, qd)  # (an ideal channel's values may lie beyond the frames' range)
        data = [codec.sync(n), *codec.sensors(n, q, qd)]
        commands = [] if tau is None else codec.commands(n, codec.clamp_commands(tau)[0])
        durations = ([*map(wire.seconds, data), *self._plant_extra_s],
                     [*map(wire.seconds, commands), *self._command_extra_s] if commands else [])
        return data + self._plant_extra, ([*commands, *self._command_extra] if commands else []), durations

    def tick(self, n: int, q: np.ndarray, qd: np.ndarray, tau: np.ndarray | None) -> Arrivals:
        """Tick n's arrivals (:meth:`sets`); the bus's carry into tick n + 1 and the late count updated. Each set is
        queued at once onto a bus free from `busy` (the set) or from the set's arrival (the command set, queued
        `compute` after it): each arrives when the sum of its frames' times has passed — what :func:`tick_timing`
        gives frame by frame, without scheduling them (:meth:`timeline` does, for a figure)."""
        _, commands, (plant_s, command_s) = self.sets(n, q, qd, tau)
        sensors = self.busy + sum(plant_s)
        answered = sensors + self.compute + sum(command_s)
        self.busy = max(0.0, (answered if commands else sensors) - self.dt)
        if commands and answered >= self.dt:
            self.late += 1
        return Arrivals(sensors, answered)

    def land(self, n: int, q: np.ndarray, qd: np.ndarray, fresh: np.ndarray | None) -> tuple[float, float, float]:
        """Tick n as the plant applies it: (the set's arrival, the command set's — NaN without a fresh command —,
        and when tick n's command acts, s after t_n: 0 without a fresh command, the hold policy acting from t_n;
        ≥ dt for a set too late for its tick, which then acts from the next tick's start)."""
        arrived = self.tick(n, q, qd, fresh)
        if fresh is None:
            return arrived.sensors, math.nan, 0.0
        return arrived.sensors, arrived.commands, arrived.commands

    def figures(self, sensors_at: np.ndarray, command_at: np.ndarray) -> dict:
        """The summary's ``wire``: the bus modelled, and the arrivals over the run's rows (s after t_n)."""
        def spread(x: np.ndarray) -> dict | None:
            x = x[np.isfinite(x)]
            return {"mean": float(x.mean()), "min": float(x.min()), "max": float(x.max())} if x.size else None

        return {"bitrate": self.wire.bitrate, "data_bitrate": self.wire.data_bitrate, "compute_s": self.compute,
                "sensors_at_s": spread(sensors_at), "latency_s": spread(command_at), "late_commands": self.late}

    def timeline(self, n: int, q: np.ndarray, qd: np.ndarray, tau: np.ndarray | None,
                 busy: float = 0.0) -> TickTiming:
        """Tick n frame by frame on a bus busy until `busy` (the model's state unchanged): for a figure."""
        plant_set, command_set, durations = self.sets(n, q, qd, tau)
        return tick_timing(plant_set, command_set, self.wire, self.compute, busy, durations)
