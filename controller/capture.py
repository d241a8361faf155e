"""The free-flyer's manoeuvre of Example 2 (trajectory kind ``capture``): the base approaches and
reorients while an object drifts towards it; the arms hold their configuration until the object is
in their workspace, then reach for it and track it. All paths are quintic (zero velocity and
acceleration at their ends), so the reference is twice continuously differentiable.

The task vector is the 14-task of Example 2, in this order (``mtjsim/scenarios/example2.toml``'s
``controller.task``): base position (3, world, m), base attitude (3, rotation vector, world, rad),
end effector 1's position (3), end effector 2's position (3), one orientation angle per arm (2, rad).
Everything is planned from the task vector at the plant's initial state, x0 (``start``):

- base position p(t) = p0 + s(t/T_move) Δp (``base_move``, ``base_move_time``);
- base attitude R(t) = Rot(a, s(t/T_turn) θ) R0: a turn by θ (``base_turn_angle``) about a fixed world
  axis a (``base_turn_axis``); ω = ṡθa, ω̇ = s̈θa (world frame);
- the object's centre o(t) = o0 + v t (``object_start``, ``object_velocity``: a free-floating object
  drifts at constant velocity); end effector i grasps it at g_i(t) = o(t) + d_i (``grasp_offsets``);
- joint-space hold: until the switch, end effector i's reference is where it is with the arm's joints
  at their initial values and the base on its planned path, h_i(t) = p(t) + R(t) r_i with r_i =
  R0ᵀ(x0_i − p0); the orientation angles keep their initial values throughout;
- the switch: the object enters the workspace at t_s, the first time every grasp point is within
  ``capture_radius`` of its end effector's hold point (found on the planned paths); from t_s the end
  effectors go from h_i to g_i along σ(τ) = s((t − t_s)/T_reach) (``reach_time``) and then track g_i:
  x_i = h_i + σ (g_i − h_i).

s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] (0 before, 1 after).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.actuation import quat_to_mat as _rotation
from bridge.params import param
from controller.errors import ConfigError
from controller.task import cross3, quat_from_rotvec, quat_mul, rotvec_from_quat
from controller.trajectory import Reference, TrajectoryKind, register

NTASK = 14
BASE_POS, BASE_ATT, EE1, EE2, ANGLES = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 14)
SWITCH_SEARCH_S = 1000.0  # the object is looked for on the planned paths up to this time
SWITCH_SCAN_S = 0.01


def quintic(t: float, duration: float) -> tuple[float, float, float]:
    """s, ṡ, s̈ of the quintic 10τ³ − 15τ⁴ + 6τ⁵, τ = t / duration clipped to [0, 1]."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return 1.0, 0.0, 0.0
    tau = t / duration
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    sd = 30.0 * tau * tau * (1.0 - tau) ** 2 / duration
    sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration**2
    return s, sd, sdd


@dataclass(frozen=True)
class CaptureOptions:
    base_move: list = param([1.5, 0.4, -0.2], "floats", unit="m", doc="capture: the base's displacement (world)")
    base_move_time: float = param(40.0, "float", low=0.0, low_open=True, unit="s",
                                  doc="capture: duration of the base's approach")
    base_turn_axis: list = param([0.1, -0.2, 1.0], "floats", doc="capture: the world axis the base turns about")
    base_turn_angle: float = param(0.5236, "float", unit="rad", doc="capture: how far the base turns")
    base_turn_time: float = param(40.0, "float", low=0.0, low_open=True, unit="s",
                                  doc="capture: duration of the base's reorientation")
    object_start: list = param([4.423, 2.035, 0.227], "floats", unit="m",
                               doc="capture: the object's centre at t = 0 (world)")
    object_velocity: list = param([-0.0173, -0.0097, -0.0022], "floats", unit="m/s",
                                  doc="capture: the object's drift velocity (world)")
    grasp_offsets: list = param([-0.172, 0.305, 0.008, 0.172, -0.305, -0.008], "floats", unit="m",
                                doc="capture: the grasp points of end effectors 1 and 2 from the object's centre "
                                    "(world; 6 values)")
    capture_radius: float = param(0.31, "float", low=0.0, low_open=True, unit="m",
                                  doc="capture: the object is in the workspace when each grasp point is this close "
                                      "to its end effector's hold point")
    reach_time: float = param(10.0, "float", low=0.0, low_open=True, unit="s",
                              doc="capture: duration of the end effectors' move from hold to the grasp points")


class Capture:
    """The manoeuvre, planned from x0 (see the module)."""

    dim = NTASK

    def __init__(self, o: CaptureOptions, start: np.ndarray):
        def vec(name: str, n: int) -> np.ndarray:
            v = np.asarray(getattr(o, name), dtype=float)
            if v.shape != (n,):
                raise ConfigError(f"trajectory.{name}", f"needs {n} values, got {v.size}")
            return v

        self.options = o
        self.x0 = np.array(start, dtype=float)
        self.p0 = self.x0[BASE_POS]
        self.q0 = quat_from_rotvec(self.x0[BASE_ATT])
        self.move, self.t_move = vec("base_move", 3), o.base_move_time
        axis = vec("base_turn_axis", 3)
        if np.linalg.norm(axis) == 0:
            raise ConfigError("trajectory.base_turn_axis", "must not be zero")
        self.axis, self.angle, self.t_turn = axis / np.linalg.norm(axis), o.base_turn_angle, o.base_turn_time
        self.o0, self.v = vec("object_start", 3), vec("object_velocity", 3)
        grasp = vec("grasp_offsets", 6)
        self.grasp = (grasp[:3], grasp[3:])
        r0 = _rotation(self.q0)
        self.r = tuple(r0.T @ (self.x0[s] - self.p0) for s in (EE1, EE2))  # hold offsets, base frame
        self.radius, self.t_reach = o.capture_radius, o.reach_time
        self.t_switch = self._find_switch()

    # -- the planned paths -----------------------------------------------------------------------------

    def base(self, t: float) -> tuple[np.ndarray, ...]:
        """p, ṗ, p̈, the attitude quaternion, ω, ω̇ (world) at t."""
        s, sd, sdd = quintic(t, self.t_move)
        a, ad, add = quintic(t, self.t_turn)
        turn = quat_from_rotvec(a * self.angle * self.axis)
        return (self.p0 + s * self.move, sd * self.move, sdd * self.move, quat_mul(turn, self.q0),
                ad * self.angle * self.axis, add * self.angle * self.axis)

    def hold(self, t: float, base=None) -> list[tuple[np.ndarray, ...]]:
        """h_i, ḣ_i, ḧ_i: the end effectors with the arms' joints held and the base on its path."""
        p, pd, pdd, quat, w, wd = base or self.base(t)
        rot = _rotation(quat)
        out: list[tuple[np.ndarray, ...]] = []
        for r in self.r:
            u = rot @ r
            wu = cross3(w, u)
            out.append((p + u, pd + wu, pdd + cross3(wd, u) + cross3(w, wu)))
        return out

    def grasp_points(self, t: float) -> list[np.ndarray]:
        centre = self.o0 + self.v * t
        return [centre + d for d in self.grasp]

    def _gap(self, t: float) -> float:
        return max(float(np.linalg.norm(g - h[0])) for g, h in zip(self.grasp_points(t), self.hold(t), strict=True))

    def _gaps(self, ts: np.ndarray) -> np.ndarray:
        """The gap at many times at once (the same paths as :meth:`hold`, vectorised)."""
        tau = np.clip(ts / self.t_move, 0.0, 1.0)
        p = self.p0 + (tau**3 * (10 - 15 * tau + 6 * tau * tau))[:, None] * self.move
        tau = np.clip(ts / self.t_turn, 0.0, 1.0)
        phi = (tau**3 * (10 - 15 * tau + 6 * tau * tau)) * self.angle
        k = np.array([[0, -self.axis[2], self.axis[1]], [self.axis[2], 0, -self.axis[0]],
                      [-self.axis[1], self.axis[0], 0]])
        turn = (np.eye(3) + np.sin(phi)[:, None, None] * k + (1 - np.cos(phi))[:, None, None] * (k @ k))
        rot = turn @ _rotation(self.q0)
        centre = self.o0 + ts[:, None] * self.v
        gaps = [np.linalg.norm(centre + d - (p + rot @ r), axis=1) for d, r in zip(self.grasp, self.r, strict=True)]
        return np.maximum(*gaps)

    def _find_switch(self) -> float:
        """The first time every grasp point is within the capture radius of its hold point (inf: never):
        scanned every SWITCH_SCAN_S on the planned paths, then bisected."""
        ts = np.arange(round(SWITCH_SEARCH_S / SWITCH_SCAN_S) + 1) * SWITCH_SCAN_S
        inside = np.nonzero(self._gaps(ts) <= self.radius)[0]
        if inside.size == 0:
            return math.inf
        if inside[0] == 0:
            return 0.0
        lo, hi = ts[inside[0] - 1], ts[inside[0]]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self._gap(mid) <= self.radius else (mid, hi)
        return float(hi)

    def sample(self, t: float) -> Reference:
        x, xd, xdd = np.empty(NTASK), np.zeros(NTASK), np.zeros(NTASK)
        b = self.base(t)
        p, pd, pdd, quat, w, wd = b
        x[BASE_POS], xd[BASE_POS], xdd[BASE_POS] = p, pd, pdd
        x[BASE_ATT], xd[BASE_ATT], xdd[BASE_ATT] = rotvec_from_quat(quat), w, wd
        sig, sigd, sigdd = quintic(t - self.t_switch, self.t_reach) if math.isfinite(self.t_switch) else (0, 0, 0)
        for rows, (h, hd, hdd), g in zip((EE1, EE2), self.hold(t, b), self.grasp_points(t), strict=True):
            if sig == 0.0 and sigd == 0.0:
                x[rows], xd[rows], xdd[rows] = h, hd, hdd
                continue
            gap, gapd, gapdd = g - h, self.v - hd, -hdd
            x[rows] = h + sig * gap
            xd[rows] = hd + sig * gapd + sigd * gap
            xdd[rows] = hdd + sig * gapdd + 2.0 * sigd * gapd + sigdd * gap
        x[ANGLES] = self.x0[ANGLES]
        return Reference(x, xd, xdd)


def _capture(o: CaptureOptions, ntask: int | None, start: np.ndarray) -> Capture:
    if ntask not in (None, NTASK) or start.shape != (NTASK,):
        raise ConfigError("trajectory.kind", f"capture plans Example 2's 14-task (base position, attitude, two end "
                                             f"effectors, two angles: see controller/capture.py), got "
                                             f"{ntask if ntask is not None else start.size} task axes")
    return Capture(o, start)


register(TrajectoryKind("capture", CaptureOptions, _capture,
                        "Example 2: the base approaches and turns, the arms hold, then reach for a drifting object",
                        needs_start=True))
