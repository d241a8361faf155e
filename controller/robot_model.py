"""The robot model the controller knows: the task's kinematics, J, J̇q̇, and for CT H and C.

Loaded from an MJCF through MuJoCo's Python API into an instance of its own: it is the controller's
knowledge, not the truth the plant FMU integrates, and its mass properties can be wrong on purpose
(`mass_error`). The task vector is a :class:`controller.task.Task` of registered blocks (`task`, the
scenario's ``controller.task``); without one it is the position of one MuJoCo site along the chosen
world axes (for the planar arm: the end effector's x and y). For a floating base (a free joint) H is
the full floating-base mass matrix and C the bias forces MuJoCo computes for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from controller.errors import ConfigError
from controller.task import PositionBlock, Task, parse


@dataclass(frozen=True)
class ModelEval:
    """The model evaluated at one (q, q̇): task position x, velocity ẋ = J q̇, J, J̇q̇, and H, C if asked.
    `task` says how a reference is compared with x (:meth:`error`)."""

    x: np.ndarray
    xd: np.ndarray
    J: np.ndarray
    Jdot_qd: np.ndarray
    H: np.ndarray | None = None
    C: np.ndarray | None = None
    task: Task | None = None

    def error(self, x_des: np.ndarray) -> np.ndarray:
        """e = x_des ⊖ x: a difference, or the task's own error (attitude, angles)."""
        return x_des - self.x if self.task is None else self.task.error(x_des, self.x)


class RobotModel:
    """Evaluates kinematics and dynamics of an MJCF model for the controller.

    `mass_error` scales every body's mass and rotational inertia by (1 + mass_error): 0.1 is the
    paper's "mass properties perturbed by 10 %" read as every body 10 % heavier, centres of mass and
    geometry unchanged (the kinematics, J and J̇q̇ stay exact; only H and C are wrong).
    """

    def __init__(self, mjcf: str | Path, site: str = "end_effector", task_axes: tuple[int, ...] = (0, 1),
                 mass_error: float = 0.0, task: str = ""):
        self.path = Path(mjcf)
        try:
            self.model = mujoco.MjModel.from_xml_path(str(self.path))
        except ValueError as exc:
            raise ConfigError("controller.model", f"{self.path}: MuJoCo cannot load the controller's model: {exc}"
                              ) from exc
        m = self.model
        if task.strip():
            try:
                self.task = Task(parse(task), m)
            except ConfigError as exc:
                raise ConfigError(exc.key, f"{self.path}: {exc.reason}") from None
        else:  # the position of one site along some world axes
            site_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
            if site_id < 0:
                sites = [m.site(i).name for i in range(m.nsite)]
                raise ConfigError("controller.site",
                                  f"{self.path}: no site {site!r} for the task point (sites: {sites})")
            if not task_axes or any(a not in (0, 1, 2) for a in task_axes):
                raise ConfigError("controller.task_axes",
                                  f"task axes must be a subset of 0, 1, 2 (x, y, z), got {task_axes}")
            self.task = Task([PositionBlock([site], rows=tuple(task_axes))], m)
        if mass_error <= -1.0:
            raise ConfigError("controller.model_error",
                              f"mass_error must be > -1 (a body cannot have negative mass), got {mass_error}")
        self.mass_error = float(mass_error)
        with np.errstate(over="ignore"):
            m.body_mass[1:] *= 1.0 + mass_error
            m.body_inertia[1:] *= 1.0 + mass_error
        if not (np.isfinite(m.body_mass).all() and np.isfinite(m.body_inertia).all()):
            raise ConfigError("controller.model_error", f"{mass_error:g}: the bodies' masses and inertias times "
                                                        f"(1 + {mass_error:g}) are beyond the largest number")
        self.data = mujoco.MjData(m)
        self.nq, self.nv, self.ntask = m.nq, m.nv, self.task.dim
        self._H = np.zeros((m.nv, m.nv))

    def evaluate(self, q: np.ndarray, qd: np.ndarray, *, dynamics: bool = False) -> ModelEval:
        """x, J, J̇q̇ (and H, C) at (q, q̇). A quaternion in q need not be of unit norm (a measurement through
        the frames is not quite): MuJoCo normalises it for the kinematics."""
        m, d = self.model, self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        if dynamics:
            mujoco.mj_fwdPosition(m, d)  # kinematics, centres of mass, composite inertia (qM)
            mujoco.mj_fwdVelocity(m, d)  # body velocities, qfrc_bias = C(q, q̇) (+ gravity, if the model has it)
        else:  # only what the task's J and J̇q̇ need: poses, centres of mass and the bodies' velocities
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
        x, J, jdot_qd = self.task.evaluate(m, d, qd)
        H = C = None
        if dynamics:
            mujoco.mj_fullM(m, d, self._H)
            H, C = self._H.copy(), d.qfrc_bias.copy()
        return ModelEval(x=x, xd=J @ qd, J=J, Jdot_qd=jdot_qd, H=H, C=C, task=None if self.task.plain else self.task)

    def position(self, q: np.ndarray) -> np.ndarray:
        """x at q: the task's position alone (the kinematics only; the same x as :meth:`evaluate`'s)."""
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.task.position(self.model, self.data)

    def task_error(self, x_des: np.ndarray, x: np.ndarray) -> np.ndarray:
        """e = x_des ⊖ x for this model's task."""
        return self.task.error(x_des, x)
