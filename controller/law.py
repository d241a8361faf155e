"""What every control law shares: its configuration, its output, the task-space error, the registry.

A law is a pure function of (t, measured q, q̇, reference, memory) → (output, new memory): no I/O,
no hidden state. The memory is whatever the law carries from one tick to the next (None before the
first tick); the caller keeps it. The laws themselves are in tj.py, mtj.py and ct.py, registered by
name in laws.py.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from controller.robot_model import ModelEval, RobotModel
from controller.trajectory import Reference


@dataclass(frozen=True)
class LawConfig:
    """Gains and options of a law; arrays are per task axis (the diagonals of Kp, Kd, e_max, ė_max)."""

    kp: np.ndarray
    kd: np.ndarray
    dt: float = 0.01
    k_mode: str = "exp"  # MTJ regulating factor: exp (15b) | switch (14) | one | zero
    e_max: np.ndarray = field(default_factory=lambda: np.array([np.inf]))
    edot_max: np.ndarray = field(default_factory=lambda: np.array([np.inf]))
    mtj_memory: str = "force"  # MTJ stored quantity: force (task-space F) | torque (joint Q)
    accel_term: bool = False  # MTJ with eq. (12a)'s ë, estimated by a finite difference of ė
    ct_cond_max: float = 1e6  # CT: cond(J) above this is reported and solved by damped least squares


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
    """e = x_des − x and ė = ẋ_des − J q̇ (eq. 7, in task space)."""
    return ref.x - ev.x, ref.xd - ev.xd


class ControlLaw(ABC):
    name: ClassVar[str]

    def __init__(self, model: RobotModel, config: LawConfig):
        n = model.ntask
        for label, gain in (("kp", config.kp), ("kd", config.kd)):
            if np.shape(gain) != (n,):
                raise ValueError(f"{label} needs {n} values (one per task axis), got {np.shape(gain)}")
            if np.any(np.asarray(gain) < 0):
                raise ValueError(f"{label} must be ≥ 0, got {list(gain)}")
        self.model = model
        self.config = config
        self.kp = np.asarray(config.kp, dtype=float)
        self.kd = np.asarray(config.kd, dtype=float)
        self.zero_k = np.zeros(n)

    def initial_memory(self) -> Any:
        return None

    @abstractmethod
    def compute(self, t: float, q: np.ndarray, qd: np.ndarray, ref: Reference,
                memory: Any) -> tuple[LawOutput, Any]:
        """The command for the sample (q, q̇) taken at t."""
