"""When a node may poll the bus instead of sleeping: only while no other task waits for a CPU.

Polling for the peer's answer (``bus.poll_us``) saves each lockstep tick a wake-up of a sleeping
process, which on a VM costs more than the answer: the co-simulation ran twice as fast with it on an
idle machine. But a poller holds its core, so on a busy machine it takes the time of whatever else runs
there. The governor reads Linux's CPU pressure (``/proc/pressure/cpu``, "some": the share of time at
least one runnable task waited for a CPU) every ``CHECK_S`` and turns polling off for ``HOLD_S`` once it
exceeds ``LIMIT``. Where the kernel does not say (built without PSI, or booted with ``psi=0``), it never
polls: a node must not take a busy machine's time on a guess (seen in the VM of the SocketCAN tests
before there was a governor: two pollers starved the third process of a test). Which way it went is counted
(``polled_s``, ``held_s``), never the results: a poll changes when a frame is read, not which.
"""

from __future__ import annotations

import time
from collections.abc import Callable

PRESSURE = "/proc/pressure/cpu"
CHECK_S = 0.25
LIMIT = 0.05  # of the time, some task waited for a CPU
HOLD_S = 2.0


def _some_total_us(path: str) -> int | None:
    try:
        with open(path) as f:
            line = f.readline()  # some avg10=… avg60=… avg300=… total=<µs>
        return int(line.rsplit("total=", 1)[1])
    except (OSError, IndexError, ValueError):
        return None


class PollGovernor:
    """`clock` (seconds) and `pressure` (the "some" total in µs, or None where the kernel does not say) are
    injectable for tests; by default the monotonic clock and /proc/pressure/cpu at `path`."""

    def __init__(self, budget_s: float, path: str = PRESSURE, *, clock: Callable[[], float] = time.perf_counter,
                 pressure: Callable[[], int | None] | None = None):
        self.budget_s = budget_s
        self.path = path
        self._clock = clock
        self._pressure = pressure if pressure is not None else lambda: _some_total_us(path)
        total = self._pressure() if budget_s > 0 else None
        if total is None:
            budget_s = self.budget_s = 0.0  # no pressure information (or no budget): never poll
        self._total = total or 0  # (read only while budget_s > 0)
        self._checked = clock()
        self._off_until = 0.0
        self.polled_s = 0.0  # wall time spent with polling allowed / held off, for the node's figures
        self.held_s = 0.0
        self._allowed = budget_s

    def poll_s(self) -> float:
        """How long to poll before sleeping, now."""
        if self.budget_s <= 0:
            return 0.0
        now = self._clock()
        if now - self._checked >= CHECK_S:
            span = now - self._checked
            if self._allowed:
                self.polled_s += span
            else:
                self.held_s += span
            total = self._pressure()
            if total is None or (total - self._total) * 1e-6 > LIMIT * span:
                self._off_until = now + HOLD_S
                total = self._total if total is None else total
            self._total, self._checked = total, now
            self._allowed = 0.0 if now < self._off_until else self.budget_s
        return self._allowed

    def figures(self) -> dict:
        return {"poll_us": self.budget_s * 1e6, "polled_s": round(self.polled_s, 3),
                "poll_held_s": round(self.held_s, 3)}
