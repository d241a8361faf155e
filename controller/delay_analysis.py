"""The linear analysis of MTJ's continuous reading: the loop with the memory delayed by Δt.

About an operating point at rest (as :mod:`controller.analysis`): task-space plant M ÿ = F with
M = (J H⁻¹ Jᵀ)⁻¹, and the law evaluated continuously with its memory F(t − Δt) (eq. 16 read as a
continuous-time law):

    F(t) = −Kp y − Kd ẏ + K F(t − Δt)   ⇒   P(s) Y = 0,   P(s) = (I − K e^{−sΔt}) M s² + Kd s + Kp

(K = diag(k_i), the regulating factor at e = 0). The characteristic equation det P(s) = 0 is
transcendental (a neutral delay equation: the delay acts on the highest derivative, through M s²), with
infinitely many roots. On a point mass it is m s² (1 − k e^{−sΔt}) + Kd s + Kp = 0. Its roots:

- a slow root near −Kp/Kd per axis (eq. 17's error dynamics Kd ė + Kp e ≈ 0) and a damped pair near
  ±j√(Kd/(m Δt)) (the PD force summed over one delay acts as a stiffness Kd/Δt);
- a chain near s = (ln k + j 2π n)/Δt, n = 1, 2, … (where k e^{−sΔt} = 1), shifted left by the damping:
  for k = 1 its real parts approach 0 from the left as n grows (Re s ≈ −(Kd/(mω))²/(2Δt) at ω = 2πn/Δt),
  so the loop is asymptotically stable without any margin: every mode decays, ever more slowly.

:func:`rightmost_roots` finds them by a direct search (Newton's method from seeds on the chain and over
the low-frequency region, on det P(s) with the derivative from Jacobi's formula); :func:`pade_poles`
gives the same loop with e^{−sΔt} replaced by a Padé approximant (python-control), whose low-frequency
poles must agree — the check of the search. :func:`substep_loop` is what a simulation (or a controller)
stepping at h with a zero-order hold makes of it: the sampled plant (python-control) and a delay line of
D = Δt/h past forces. Its spectral radius shows the chain tilted into the right half-plane by about
Kd h / (2 m Δt) (:func:`zoh_tilt`, the hold's half-step lag on the damping term): with k = 1 every step
h > 0 is unstable, and figures converge only as h → 0 or with k < 1 (the leak −ln k / Δt).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import control
import numpy as np

from controller import analysis as an

ROOT_TOL = 1e-9  # a root: σ_min(P(s)) ≤ this × the size of P(s)'s terms (DelayedLoop.is_root)


def _as_matrix(m) -> np.ndarray:
    return np.atleast_2d(np.asarray(m, dtype=float))


def _axes(value, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()


@dataclass(frozen=True)
class DelayedLoop:
    """The delayed loop: task inertia M (n × n), per-axis gains, regulating factor k and delay Δt."""

    m: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    k: np.ndarray
    delay: float

    @classmethod
    def of(cls, m, kp, kd, k, delay: float) -> DelayedLoop:
        mm = _as_matrix(m)
        n = mm.shape[0]
        if delay <= 0:
            raise ValueError(f"the memory delay must be > 0, got {delay}")
        return cls(mm, _axes(kp, n), _axes(kd, n), _axes(k, n), float(delay))

    @property
    def n(self) -> int:
        return self.m.shape[0]

    def matrix(self, s: complex) -> tuple[np.ndarray, np.ndarray]:
        """(P(s), P'(s))."""
        z = np.exp(-s * self.delay)
        lead = np.eye(self.n) - np.diag(self.k) * z
        p = lead @ self.m * s * s + np.diag(self.kd) * s + np.diag(self.kp)
        dp = lead @ self.m * 2 * s + np.diag(self.k) * (self.delay * z) @ self.m * s * s + np.diag(self.kd)
        return p, dp

    def characteristic(self, s: complex) -> complex:
        """det P(s)."""
        return complex(np.linalg.det(self.matrix(s)[0]))

    def is_root(self, s: complex, tol: float = ROOT_TOL) -> bool:
        """Whether P(s) is singular to within `tol`: its smallest singular value at most `tol` times the size of its
        terms (:meth:`term_scale`). (det P against the size of its terms to the n-th power is no test with many axes:
        det P of 14 axes whose masses span three decades is 1e-20 of that where P(s) is far from singular.)"""
        sv = np.linalg.svd(self.matrix(s)[0], compute_uv=False)
        return bool(sv[-1] <= tol * self.term_scale(s))

    def term_scale(self, s: complex) -> float:
        """The size of P(s)'s terms: |M s²|(1 + |k|) + |Kd s| + |Kp| (largest of each)."""
        m = np.max(np.abs(np.linalg.eigvals(self.m)))
        return float(m * abs(s) ** 2 * (1 + np.max(np.abs(self.k))) + np.max(self.kd) * abs(s) + np.max(self.kp))


def characteristic(m, kp, kd, k, delay: float) -> Callable[[complex], complex]:
    """s ↦ det((I − K e^{−sΔt}) M s² + Kd s + Kp); on a point mass m s² (1 − k e^{−sΔt}) + Kd s + Kp."""
    return DelayedLoop.of(m, kp, kd, k, delay).characteristic


def _newton(loop: DelayedLoop, s: complex, iterations: int = 80) -> complex | None:
    for _ in range(iterations):
        p, dp = loop.matrix(s)
        try:
            step = 1.0 / np.trace(np.linalg.solve(p, dp))  # det P / (det P)' by Jacobi's formula
        except np.linalg.LinAlgError:
            return s  # P(s) singular: s is a root
        if not np.isfinite(step):
            return None
        s = s - step
        if abs(step) <= 1e-13 * max(1.0, abs(s)):
            break
    if not np.isfinite(s) or not loop.is_root(s):
        return None
    return complex(s)


def chain_asymptote(k: float, delay: float) -> float:
    """Re s of the neutral chain as n → ∞: ln|k| / Δt (−∞ for k = 0: no chain, the loop is TJ's)."""
    return float(np.log(abs(k)) / delay) if k else -np.inf


def rightmost_roots(m, kp, kd, k, delay: float, count: int = 8, chain: int | None = None) -> np.ndarray:
    """The roots of the delayed loop's characteristic equation with Im s ≥ 0, rightmost first (`count`
    of them), by Newton's method from seeds: the first `chain` (default count + 4) members of each axis's
    neutral chain (ln k_i + j2πn)/Δt, and a grid over the low-frequency region |Im s| < 2π/Δt."""
    loop = DelayedLoop.of(m, kp, kd, k, delay)
    chain = count + 4 if chain is None else chain
    mass = np.linalg.eigvalsh((loop.m + loop.m.T) / 2)
    left = -2.0 * max(np.max(loop.kd) / np.min(mass), np.sqrt(np.max(loop.kp) / np.min(mass)),
                      *(abs(chain_asymptote(ki, delay)) for ki in loop.k if ki), 10.0)
    seeds = [complex(re, im) for re in np.linspace(left, 20.0, 12)
             for im in np.linspace(0.0, 2 * np.pi / delay, 16)]
    for ki in loop.k:
        if not ki:
            continue
        base = chain_asymptote(ki, delay)
        for n in range(1, chain + 1):
            w = 2 * np.pi * n / delay
            seeds += [complex(base + d, w + o) for d in (0.0, -5.0) for o in (0.0, -0.05 * w)]
    roots: list[complex] = []
    for seed in seeds:
        r = _newton(loop, seed)
        if r is None:
            continue
        r = complex(r.real, abs(r.imag))  # the conjugate is a root as well
        if all(abs(r - x) > 1e-6 * max(1.0, abs(x)) for x in roots):
            roots.append(r)
    roots.sort(key=lambda r: (-r.real, r.imag))
    return np.array(roots[:count])


def pade_poles(m, kp, kd, k, delay: float, order: int) -> np.ndarray:
    """The poles of the same loop with e^{−sΔt} replaced by its (odd) order-`order` Padé approximant
    (``control.pade``): the plant 1/(M s²) with outputs [y, ẏ], the PD force through each axis's memory
    filter 1 / (1 − k_i e^{−sΔt}) ≈ den / (den − k_i num), closed by ``control.feedback``."""
    if order % 2 == 0:
        raise ValueError(f"odd Padé orders only, got {order}: an even one tends to +1 at high frequency and "
                         "makes 1 − k·Padé improper for k = 1")
    loop = DelayedLoop.of(m, kp, kd, k, delay)
    n = loop.n
    num, den = control.pade(delay, order)
    num = np.concatenate([np.zeros(len(den) - len(num)), num])
    filters = [control.tf2ss(control.tf(den, np.polysub(den, ki * num))) for ki in loop.k]
    memory = filters[0] if n == 1 else control.append(*filters)
    gains = control.ss(np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros((n, 0)),
                       np.hstack([np.diag(loop.kp), np.diag(loop.kd)]))
    a = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]])
    b = np.vstack([np.zeros((n, n)), np.linalg.inv(loop.m)])
    plant = control.ss(a, b, np.eye(2 * n), np.zeros((2 * n, n)))
    closed = control.feedback(plant, control.series(gains, memory), sign=-1)
    return np.asarray(closed.poles())


def substep_loop(m, kp, kd, k, delay: float, h: float) -> np.ndarray:
    """The state matrix of the loop stepped at h with a zero-order hold (the plant sampled by
    python-control) and the memory read D = Δt/h steps back: state [y, ẏ, F_{i−1}, …, F_{i−D}],
    F_i = −Kp y_i − Kd ẏ_i + K F_{i−D}. With h = Δt it is the sampled 10 ms loop of controller.analysis."""
    loop = DelayedLoop.of(m, kp, kd, k, delay)
    n = loop.n
    steps = round(delay / h)
    if steps < 1 or abs(steps * h - delay) > 1e-9 * delay:
        raise ValueError(f"the delay {delay} is not a whole number of steps {h}")
    p = an.plant_zoh(np.linalg.inv(loop.m), h)
    size = 2 * n + n * steps
    force = np.zeros((n, size))  # F_i in terms of the state
    force[:, :n], force[:, n:2 * n] = -np.diag(loop.kp), -np.diag(loop.kd)
    force[:, size - n:] += np.diag(loop.k)
    a = np.zeros((size, size))
    a[:2 * n, :2 * n] = p.A
    a[:2 * n] += p.B @ force
    a[2 * n:3 * n] = force
    for j in range(1, steps):  # shift the line: F_{i−j} ← F_{i−j+1}
        a[2 * n + j * n:2 * n + (j + 1) * n, 2 * n + (j - 1) * n:2 * n + j * n] = np.eye(n)
    return a


def growth_rate(a: np.ndarray, h: float) -> tuple[float, float]:
    """(rate, frequency) of the dominant mode of x⁺ = A x: ln|z| / h (> 0 grows) and |arg z| / h."""
    return _dominant(np.linalg.eigvals(a), h)


def _dominant(z: np.ndarray, h: float) -> tuple[float, float]:
    top = z[np.argmax(np.abs(z))]
    return float(np.log(abs(top)) / h), float(abs(np.angle(top)) / h)


def substep_polynomial(m: float, kp: float, kd: float, k: float, delay: float, h: float) -> np.ndarray:
    """The characteristic polynomial of :func:`substep_loop` on a point mass, in z (degree D + 2): from
    the held plant x = (h²/2m)(z+1)/(z−1)² F, ẋ = (h/m)/(z−1) F and F (1 − k z^{−D}) = −Kp x − Kd ẋ,
    (z^D − k)(z − 1)² + (Kp h²/2m)(z + 1) z^D + (Kd h/m)(z − 1) z^D = 0."""
    steps = round(delay / h)
    zd = np.zeros(steps + 1)
    zd[0] = 1.0  # z^D
    lead = np.polysub(zd, [k])
    poly = np.polymul(lead, [1.0, -2.0, 1.0])
    poly = np.polyadd(poly, np.polymul(zd, [kp * h * h / (2 * m), kp * h * h / (2 * m)]))
    return np.polyadd(poly, np.polymul(zd, [kd * h / m, -kd * h / m]))


def substep_roots(m: float, kp: float, kd: float, k: float, delay: float, h: float) -> np.ndarray:
    """The roots of :func:`substep_polynomial`. For a short delay line, ``np.roots``; for a long one (D > 100
    steps) Newton's method on p(z) = z^D A(z) − k B(z), A = (z−1)² + α(z+1) + β(z−1), B = (z−1)²
    (α = Kp h²/2m, β = Kd h/m), from a seed on each of the D chain directions |k|^{1/D} e^{j2πn/D} and
    e^{sh} over the low-frequency region (the slow roots, the pair near √(Kd/(mΔt))): a direct search that
    avoids the eigenvalues of a large companion matrix."""
    steps = round(delay / h)
    if steps <= 100:
        return np.roots(substep_polynomial(m, kp, kd, k, delay, h))
    alpha, beta = kp * h * h / (2 * m), kd * h / m
    radius = abs(k) ** (1.0 / steps) if k else 0.5
    low = np.array([complex(re, im) for re in (-3 * kd / m, -kd / m, -10.0, -kp / kd, 0.0)
                    for im in np.linspace(0.0, 3 * np.sqrt(kd / (m * delay)), 7)])  # the slow roots, the fast pair
    z = np.concatenate([radius * np.exp(2j * np.pi * (np.arange(steps) + 0.5 * (k < 0)) / steps),
                        np.exp(h * low)]).astype(complex)
    for _ in range(100):
        zd = z**steps
        a_ = (z - 1) ** 2 + alpha * (z + 1) + beta * (z - 1)
        da_ = 2 * (z - 1) + alpha + beta
        f = zd * a_ - k * (z - 1) ** 2
        df = steps * zd / z * a_ + zd * da_ - 2 * k * (z - 1)
        step = f / df
        z = z - step
        if np.all(np.abs(step) < 1e-14):
            break
    z = z[np.isfinite(z)]
    z = z[np.abs(z**steps * ((z - 1) ** 2 + alpha * (z + 1) + beta * (z - 1)) - k * (z - 1) ** 2) < 1e-10]
    roots: list[complex] = []
    for r in z:
        if all(abs(r - x) > 1e-9 for x in roots):
            roots.append(complex(r))
    return np.array(roots)


def substep_growth(m, kp: float, kd: float, k: float, delay: float, h: float) -> tuple[float, float]:
    """(rate, frequency) of the stepped loop's dominant mode for a task inertia m (scalar, or a matrix
    with the same gains on every axis: the loop then splits along M's eigenvectors into point masses at
    its eigenvalues) from the roots of :func:`substep_polynomial` (:func:`substep_roots`)."""
    masses = np.linalg.eigvalsh(_as_matrix(m))
    return max(_dominant(substep_roots(mi, kp, kd, k, delay, h), h) for mi in masses)


def zoh_tilt(m: float, kd: float, h: float, delay: float) -> float:
    """The growth rate a zero-order hold of step h adds to the neutral chain of the k = 1 loop on a mass m:
    Kd h / (2 m Δt) (the hold delays the damping force by h/2 on average; at the chain's frequencies that
    lag turns part of Kd ẏ into a destabilising term)."""
    return kd * h / (2 * m * delay)


def max_stable_substep(m: float, kd: float, k: float, delay: float) -> float:
    """The largest step h for which the hold's tilt is below the leak of a constant k < 1:
    Kd h / (2 m Δt) < −ln k / Δt ⇒ h < 2 m ln(1/k) / Kd (0 for k = 1: no step is stable)."""
    return 2 * m * np.log(1 / k) / kd if k < 1 else 0.0
