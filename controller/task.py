"""The task vector the controller controls: blocks of task coordinates, each a registered kind.

A task is a list of blocks written as one string, ``"position base; attitude base; position ee1 xyz;
angle ee1 arm1_link1 y"`` (``controller.task`` in a scenario); empty means the position of
``controller.site`` along ``controller.task_axes`` (the planar arm's x, y). Each block kind is a
:class:`TaskBlock` subclass registered with :func:`register` under its ``kind``; a block knows its size
from its arguments alone (:meth:`TaskBlock.size_of`, so a scenario's vector sizes can be checked
without loading the model), binds its names to MuJoCo ids (:meth:`TaskBlock.bind`), evaluates its
coordinates x, Jacobian J and bias J̇q̇ from MuJoCo's kinematics, and says what the error between a
reference and the current value is (:meth:`TaskBlock.error`: a difference for positions; for an
attitude the rotation vector of R_des Rᵀ, a minimal error from the quaternion error, never Euler
angles; an angle difference wrapped to (−π, π]).

Kinds shipped:

- ``position SITE [AXES]``: the site's world position along AXES (``xyz`` by default, e.g. ``xy``);
  J = the rows of ``mj_jacSite``'s translational Jacobian. (3 or fewer rows)
- ``attitude SITE``: the site's orientation in the world as a rotation vector φ (R = exp([φ]×)); its
  rate is the world angular velocity, J = ``mj_jacSite``'s rotational Jacobian, and the error is
  log(R_des Rᵀ) (world frame). (3 rows)
- ``angle SITE BODY AXIS``: the rotation angle of the site relative to BODY about BODY's AXIS (x, y or z),
  the twist of the relative quaternion; J = n_wᵀ (J_ω,site − J_ω,body) with n_w the axis in the
  world. Exact when the site turns relative to the body about that axis only (a chain of parallel
  joints, as an arm's pitch joints), which :meth:`AngleBlock.bind` checks at the model's reference
  configuration. (1 row)
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar

import mujoco
import numpy as np

from controller.errors import ConfigError

TASK_KEY = "controller.task"
AXES = "xyz"


# -- rotations (quaternions w, x, y, z) ----------------------------------------------------------------


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(phi))
    if angle < 1e-12:
        return np.array([1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]]) / math.sqrt(1.0 + 0.25 * angle * angle)
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * phi[0], s * phi[1], s * phi[2]])


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """The rotation vector (axis · angle, angle in [0, π]) of a unit quaternion, either sign."""
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    v = q[1:]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v  # first order: exact to O(angle³)
    return (2.0 * math.atan2(s, float(q[0])) / s) * v


def quat_from_mat(mat: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat, dtype=float).reshape(9))
    return q


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors (numpy's cross costs tens of µs a call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles into (−π, π]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


# -- blocks ------------------------------------------------------------------------------------------


class TaskBlock(ABC):
    """One block of task coordinates. `args` are the words after the kind in the task string."""

    kind: ClassVar[str]
    usage: ClassVar[str]

    def __init__(self, args: list[str]):
        self.args = args
        self.dim = self.size_of(args)

    @classmethod
    @abstractmethod
    def size_of(cls, args: list[str]) -> int:
        """The block's number of rows from its arguments (ConfigError if they are wrong)."""

    @abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Resolves names to ids (ConfigError naming what is missing)."""

    @abstractmethod
    def position(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        """x at the configuration in `d` (its kinematics already computed)."""

    @abstractmethod
    def evaluate(self, m: mujoco.MjModel, d: mujoco.MjData, qd: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, J, J̇q̇) at the state in `d` (positions and velocities already propagated)."""

    def error(self, x_des: np.ndarray, x: np.ndarray) -> np.ndarray:
        return x_des - x

    @property
    def text(self) -> str:
        return " ".join([self.kind, *self.args])

    @classmethod
    def _bad(cls, reason: str) -> ConfigError:
        return ConfigError(TASK_KEY, f"{reason} (usage: {cls.usage})")


_OBJECTS = {"site": (mujoco.mjtObj.mjOBJ_SITE, "sites", "nsite"), "body": (mujoco.mjtObj.mjOBJ_BODY, "bodies", "nbody")}


def _object_id(m: mujoco.MjModel, kind: str, name: str) -> int:
    """The id of the model's `kind` ("site" or "body") named `name`; ConfigError naming the ones there are."""
    obj, plural, count = _OBJECTS[kind]
    i = mujoco.mj_name2id(m, obj, name)
    if i < 0:
        there = [getattr(m, kind)(k).name for k in range(getattr(m, count))]
        raise ConfigError(TASK_KEY, f"no {kind} {name!r} in the model ({plural}: {there})")
    return i


class PositionBlock(TaskBlock):
    kind = "position"
    usage = "position SITE [AXES], AXES a subset of xyz"

    def __init__(self, args: list[str], rows: tuple[int, ...] | None = None):
        if rows is not None:  # the legacy form: site and axis indices
            self.rows = list(rows)
            super().__init__([args[0], "".join(AXES[r] for r in rows)])
            return
        super().__init__(args)
        self.rows = [AXES.index(a) for a in (args[1] if len(args) > 1 else AXES)]

    @classmethod
    def size_of(cls, args):
        if len(args) not in (1, 2):
            raise cls._bad(f"'position' takes a site and optionally axes, got {args}")
        axes = args[1] if len(args) > 1 else AXES
        if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
            raise cls._bad(f"axes {axes!r} must be distinct letters among x, y, z")
        return len(axes)

    def bind(self, model):
        self.site = _object_id(model, "site", self.args[0])
        self._jacp = np.zeros((3, model.nv))
        self._jdot = np.zeros((3, model.nv))

    def position(self, m, d):
        return d.site_xpos[self.site][self.rows].copy()

    def evaluate(self, m, d, qd):
        mujoco.mj_jacSite(m, d, self._jacp, None, self.site)
        mujoco.mj_jacDot(m, d, self._jdot, None, d.site_xpos[self.site], m.site_bodyid[self.site])
        rows = self.rows
        return self.position(m, d), self._jacp[rows].copy(), self._jdot[rows] @ qd


class AttitudeBlock(TaskBlock):
    kind = "attitude"
    usage = "attitude SITE"

    @classmethod
    def size_of(cls, args):
        if len(args) != 1:
            raise cls._bad(f"'attitude' takes one site, got {args}")
        return 3

    def bind(self, model):
        self.site = _object_id(model, "site", self.args[0])
        self._jacr = np.zeros((3, model.nv))
        self._jdot = np.zeros((3, model.nv))

    def position(self, m, d):
        return rotvec_from_quat(quat_from_mat(d.site_xmat[self.site]))

    def evaluate(self, m, d, qd):
        mujoco.mj_jacSite(m, d, None, self._jacr, self.site)
        mujoco.mj_jacDot(m, d, None, self._jdot, d.site_xpos[self.site], m.site_bodyid[self.site])
        return self.position(m, d), self._jacr.copy(), self._jdot @ qd

    def error(self, x_des, x):
        """log(R_des Rᵀ): the rotation (world frame) that takes the current attitude to the reference."""
        return rotvec_from_quat(quat_mul(quat_from_rotvec(x_des), quat_conj(quat_from_rotvec(x))))


class AngleBlock(TaskBlock):
    kind = "angle"
    usage = "angle SITE BODY AXIS, AXIS one of x, y, z (of BODY's frame)"
    TWIST_TOL = 1e-9  # |swing| at the reference configuration: the relative rotation is about the axis

    @classmethod
    def size_of(cls, args):
        if len(args) != 3 or args[2] not in AXES or len(args[2]) != 1:
            raise cls._bad(f"'angle' takes a site, a body and one axis letter, got {args}")
        return 1

    def bind(self, model):
        self.site = _object_id(model, "site", self.args[0])
        self.body = _object_id(model, "body", self.args[1])
        self.axis = np.eye(3)[AXES.index(self.args[2])]
        nv = model.nv
        self._jrs, self._jrb = np.zeros((3, nv)), np.zeros((3, nv))
        self._jds, self._jdb = np.zeros((3, nv)), np.zeros((3, nv))
        self._check_twist(model)

    def _check_twist(self, model):
        """The site must turn relative to the body about the axis only: checked at random configurations."""
        d = mujoco.MjData(model)
        rng = np.random.default_rng(0)
        for _ in range(3):
            mujoco.mj_resetData(model, d)
            d.qpos[:] = model.qpos0  # quaternions stay valid: only hinge and slide joints are moved
            for j in range(model.njnt):
                if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                    d.qpos[model.jnt_qposadr[j]] = rng.uniform(-1.5, 1.5)
            mujoco.mj_kinematics(model, d)
            rel = self._relative(d)
            swing = rel[1:] - np.dot(rel[1:], self.axis) * self.axis
            if np.linalg.norm(swing) > self.TWIST_TOL:
                raise ConfigError(TASK_KEY, f"angle {' '.join(self.args)}: the site does not turn about that axis "
                                            f"of the body only (swing {np.linalg.norm(swing):.2e})")

    def _relative(self, d):
        q = quat_mul(quat_conj(d.xquat[self.body]), quat_from_mat(d.site_xmat[self.site]))
        return -q if q[0] < 0 else q

    def position(self, m, d):
        rel = self._relative(d)
        return np.array([2.0 * math.atan2(float(np.dot(rel[1:], self.axis)), float(rel[0]))])

    def evaluate(self, m, d, qd):
        x = self.position(m, d)
        n_w = d.xmat[self.body].reshape(3, 3) @ self.axis
        mujoco.mj_jacSite(m, d, None, self._jrs, self.site)
        mujoco.mj_jacBody(m, d, None, self._jrb, self.body)
        mujoco.mj_jacDot(m, d, None, self._jds, d.site_xpos[self.site], m.site_bodyid[self.site])
        mujoco.mj_jacDot(m, d, None, self._jdb, d.xpos[self.body], self.body)
        jrel = self._jrs - self._jrb
        J = (n_w @ jrel)[None, :]
        w_body = self._jrb @ qd
        bias = cross3(w_body, n_w) @ (jrel @ qd) + n_w @ ((self._jds - self._jdb) @ qd)
        return x, J, np.array([bias])

    def error(self, x_des, x):
        return wrap_angle(x_des - x)


TASK_BLOCKS: dict[str, type[TaskBlock]] = {}


def register(cls: type[TaskBlock]) -> type[TaskBlock]:
    if cls.kind in TASK_BLOCKS and TASK_BLOCKS[cls.kind] is not cls:
        raise ValueError(f"two task block kinds named {cls.kind!r}")
    TASK_BLOCKS[cls.kind] = cls
    return cls


for _cls in (PositionBlock, AttitudeBlock, AngleBlock):
    register(_cls)


def parse(text: str) -> list[TaskBlock]:
    """The blocks of a task string (ConfigError naming the block and the reason)."""
    blocks = []
    for part in text.split(";"):
        words = part.split()
        if not words:
            continue
        cls = TASK_BLOCKS.get(words[0])
        if cls is None:
            raise ConfigError(TASK_KEY, f"unknown task block {words[0]!r} in {part.strip()!r}; valid: "
                                        f"{', '.join(TASK_BLOCKS)}")
        blocks.append(cls(words[1:]))
    if not blocks:
        raise ConfigError(TASK_KEY, f"no task block in {text!r}")
    return blocks


def task_size(text: str, task_axes: tuple[int, ...] | list[int]) -> int:
    """The task's dimension from the scenario's words alone (no model)."""
    return sum(b.dim for b in parse(text)) if text.strip() else len(task_axes)


class Task:
    """The stacked blocks: x, J, J̇q̇ and the error of the whole task vector."""

    def __init__(self, blocks: list[TaskBlock], model: mujoco.MjModel):
        self.blocks = blocks
        for b in blocks:
            b.bind(model)
        self.dim = sum(b.dim for b in blocks)
        self.slices = []
        start = 0
        for b in blocks:
            self.slices.append(slice(start, start + b.dim))
            start += b.dim
        self.plain = all(type(b).error is TaskBlock.error for b in blocks)  # e = x_des − x throughout

    @property
    def text(self) -> str:
        return "; ".join(b.text for b in self.blocks)

    def position(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        if len(self.blocks) == 1:
            return self.blocks[0].position(m, d)
        return np.concatenate([b.position(m, d) for b in self.blocks])

    def evaluate(self, m: mujoco.MjModel, d: mujoco.MjData, qd: np.ndarray) -> tuple[np.ndarray, ...]:
        if len(self.blocks) == 1:
            return self.blocks[0].evaluate(m, d, qd)
        parts = [b.evaluate(m, d, qd) for b in self.blocks]
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))

    def error(self, x_des: np.ndarray, x: np.ndarray) -> np.ndarray:
        if self.plain:
            return x_des - x
        return np.concatenate([b.error(x_des[s], x[s]) for b, s in zip(self.blocks, self.slices, strict=True)])
