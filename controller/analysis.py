"""Linearised, sampled error dynamics of TJ, MTJ and CT with python-control.

The model (all in task space, about an operating point at rest):

- plant: ÿ = M⁻¹ F with y the task-position deviation, F the task-space force and M⁻¹ = J H⁻¹ Jᵀ
  (the arm linearised at q0, q̇ = 0: the Coriolis terms are quadratic in q̇ and vanish to first
  order). Discretised with a zero-order hold at dt by ``control.sample_system`` (exact for this LTI
  plant: the command computed at t_n is held over [t_n, t_n + dt)).
- law, written directly as a discrete LTI controller of the measured state (e = r − y, ė = −ẏ):
  TJ F = Kp e + Kd ė; MTJ F_n = Kp e_n + Kd ė_n + k F_{n−1} (memory state F_{n−1}; the regulating
  factor of eq. 15b linearised at e = 0 is its value there, k = 1, as δk multiplies F = 0; with
  ``accel_term`` a second memory state ė_{n−1} for eq. 12a); CT F = M̂ (Kp e + Kd ė) with the model's
  M̂ (Ĉ and J̇q̇ vanish at rest).
- optionally one tick of transport delay (the real-time CAN path with ``rt_wait = 0``), or any input delay τ
  (``tau``, seconds: the command computed at t_n acts from t_n + τ, the one before held until then — the time its
  frames take on the bus, :mod:`bridge.wiretime`). With τ = d·dt + f (0 ≤ f < dt) the plant is
  x_{n+1} = Φ x_n + Γ₁ u_{n−d−1} + Γ₀ u_{n−d}, Γ₀ = ∫₀^{dt−f} e^{As} ds B, Γ₁ = e^{A(dt−f)} ∫₀^{f} e^{As} ds B
  (the ZOH discretisation with the input switching at f within the period), the commands u_{n−1} … in memory
  states; τ = 0 is the plain ZOH plant and τ = dt the one-tick delay, exactly.

Built analytically rather than by ``nlsys(...).linearize``: at rest the linearisation is exactly
H(q0)⁻¹, which the controller's model gives, and the laws are already linear maps of the samples,
so there is nothing left to linearise numerically; python-control does the sampling and the analysis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np
import scipy.linalg

from controller.law import LinearForm


@dataclass
class LoopModel:
    """The sampled closed loop: state [y, ẏ, law memory, delay], inputs r (reference) and n (sensor
    noise on y then ẏ), outputs e (task error) and F (task force, as applied)."""

    closed: control.StateSpace
    n_task: int
    dt: float
    law: LinearForm
    loops: list = field(default_factory=list)  # loop-at-a-time open loops L_j


def plant_zoh(minv: np.ndarray, dt: float) -> control.StateSpace:
    n = minv.shape[0]
    a = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]])
    b = np.vstack([np.zeros((n, n)), minv])
    return control.sample_system(control.ss(a, b, np.eye(2 * n), np.zeros((2 * n, n))), dt, method="zoh")


def controller_matrices(law: LinearForm, n: int, dt: float) -> tuple[np.ndarray, ...]:
    """(Ac, Bc, Cc, Dc) of the law as ξ⁺ = Ac ξ + Bc w, F = Cc ξ + Dc w, with w = [e, ė] (2n): the
    law's own linear form (each law module defines it)."""
    return law.matrices(n, dt)


def delay_seconds(dt: float, delay: bool = False, tau: float | None = None) -> float:
    """The input delay a caller asks for: `tau` seconds if given, else one tick (`delay`) or none."""
    if tau is None:
        return dt if delay else 0.0
    if not (np.isfinite(tau) and tau >= 0):
        raise ValueError(f"an input delay must be a finite number of seconds ≥ 0, not {tau!r}")
    return float(tau)


def delay_split(dt: float, tau: float) -> tuple[int, float]:
    """τ = d·dt + f with 0 ≤ f < dt (f within 1e-9 of dt counts as a whole tick: float noise, not a delay)."""
    d = int(np.floor(tau / dt + 1e-9))
    f = tau - d * dt
    return d, (0.0 if abs(f) <= 1e-9 * dt else f)


def _zoh_gain(a: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{At}, ∫₀^t e^{As} ds B): one matrix exponential of the augmented [[A, B], [0, 0]]·t."""
    n, m = b.shape
    e = scipy.linalg.expm(np.block([[a, b], [np.zeros((m, n + m))]]) * t)
    return e[:n, :n], e[:n, n:]


def _plant(minv: np.ndarray, dt: float, tau: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ap, Bp, Cp): the sampled plant with an input delay of `tau` seconds (module docstring), its state
    [x, u_{n−1}, …, u_{n−k}] (k = d, or d + 1 where the delay has a fraction f of a tick); Cp gives [y, ẏ]."""
    n = minv.shape[0]
    d, f = delay_split(dt, tau)
    p = plant_zoh(minv, dt)
    if d == 0 and f == 0.0:
        return p.A, p.B, np.eye(2 * n)
    phi, gamma_late, gamma_old = p.A, p.B, np.zeros_like(p.B)  # a whole number of ticks: python-control's ZOH
    if f > 0:
        ac = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]])
        bc = np.vstack([np.zeros((n, n)), minv])
        e_late, gamma_late = _zoh_gain(ac, bc, dt - f)  # the newer command, over the period's last dt − f
        gamma_old = e_late @ _zoh_gain(ac, bc, f)[1]  # the older one over [0, f), carried to the period's end
    k = d + (1 if f > 0 else 0)  # memory blocks m_j = u_{n−j}, j = 1 … k
    n2 = 2 * n
    a = np.zeros((n2 + k * n, n2 + k * n))
    b = np.zeros((n2 + k * n, n))
    a[:n2, :n2] = phi
    # x⁺ = Φ x + Γ₀ u_{n−d} + Γ₁ u_{n−d−1}: u_n is the input itself (d = 0), else memory block d
    if d == 0:
        b[:n2] = gamma_late
    else:
        a[:n2, n2 + (d - 1) * n:n2 + d * n] = gamma_late
    if f > 0:
        a[:n2, n2 + d * n:n2 + (d + 1) * n] = gamma_old
    b[n2:n2 + n] = np.eye(n)  # m_1⁺ = u_n
    for j in range(1, k):  # m_{j+1}⁺ = m_j
        a[n2 + j * n:n2 + (j + 1) * n, n2 + (j - 1) * n:n2 + j * n] = np.eye(n)
    return a, b, np.hstack([np.eye(n2), np.zeros((n2, k * n))])


def _loop(minv: np.ndarray, law: LinearForm, dt: float, tau: float, broken: int | None, plant=None):
    """The loop's matrices. Plant x⁺ = Ap x + Bp u; law ξ⁺ = Ac ξ + Bc w, F = Cc ξ + Dc w with
    w = [e, ė] = R r − Cp x − noise. Closed: u = F. Broken at channel j: u = S F + e_j v.
    `plant`: (Ap, Bp, Cp) already sampled (:func:`_plant`), to reuse over many laws."""
    n = minv.shape[0]
    ap, bp, cp = plant if plant is not None else _plant(minv, dt, tau)
    ac, bc, cc, dc = controller_matrices(law, n, dt)
    npl, nc = ap.shape[0], ac.shape[0]
    rr = np.vstack([np.eye(n), np.zeros((n, n))])
    # F = Cc ξ + Dc (R r − Cp x − n): its coefficients on the loop state [x, ξ] and on [r, n]
    f_state = np.hstack([-dc @ cp, cc])
    f_in = np.hstack([dc @ rr, -dc])
    w_state = np.hstack([-cp, np.zeros((2 * n, nc))])
    w_in = np.hstack([rr, -np.eye(2 * n)])
    sel = np.eye(n) if broken is None else np.eye(n) - np.outer(np.eye(n)[broken], np.eye(n)[broken])
    a = np.vstack([np.hstack([ap, np.zeros((npl, nc))]) + bp @ sel @ f_state,
                   np.hstack([np.zeros((nc, npl)), ac]) + bc @ w_state])
    b = np.vstack([bp @ sel @ f_in, bc @ w_in])
    return a, b, f_state, f_in, bp, npl, nc


def closed_loop(minv: np.ndarray, law: LinearForm, dt: float, delay: bool = False,
                tau: float | None = None) -> LoopModel:
    """The closed loop, with one tick of input delay (`delay`) or `tau` seconds of it (module docstring)."""
    n = minv.shape[0]
    tau = delay_seconds(dt, delay, tau)
    a, b, f_state, f_in, _bp, _npl, _nc = _loop(minv, law, dt, tau, None)
    size = a.shape[0]
    # outputs: e = r − y (true position), and the force the plant gets by the period's end (u_{n−d})
    c_e = np.zeros((n, size))
    c_e[:, :n] = -np.eye(n)
    d_e = np.hstack([np.eye(n), np.zeros((n, 2 * n))])
    d, _ = delay_split(dt, tau)
    if d:
        c_f = np.zeros((n, size))
        c_f[:, 2 * n + (d - 1) * n:2 * n + d * n] = np.eye(n)
        d_f = np.zeros((n, 3 * n))
    else:
        c_f, d_f = f_state, f_in
    closed = control.ss(a, b, np.vstack([c_e, c_f]), np.vstack([d_e, d_f]), dt)
    model = LoopModel(closed, n, dt, law)
    model.loops = [open_loop(minv, law, dt, j=j, tau=tau) for j in range(n)]
    return model


def open_loop(minv: np.ndarray, law: LinearForm, dt: float, delay: bool = False, j: int = 0,
              tau: float | None = None) -> control.StateSpace:
    """L_j: the loop broken at force channel j, the others closed, in the negative-feedback sign
    convention of python-control's margins (closing it means v = computed F_j)."""
    n = minv.shape[0]
    a, _, f_state, _, bp, _npl, nc = _loop(minv, law, dt, delay_seconds(dt, delay, tau), j)
    ej = np.eye(n)[j]
    b = np.concatenate([bp @ ej, np.zeros(nc)])[:, None]
    c = (ej @ f_state)[None, :]
    return control.ss(a, b, -c, np.zeros((1, 1)), dt)


@dataclass
class PoleFigures:
    z: complex
    s: complex
    damping: float
    wn: float


def pole_figures(poles: np.ndarray, dt: float) -> list[PoleFigures]:
    out = []
    for z in sorted(poles, key=lambda p: -abs(p)):
        s = complex(np.log(complex(z)) / dt) if abs(z) > 0 else complex(-np.inf)
        wn = abs(s) if np.isfinite(s.real) else np.inf
        zeta = -s.real / wn if wn and np.isfinite(wn) else 1.0
        out.append(PoleFigures(complex(z), s, float(zeta), float(wn)))
    return out


def spectral_radius(model: LoopModel) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(model.closed.A)))) if model.closed.A.size else 0.0


def settling_time(model: LoopModel, fraction: float = 0.02) -> float:
    """Time for the slowest mode to fall to `fraction` (inf if not stable)."""
    rho = spectral_radius(model)
    if rho >= 1.0:
        return float("inf")
    return float(np.log(fraction) / np.log(rho) * model.dt) if rho > 0 else model.dt


DC_RAD_S = 1e-2  # phase crossovers below this are the double integrator's −180° at DC, not a margin


def margins(model: LoopModel) -> list[dict]:
    """Margins of each loop-at-a-time open loop (python-control ``stability_margins``, all crossovers):
    the upper gain margin (how much more loop gain until instability), the lower one if any (how much
    less), the smallest phase margin, the stability margin (distance of L to −1)."""
    out = []
    for j, loop in enumerate(model.loops):
        gms, pms, sms, wpcs, wgcs, _ = control.stability_margins(loop, returnall=True)
        pairs = [(float(g), float(w)) for g, w in zip(np.atleast_1d(gms), np.atleast_1d(wpcs), strict=True)
                 if np.isfinite(g) and w > DC_RAD_S]
        upper = min(((g, w) for g, w in pairs if g > 1), default=(None, None))
        lower = max(((g, w) for g, w in pairs if g < 1), default=(None, None))
        pm = [(float(p), float(w)) for p, w in zip(np.atleast_1d(pms), np.atleast_1d(wgcs), strict=True)
              if np.isfinite(p)]
        worst_pm = min(pm, default=(None, None))
        sm = min((float(x) for x in np.atleast_1d(sms) if np.isfinite(x)), default=None)
        out.append({"axis": j + 1,
                    "gain_margin": upper[0], "gain_margin_db": None if upper[0] is None else 20 * np.log10(upper[0]),
                    "phase_crossover_rad_s": upper[1],
                    "lower_gain_margin": lower[0], "phase_margin_deg": worst_pm[0],
                    "gain_crossover_rad_s": worst_pm[1], "stability_margin": sm})
    return out


def noise_gains(model: LoopModel, cov_y: np.ndarray, cov_yd: np.ndarray, jt: np.ndarray) -> dict:
    """Stationary RMS of the task error, the task force and the joint torques (τ = Jᵀ F) under white
    sensor noise, independent from tick to tick, of covariance cov_y on y and cov_yd on ẏ (discrete
    Lyapunov equation, ``control.dlyap``). Only for a stable loop."""
    n = model.n_task
    if spectral_radius(model) >= 1.0:
        return {"stable": False}
    sys = model.closed
    bn = sys.B[:, n:]
    dn = sys.D[:, n:]
    w = np.block([[cov_y, np.zeros((n, n))], [np.zeros((n, n)), cov_yd]])
    x = control.dlyap(sys.A, bn @ w @ bn.T)
    cov = sys.C @ x @ sys.C.T + dn @ w @ dn.T
    cov_e, cov_f = cov[:n, :n], cov[n:, n:]
    cov_tau = jt @ cov_f @ jt.T
    return {"stable": True, "error_rms_m": np.sqrt(np.diag(cov_e)).tolist(),
            "force_rms": np.sqrt(np.diag(cov_f)).tolist(), "torque_rms": np.sqrt(np.diag(cov_tau)).tolist()}


def k_boundary(minv: np.ndarray, law: LinearForm, dt: float, delay: bool = False, tau: float | None = None) -> float:
    """The largest constant regulating factor k in [0, 2] for which the sampled loop of a law with one
    (MTJ) is stable (bisection)."""
    if law.k is None:
        raise ValueError(f"{law.name} has no regulating factor")

    def stable(k: float) -> bool:
        return spectral_radius(closed_loop(minv, law.replace(k=k), dt, delay, tau)) < 1

    if not stable(0.0):
        return float("nan")
    lo, hi = 0.0, 2.0
    if stable(hi):
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def equivalent_continuous_gains(kp: np.ndarray, kd: np.ndarray, dt: float) -> dict:
    """MTJ with k = 1 in classical terms: F_n = Σ_{m≤n} (Kp e_m + Kd ė_m) ≈ (Kd/dt + Kp/2) e +
    (Kp/dt) ∫e dt + (Kd/2) ė (a sum with the right end point: trapezoid plus half the last sample)."""
    return {"proportional": (kd / dt + kp / 2).tolist(), "integral": (kp / dt).tolist(),
            "derivative": (kd / 2).tolist()}


_PLANTS: dict = {}


def _plant_cached(minv: np.ndarray, dt: float, tau: float):
    key = (minv.tobytes(), minv.shape, float(dt), float(tau))
    if key not in _PLANTS:
        if len(_PLANTS) > 256:
            _PLANTS.clear()
        _PLANTS[key] = _plant(minv, dt, tau)
    return _PLANTS[key]


def loop_spectral_radius(minv: np.ndarray, law: LinearForm, dt: float, delay: bool = False,
                         tau: float | None = None) -> float:
    """ρ of the sampled closed loop from its state matrix alone (no python-control system, no open
    loops, the sampled plant reused: much faster than ``spectral_radius(closed_loop(...))``, for maps
    and sweeps)."""
    tau = delay_seconds(dt, delay, tau)
    a = _loop(minv, law, dt, tau, None, _plant_cached(np.asarray(minv, dtype=float), dt, tau))[0]
    return float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0


@dataclass
class DominantMode:
    """The sampled loop's slowest-decaying (or fastest-growing) eigenvalue z: |z| (the spectral radius), its
    continuous equivalent s = ln z / dt (rate s.real in 1/s, frequency |s.imag| / 2π in Hz) and the task axis
    that carries most of it (the largest |y| + dt·|ẏ| component of its eigenvector)."""

    z: complex
    radius: float
    rate_per_s: float
    frequency_hz: float
    axis: int

    def as_dict(self) -> dict:
        return {"radius": self.radius, "z": [self.z.real, self.z.imag], "rate_per_s": self.rate_per_s,
                "frequency_hz": self.frequency_hz, "axis": self.axis}


def dominant_mode(minv: np.ndarray, law: LinearForm, dt: float, tau: float | None = None) -> DominantMode:
    """The dominant mode of the sampled closed loop (:class:`DominantMode`), from its state matrix (as
    :func:`loop_spectral_radius`: no python-control system)."""
    tau = delay_seconds(dt, False, tau)
    n = minv.shape[0]
    a = _loop(minv, law, dt, tau, None, _plant_cached(np.asarray(minv, dtype=float), dt, tau))[0]
    values, vectors = np.linalg.eig(a)
    i = int(np.argmax(np.abs(values)))
    z, v = complex(values[i]), vectors[:, i]
    s = complex(np.log(z) / dt) if abs(z) > 0 else complex(-np.inf)
    weight = np.abs(v[:n]) + dt * np.abs(v[n:2 * n])
    return DominantMode(z, float(abs(z)), float(s.real), float(abs(s.imag) / (2 * np.pi)), int(np.argmax(weight)))


def k_boundary_fast(minv: np.ndarray, law: LinearForm, dt: float, delay: bool = False, steps: int = 40,
                    tau: float | None = None) -> float:
    """:func:`k_boundary` through :func:`loop_spectral_radius` (`steps` bisections: 2·2⁻⁴⁰ resolution)."""
    def stable(k: float) -> bool:
        return loop_spectral_radius(minv, law.replace(k=k), dt, delay, tau) < 1

    if not stable(0.0):
        return float("nan")
    lo, hi = 0.0, 2.0
    if stable(hi):
        return hi
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo
