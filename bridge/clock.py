"""Wall-clock ticks with absolute deadlines (no drift: deadline n is start + n·dt, never "now + dt").

``wait(n)`` sleeps until deadline n (most of the way with ``time.sleep``, the last stretch spinning on
``perf_counter``) and returns how late it woke. A tick whose deadline has already passed by a whole
period is a deadline miss; the caller decides what to skip.
"""

from __future__ import annotations

import time

SPIN_S = 2e-4  # the last 0.2 ms are spun: sleep() on this kind of machine overshoots by ~60 µs


class WallClock:
    def __init__(self, dt: float, start: float | None = None):
        self.dt = dt
        self.start = time.perf_counter() if start is None else start

    def deadline(self, n: int) -> float:
        return self.start + n * self.dt

    def wait(self, n: int) -> float:
        """Sleeps until deadline n; returns the lateness in seconds (≥ 0)."""
        target = self.deadline(n)
        remaining = target - time.perf_counter()
        if remaining > SPIN_S:
            time.sleep(remaining - SPIN_S)
        while True:
            now = time.perf_counter()
            if now >= target:
                return now - target
