"""What the command signals mean: the map between the actuators' commands on the bus (``tau1…tauN``)
and the FMU's generalised forces (its inputs ``tau[i]``, MuJoCo's ``qfrc_applied``).

For hinge and slide joints they are the same. For a free joint (a floating base) MuJoCo's generalised
force is a force on the body's origin in the WORLD frame (``tau[1..3]``) and a torque in the BODY
frame (``tau[4..6]``). A spacecraft's thrusters are fixed to its body, so their forces are along the
body's axes; its reaction wheels' torques are body-frame torques already. With ``base_frame = "body"``
the bus carries the base's forces in the body frame: the controller rotates its world-frame force
into the body frame with the attitude it measured (F_b = R̂ᵀ F_w), the plant saturates each
thruster and rotates the force back with the true attitude (F_w = R F_b) before the FMU gets it. The
torques pass unchanged (both are body-frame). With ``base_frame = "world"`` nothing is converted.

The FMU holds its inputs over a communication step, so a body-fixed thrust is applied as the world
force it had at t_n for the whole 10 ms: an error of order |ω| dt in direction (5e-4 rad at 0.05 rad/s).

Both nodes use the same map (it is part of the interface, like the DBC); it is identity unless the
plant has a free joint and the scenario asks for body-frame forces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BASE_FRAMES = ("world", "body")


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z), normalised first (a measured one is not quite unit)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class Actuation:
    """The free joints whose force inputs travel in their body frame: (qpos address, dof address) each."""

    body_frame_bases: tuple[tuple[int, int], ...] = ()

    @property
    def identity(self) -> bool:
        return not self.body_frame_bases

    def to_actuators(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Generalised forces (the law's, MuJoCo's conventions) → actuator commands, at the attitude in q."""
        if self.identity:
            return tau
        u = np.array(tau, dtype=float)
        for qadr, dadr in self.body_frame_bases:
            u[dadr:dadr + 3] = quat_to_mat(q[qadr + 3:qadr + 7]).T @ tau[dadr:dadr + 3]
        return u

    def to_generalised(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Actuator commands (as applied, after saturation) → the FMU's generalised forces, at the attitude in q."""
        if self.identity:
            return u
        tau = np.array(u, dtype=float)
        for qadr, dadr in self.body_frame_bases:
            tau[dadr:dadr + 3] = quat_to_mat(q[qadr + 3:qadr + 7]) @ u[dadr:dadr + 3]
        return tau


IDENTITY = Actuation()
