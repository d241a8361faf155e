"""Reference trajectories in task space: x_des(t), ẋ_des(t), ẍ_des(t), all analytic.

A trajectory is anything with ``sample(t) -> Reference``; :func:`make_trajectory` builds one from a
kind name and its parameters (``trajectory.*`` in a scenario).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Reference:
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray


class Trajectory(Protocol):
    dim: int

    def sample(self, t: float) -> Reference: ...


@dataclass(frozen=True)
class PaperEq31:
    """Eq. (31), Example 1: a circle of radius √(l1² + l2²) with a 5ω ripple of 0.1 m on both axes.

    x = R cos(ωt + π/4) + 0.1 sin(5ωt),  y = R sin(ωt + π/4) + 0.1 sin(5ωt),  R = √(l1² + l2²).
    At t = 0 it is at (l1, l2) = (1, 1) m, the tip position at q = (0, π/2).
    """

    omega: float = 1.0
    l1: float = 1.0
    l2: float = 1.0
    dim: int = 2

    def sample(self, t: float) -> Reference:
        w, r = self.omega, math.hypot(self.l1, self.l2)
        a, b = w * t + math.pi / 4, 5 * w * t
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        x = np.array([r * ca + 0.1 * sb, r * sa + 0.1 * sb])
        xd = np.array([-r * w * sa + 0.5 * w * cb, r * w * ca + 0.5 * w * cb])
        xdd = np.array([-r * w * w * ca - 2.5 * w * w * sb, -r * w * w * sa - 2.5 * w * w * sb])
        return Reference(x, xd, xdd)


@dataclass(frozen=True)
class Hold:
    """A fixed point: x_des = point, ẋ_des = ẍ_des = 0 (regulation, small-perturbation checks)."""

    point: tuple[float, ...] = (1.0, 1.0)

    @property
    def dim(self) -> int:
        return len(self.point)

    def sample(self, t: float) -> Reference:
        z = np.zeros(len(self.point))
        return Reference(np.array(self.point, dtype=float), z, z.copy())


TRAJECTORIES: dict[str, Callable[..., Trajectory]] = {"eq31": PaperEq31, "hold": Hold}


def make_trajectory(kind: str, **params) -> Trajectory:
    try:
        factory = TRAJECTORIES[kind]
    except KeyError:
        raise ValueError(f"unknown trajectory kind {kind!r}; valid: {', '.join(TRAJECTORIES)}") from None
    return factory(**params)
