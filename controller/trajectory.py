"""Reference trajectories in task space: x_des(t), ẋ_des(t), ẍ_des(t), all analytic.

A trajectory is anything with ``sample(t) -> Reference``. Each kind is registered by name with its own
keys (``trajectory.<key>`` in a scenario, a dataclass of :func:`bridge.params.param` fields) and a
factory ``build(options, ntask)`` that checks them against the task (``build(options, ntask, start)``
for a kind registered with ``needs_start``: it plans from the task vector at the plant's initial
state); :func:`make_trajectory` builds one from a kind name and its options. A new kind is a class and
one :func:`register` call (the free-flyer manoeuvre, ``capture``, is in :mod:`controller.capture`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np

from bridge.params import param
from controller.errors import ConfigError


@dataclass(frozen=True)
class Reference:
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray


class Trajectory(Protocol):
    @property
    def dim(self) -> int: ...  # the task vector's size (read-only: a field of a frozen dataclass, or a property)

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


@dataclass(frozen=True)
class Eq31Options:
    omega: float = param(1.0, "float", unit="rad/s", doc="eq. (31)'s ω")


@dataclass(frozen=True)
class HoldOptions:
    point: list = param([1.0], "floats", size="ntask", unit="m", doc="the fixed point of kind = hold")


def _eq31(o: Eq31Options, ntask: int | None) -> Trajectory:
    if ntask not in (None, 2):
        raise ConfigError("trajectory.kind", f"eq31 is a planar path: needs 2 task axes, got {ntask}")
    return PaperEq31(omega=o.omega)


def _hold(o: HoldOptions, ntask: int | None) -> Trajectory:
    point = tuple(o.point) * ntask if len(o.point) == 1 and ntask else tuple(o.point)
    if ntask is not None and len(point) != ntask:
        raise ConfigError("trajectory.point", f"needs {ntask} values (one per task axis), got {len(point)}")
    return Hold(point=point)


@dataclass(frozen=True)
class TrajectoryKind:
    name: str
    Options: type
    build: Callable[..., Trajectory]  # (options, task size or None: unchecked[, start])
    description: str
    needs_start: bool = False  # build also gets `start`: the task vector at the plant's initial state


TRAJECTORIES: dict[str, TrajectoryKind] = {}


def register(kind: TrajectoryKind) -> TrajectoryKind:
    TRAJECTORIES[kind.name] = kind
    return kind


register(TrajectoryKind("eq31", Eq31Options, _eq31, "the paper's eq. (31): a circle with a 5ω ripple (Example 1)"))
register(TrajectoryKind("hold", HoldOptions, _hold, "a fixed point (regulation)"))


def make_trajectory(kind: str, options: Any = None, ntask: int | None = None, start: np.ndarray | None = None,
                    **params) -> Trajectory:
    """A trajectory of `kind` from its options (or keyword parameters, the others at their defaults).
    `start` is the task vector at the plant's initial state, for the kinds that plan from it."""
    try:
        k = TRAJECTORIES[kind]
    except KeyError:
        raise ConfigError("trajectory.kind", f"unknown trajectory kind {kind!r}; valid: {', '.join(TRAJECTORIES)}"
                          ) from None
    if options is None:
        names = {f.name for f in fields(k.Options)}
        options = k.Options(**{n: (list(v) if isinstance(v, tuple) else v) for n, v in params.items() if n in names})
    if k.needs_start:
        if start is None:
            raise ConfigError("trajectory.kind", f"{kind} plans from the task's start: needs the plant's initial state")
        return k.build(options, ntask, np.asarray(start, dtype=float))
    return k.build(options, ntask)


from controller import capture  # noqa: E402, F401  (registers the free-flyer manoeuvre of Example 2)
