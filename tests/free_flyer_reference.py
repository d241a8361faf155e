"""The free-flyer's kinematics and momentum written out independently of MuJoCo's computations.

From the MJCF's own parameters only (each body's frame offset and orientation in its parent, its
joint's axis, its centre of mass, mass and principal inertia: MuJoCo's compiled model arrays, read
as data), the bodies' poses and velocities are propagated down the tree from (q, q̇) in MuJoCo's
conventions (free joint: world-frame linear velocity of the base's origin, body-frame angular
velocity; hinges about their axis in the child body's frame, anchored at its origin), and from them
the system's linear momentum P = Σ mᵢ vᵢ and its angular momentum about the system's centre of mass
L = Σ (Iᵢ ωᵢ + mᵢ (cᵢ − c) × (vᵢ − v_c)). No MuJoCo kinematics, Jacobian or momentum routine is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


@dataclass
class BodyState:
    pos: np.ndarray  # origin of the body frame, world
    rot: np.ndarray  # body frame → world
    vel: np.ndarray  # velocity of the origin, world
    omega: np.ndarray  # angular velocity, world


class Tree:
    """The model's bodies as plain parameters (read once from the compiled model)."""

    def __init__(self, model: mujoco.MjModel):
        m = model
        if m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or m.body_jntnum[1] != 1:
            raise ValueError("expects body 1 on a free joint")
        self.n = m.nbody
        self.parent = m.body_parentid.copy()
        self.offset = m.body_pos.copy()
        self.orient = np.array([quat_to_mat(q) for q in m.body_quat])
        self.mass = m.body_mass.copy()
        self.com = m.body_ipos.copy()
        self.inertia = np.array([quat_to_mat(q) @ np.diag(i) @ quat_to_mat(q).T
                                 for q, i in zip(m.body_iquat, m.body_inertia, strict=True)])
        self.joint: list[tuple[int, int, np.ndarray] | None] = [None] * m.nbody  # (qpos, dof, axis) of a hinge
        for b in range(2, m.nbody):
            if m.body_jntnum[b] == 0:
                continue
            j = m.body_jntadr[b]
            if m.body_jntnum[b] != 1 or m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or np.any(m.jnt_pos[j]):
                raise ValueError(f"body {b}: expects one hinge anchored at the body's origin")
            self.joint[b] = (int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), m.jnt_axis[j].copy())
        self.sites = {m.site(i).name: (int(m.site_bodyid[i]), m.site_pos[i].copy()) for i in range(m.nsite)}

    def bodies(self, q: np.ndarray, qd: np.ndarray) -> list[BodyState | None]:
        states: list[BodyState | None] = [None] * self.n
        rot = quat_to_mat(q[3:7])
        states[1] = BodyState(q[:3].copy(), rot, qd[:3].copy(), rot @ qd[3:6])
        for b in range(2, self.n):
            a = states[self.parent[b]]
            rot = a.rot @ self.orient[b]
            omega = a.omega.copy()
            if self.joint[b] is not None:
                qadr, dadr, axis = self.joint[b]
                rot = rot @ axis_rotation(axis, q[qadr])
                omega = omega + rot @ axis * qd[dadr]
            pos = a.pos + a.rot @ self.offset[b]
            states[b] = BodyState(pos, rot, a.vel + np.cross(a.omega, pos - a.pos), omega)
        return states

    def site(self, name: str, q: np.ndarray) -> np.ndarray:
        body, offset = self.sites[name]
        s = self.bodies(q, np.zeros(len(q) - 1))[body]
        return s.pos + s.rot @ offset

    def momentum(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P, L about the system's centre of mass), world frame."""
        states = self.bodies(q, qd)
        masses, coms, vels, spins = [], [], [], []
        for b in range(1, self.n):
            s = states[b]
            c = s.pos + s.rot @ self.com[b]
            masses.append(self.mass[b])
            coms.append(c)
            vels.append(s.vel + np.cross(s.omega, c - s.pos))
            spins.append(s.rot @ self.inertia[b] @ s.rot.T @ s.omega)
        m, c, v = np.array(masses), np.array(coms), np.array(vels)
        total = m.sum()
        p = (m[:, None] * v).sum(axis=0)
        centre, v_centre = (m[:, None] * c).sum(axis=0) / total, p / total
        angular = sum(spins) + (m[:, None] * np.cross(c - centre, v - v_centre)).sum(axis=0)
        return p, angular
