"""What the channel between plant and controller does to the signals: seeded sensor noise and
actuator saturation. The same objects serve the in-process loop and the plant node, so that the same
seed gives the same numbers on every path.
"""

from __future__ import annotations

import numpy as np


class SensorNoise:
    """Gaussian noise on positions and velocities, seeded; one draw of q then q̇ per tick, in order."""

    def __init__(self, q_std: np.ndarray, qd_std: np.ndarray, seed: int):
        self.q_std = np.asarray(q_std, dtype=float)
        self.qd_std = np.asarray(qd_std, dtype=float)
        self.seed = int(seed)
        self.enabled = bool(np.any(self.q_std > 0) or np.any(self.qd_std > 0))
        self._rng = np.random.default_rng(self.seed)

    def apply(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.enabled:
            return q, qd
        return (q + self.q_std * self._rng.standard_normal(q.shape),
                qd + self.qd_std * self._rng.standard_normal(qd.shape))


def saturate(tau: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
    """Clips each command to ±tau_max (inf: no limit)."""
    return np.clip(tau, -tau_max, tau_max)
