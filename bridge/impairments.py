"""What the channel between plant and controller does to the signals: seeded sensor noise, actuator
saturation, and seeded fault injection on frames. Noise and saturation serve the in-process loop and
the plant node alike, so that the same seed gives the same numbers on every path; frame faults exist
only where there are frames.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import can
import numpy as np


class SensorNoise:
    """Gaussian noise on positions and velocities, seeded; one draw of q then q̇ per tick, in order.

    `quaternions` are the indices in q where a unit quaternion (w, x, y, z) starts (a free or ball
    joint's orientation). Its reading stays a unit quaternion: the noise is a small rotation about the
    body's own axes, q_meas = q ⊗ exp(δθ/2) with δθ_i ~ N(0, σ_i²), σ_i the ``q_std`` of the quaternion's
    x, y, z entries (rad); the w entry's σ is not used. The draws are the same as without quaternions
    (one normal per entry of q), so the seed gives the same noise everywhere else.
    """

    def __init__(self, q_std: np.ndarray, qd_std: np.ndarray, seed: int, quaternions: tuple[int, ...] = ()):
        self.q_std = np.asarray(q_std, dtype=float)
        self.qd_std = np.asarray(qd_std, dtype=float)
        self.seed = int(seed)
        self.quaternions = tuple(int(k) for k in quaternions)
        self.enabled = bool(np.any(self.q_std > 0) or np.any(self.qd_std > 0))
        self._rng = np.random.default_rng(self.seed)

    def apply(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.enabled:
            return q, qd
        dq = self._rng.standard_normal(q.shape)
        q_meas = q + self.q_std * dq
        for k in self.quaternions:
            sigma = np.broadcast_to(self.q_std, q.shape)[k + 1:k + 4]
            q_meas[k:k + 4] = perturb_quaternion(q[k:k + 4], sigma * dq[k + 1:k + 4])
        return q_meas, qd + self.qd_std * self._rng.standard_normal(qd.shape)


def perturb_quaternion(quat: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """quat ⊗ exp(δθ/2): quat turned by the small rotation δθ (rad) about its own axes, of unit norm."""
    angle = float(np.linalg.norm(dtheta))
    if angle == 0.0:
        return quat / np.linalg.norm(quat)
    half = 0.5 * angle
    dw, (dx, dy, dz) = np.cos(half), np.sin(half) / angle * dtheta
    w, x, y, z = quat
    out = np.array([w * dw - x * dx - y * dy - z * dz, w * dx + x * dw + y * dz - z * dy,
                    w * dy - x * dz + y * dw + z * dx, w * dz + x * dy - y * dx + z * dw])
    return out / np.linalg.norm(out)


def saturate(tau: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
    """Clips each command to ±tau_max (inf: no limit)."""
    return np.clip(tau, -tau_max, tau_max)


class Saturation:
    """``saturate`` at fixed limits, decided once: no limit on any input costs nothing per tick."""

    def __init__(self, tau_max: np.ndarray):
        self.tau_max = np.asarray(tau_max, dtype=float)
        self.limited = bool(np.isfinite(self.tau_max).any())

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        return saturate(tau, self.tau_max) if self.limited else tau


@dataclass(frozen=True)
class FrameFaultRates:
    """Probabilities per frame sent: flip one bit, drop it, send it twice, or send an old copy again."""

    corrupt: float = 0.0
    drop: float = 0.0
    duplicate: float = 0.0
    replay: float = 0.0
    # per batch (the frames one node sends at once: a tick's set), drawn from a generator of their own
    burst: float = 0.0  # a burst starts: this batch and the next burst_ticks − 1 are lost
    burst_ticks: int = 5
    delay: float = 0.0  # this batch arrives delay_ticks batches late (after the later batch)
    delay_ticks: int = 2
    reorder: float = 0.0  # this batch goes out in reverse order
    bus_off: tuple[int, int] | None = None  # ticks [start, stop) in which the node sends nothing at all

    # (worked out once: the rates never change, and every batch a node sends asks)
    @functools.cached_property
    def per_batch(self) -> bool:
        return bool(self.burst or self.delay or self.reorder)

    @functools.cached_property
    def any(self) -> bool:
        return bool(self.corrupt or self.drop or self.duplicate or self.replay or self.per_batch
                    or self.bus_off is not None)


REPLAY_AGE = 8  # a replayed frame is the one this many frames back on its ID: its counter is 8 ticks old


class FrameFaults:
    """Seeded fault injection on the frames a node sends; counts what it did, by kind of fault."""

    def __init__(self, rates: FrameFaultRates, seed: int):
        self.rates = rates
        self._rng = np.random.default_rng(seed)
        self._batch_rng = np.random.default_rng([seed, 1])
        self._history: dict[int, list[can.Message]] = {}
        self.injected = {"corrupt": 0, "drop": 0, "duplicate": 0, "replay": 0, "burst": 0, "burst_dropped": 0,
                         "delay": 0, "reorder": 0, "bus_off_dropped": 0}
        self.last_damaged = False  # the last apply() dropped, corrupted or delayed one of its frames
        self.tick = -1  # the tick the node is at (set by the node: bus-off spans are in ticks)
        self._burst_left = 0
        self._released: list[can.Message] = []
        self._delayed: list[tuple[int, list[can.Message]]] = []  # (batches to wait, frames)

    def silenced(self) -> bool:
        """The node is bus-off at its current tick: nothing it sends reaches the bus."""
        b = self.rates.bus_off
        return b is not None and b[0] <= self.tick < b[1]

    def drop_silenced(self, frames: list[can.Message]) -> list[can.Message]:
        """Every frame, heartbeats and retransmissions too, is lost while the node is bus-off."""
        if frames and self.silenced():
            self.injected["bus_off_dropped"] += len(frames)
            return []
        return frames

    def apply(self, frames: list[can.Message]) -> list[can.Message]:
        """The frames as the (modelled) bus carries them; sets :attr:`last_damaged`."""
        self.last_damaged = False
        if not self.rates.any:
            return frames
        if self.silenced():
            self.last_damaged = True
            return self.drop_silenced(frames)
        if self.rates.per_batch:
            frames = self._per_batch(frames)
        out: list[can.Message] = []
        r = self.rates
        for msg in frames:
            history = self._history.setdefault(msg.arbitration_id, [])
            history.append(msg)
            del history[:-REPLAY_AGE - 1]
            u = self._rng.random(4)
            if u[0] < r.drop:
                self.injected["drop"] += 1
                self.last_damaged = True
                continue
            if u[1] < r.corrupt:
                msg = copy.copy(msg)
                data = bytearray(msg.data)
                bit = int(self._rng.integers(8 * len(data)))
                data[bit // 8] ^= 1 << (bit % 8)
                msg.data = data
                self.injected["corrupt"] += 1
                self.last_damaged = True
            out.append(msg)
            if u[2] < r.duplicate:
                out.append(msg)
                self.injected["duplicate"] += 1
            if u[3] < r.replay and len(history) > REPLAY_AGE:
                out.append(history[0])
                self.injected["replay"] += 1
        return out + self._released

    def _per_batch(self, frames: list[can.Message]) -> list[can.Message]:
        """Bursts, delays and reordering of a whole batch; sets _released (delayed batches due now)."""
        r = self.rates
        u = self._batch_rng.random(3)  # always three draws per batch: the sequence does not depend on faults
        self._released = []
        due = [f for left, f in self._delayed if left <= 1]
        self._delayed = [(left - 1, f) for left, f in self._delayed if left > 1]
        for batch in due:
            self._released += batch
        if self._burst_left == 0 and u[0] < r.burst:
            self._burst_left = r.burst_ticks
            self.injected["burst"] += 1
        if self._burst_left > 0:
            self._burst_left -= 1
            self.injected["burst_dropped"] += len(frames)
            self.last_damaged = True
            return []
        if u[1] < r.delay:
            self._delayed.append((r.delay_ticks, list(frames)))
            self.injected["delay"] += 1
            self.last_damaged = True
            return []
        if u[2] < r.reorder and len(frames) > 1:
            self.injected["reorder"] += 1
            return list(reversed(frames))
        return frames
