"""The one hold/watchdog policy, shared by the in-process loop and the plant node.

Each tick the plant either has a fresh valid command or it has none (lost, dropped as non-finite, late
in real time). Without one it holds the last valid command; once ``watchdog_ticks`` ticks have passed
since the last valid command arrived it applies zero torque (the safe state) until a valid command
comes again. ``age`` (``cmd_age`` in ticks.csv) is the ticks since the last valid command arrived;
before any command, a run at tick n is n + 1 ticks past it.
"""

from __future__ import annotations

import numpy as np


class CommandHold:
    def __init__(self, nv: int, watchdog_ticks: int):
        self.watchdog_ticks = watchdog_ticks
        self.last = np.zeros(nv)
        self._zero = np.zeros(nv)
        self.last_at: int | None = None
        self.trips = 0  # times the watchdog went off (zero torque after holding)
        self.tripped = False

    def update(self, n: int, tau: np.ndarray | None) -> tuple[np.ndarray, int]:
        """The command to apply over tick n and its age, given tick n's fresh command (None: none)."""
        if tau is not None:
            self.last, self.last_at = tau, n
        age = n + 1 if self.last_at is None else n - self.last_at
        if age >= self.watchdog_ticks:
            if not self.tripped:
                self.trips += 1
            self.tripped = True
            return self._zero, age
        self.tripped = False
        return self.last, age
