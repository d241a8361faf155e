"""What every control law shares: its configuration, its output, the task-space error, its linear
form, and the registry.

A law is a pure function of (t, measured q, q̇, reference, memory) → (output, new memory): no I/O,
no hidden state. The memory is whatever the law carries from one tick to the next (None before the
first tick); the caller keeps it. Each law is one module (tj.py, mtj.py, ct.py) defining a
:class:`ControlLaw` subclass with its ``name``, its own keys (``Options``, a dataclass of
:func:`bridge.params.param` fields: they become ``controller.<key>`` in a scenario) and its linear form
for the analysis (:meth:`ControlLaw.linear_matrices`), registered with :func:`register`; laws.py
imports them. Nothing outside a law's module asks which law it is.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from bridge.params import NoOptions
from controller.errors import ConfigError
from controller.robot_model import ModelEval, RobotModel
from controller.trajectory import Reference

DT = 0.01  # s: the paper's 10 ms, the controller's tick unless a scenario says otherwise


@dataclass(frozen=True)
class LawConfig:
    """Gains of a law (per task axis: the diagonals of Kp and Kd), its tick, and its own options."""

    kp: np.ndarray
    kd: np.ndarray
    dt: float = DT
    options: Any = NoOptions()


@dataclass(frozen=True)
class LinearForm:
    """A law linearised at e = 0, for the analysis: the law's class, its gains and options, the
    regulating factor where it has one (`k`, None otherwise) and, for a model-based law, the model's
    task-space inertia. :meth:`matrices` gives it as a discrete LTI controller."""

    law: type[ControlLaw]
    kp: np.ndarray
    kd: np.ndarray
    options: Any = NoOptions()
    k: float | None = None
    m_hat: np.ndarray | None = None

    @property
    def name(self) -> str:
        return self.law.name

    def matrices(self, n: int, dt: float) -> tuple[np.ndarray, ...]:
        """(Ac, Bc, Cc, Dc): ξ⁺ = Ac ξ + Bc w, F = Cc ξ + Dc w, with w = [e, ė] (2n)."""
        return self.law.linear_matrices(self, n, dt)

    def replace(self, **changes) -> LinearForm:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class LawOutput:
    """One tick's command and what it was computed from.

    `tau` is the joint command Q; `force` the task-space bracket of the law (F for TJ/MTJ, the
    auxiliary u for CT); `k` the regulating factor per task axis (zeros for TJ and CT).
    """

    tau: np.ndarray
    force: np.ndarray
    x: np.ndarray
    e: np.ndarray
    ed: np.ndarray
    k: np.ndarray
    ill_conditioned: bool = False


def task_error(ev: ModelEval, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
    """e = x_des − x and ė = ẋ_des − J q̇ (eq. 7, in task space; for an attitude or an angle, e is the
    task's own minimal error, see controller.task)."""
    return ev.error(ref.x), ref.xd - ev.xd


class ControlLaw(ABC):
    name: ClassVar[str]
    description: ClassVar[str] = ""
    Options: ClassVar[type] = NoOptions
    has_regulating_factor: ClassVar[bool] = False  # k in ticks.csv means something (MTJ)

    def __init__(self, model: RobotModel, config: LawConfig):
        n = model.ntask
        for label, gain in (("kp", config.kp), ("kd", config.kd)):
            if np.shape(gain) != (n,):
                raise ConfigError(f"controller.{label}", f"needs {n} values (one per task axis), got {np.shape(gain)}")
            if np.any(np.asarray(gain) < 0):
                raise ConfigError(f"controller.{label}", f"must be ≥ 0, got {list(gain)}")
        if type(config.options) is NoOptions:  # the law's own defaults
            config = dataclasses.replace(config, options=self.Options())
        if not isinstance(config.options, self.Options):
            raise TypeError(f"{self.name} takes {self.Options.__name__}, got {type(config.options).__name__}")
        self.model = model
        self.config = config
        self.kp = np.asarray(config.kp, dtype=float)
        self.kd = np.asarray(config.kd, dtype=float)
        self.zero_k = np.zeros(n)

    def initial_memory(self) -> Any:
        return None

    def linear_form(self, m_hat: np.ndarray | None) -> LinearForm:
        """This law linearised at e = 0 (`m_hat`: the controller model's task-space inertia there)."""
        return LinearForm(type(self), self.kp, self.kd, self.config.options)

    @classmethod
    def linear_matrices(cls, form: LinearForm, n: int, dt: float) -> tuple[np.ndarray, ...]:
        """A memoryless PD force by default: F = Kp e + Kd ė."""
        pd = np.hstack([np.diag(form.kp), np.diag(form.kd)])
        return np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros((n, 0)), pd

    @abstractmethod
    def compute(self, t: float, q: np.ndarray, qd: np.ndarray, ref: Reference,
                memory: Any) -> tuple[LawOutput, Any]:
        """The command for the sample (q, q̇) taken at t."""


LAWS: dict[str, type[ControlLaw]] = {}


def register(cls: type[ControlLaw]) -> type[ControlLaw]:
    """Adds a law to the registry under its name (a class decorator). The registry lists its laws by name, so
    that what it says (the valid names of an error, the keys' documentation) does not depend on which module
    was imported first."""
    if cls.name in LAWS and LAWS[cls.name] is not cls:
        raise ValueError(f"two control laws named {cls.name!r}")
    LAWS[cls.name] = cls
    ordered = sorted(LAWS.items())
    LAWS.clear()
    LAWS.update(ordered)
    return cls
