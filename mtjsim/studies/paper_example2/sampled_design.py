"""A free-flyer controller that works on a real 10 ms rig: the Example 2 counterpart of
:mod:`mtjsim.studies.paper_example1.sampled_design`, its gains derived from the sampled linear analysis.

At Table III's gains every law is unstable sampled at 10 ms (spectral radii TJ 10.35, MTJ 4.145, MB 2.15):
TJ's and MTJ's loops through the wrist's small orientation inertia (task-space M⁻¹ ≈ 4.2 on the two arm
angles, 0.76 on each end effector's z) have dt·Kd·λ far above 2, and MB's decoupled ë = u has Kd·dt = 3.
The design, per task block of ``example2.toml`` (base position, base attitude, each end effector's
position, the two arm angles), linearised at the manoeuvre's start (:func:`design`) and checked along it
(:func:`check_along`, :mod:`.along`):

- **TJ / MTJ gains**: Table III's where the sampled loop is stable with them; where not, Kd lowered until
  dt·Kd·λ_max = :data:`KD_DT_LAMBDA` (λ_max the block's largest task-space inverse inertia), Kp following
  at Table III's ratio Kp/Kd (so eq. (17)'s slow pole stays at −Kp/Kd = −0.5 s⁻¹, and MTJ's k boundary at
  k_b ≈ e^{−dt·Kp/Kd}).
- **MTJ memory**: a constant k below its boundary (``k_mode = "one"``, ``k_scale = k``, a leaky memory:
  at low frequency the PD force times 1/(1 − k)), k = 1 − :data:`K_MARGIN`·(1 − k_b). Eq. (12a)'s
  acceleration term does not work on this plant: it adds (ė_n − ė_{n−1})/Δt with unit weight, a derivative
  gain 1/Δt on every axis, which through the wrist's λ ≈ 4.2 is dt·λ/Δt ≈ 4.2 > 2 whatever Kp, Kd and k —
  :func:`accel_radius` gives its spectral radius (> 4 at every k).
- **MB** (computed torque, the model 5 % off): Kd·dt = :data:`MB_KD_DT` < 2 on every axis, Kp for a
  damping ratio :data:`MB_ZETA` of the decoupled loop ë + Kd ė + Kp e = 0.
- **TJ at MTJ's stiffness** (the comparison at comparable peaks): TJ with MTJ's low-frequency stiffness,
  Kp/(1 − k) per block, and the design's Kd (Table III's where that is stable, else the sampled cap
  :data:`KD_DT_LAMBDA`/(dt·λ_max): the smaller of the two); its measured peaks are reported beside MTJ's (not
  tuned to equal them: at or below them in the runs measured).

``mtjsim/scenarios/example2-10ms.toml`` holds :func:`design`'s MTJ gains (a test checks they agree);
:func:`sets` gives each law's ``--set`` lines on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller import analysis as an
from controller.task import parse
from mtjsim import scenarios
from mtjsim.engine.plan import load_scenario, plant_spec
from mtjsim.studies.analyze import linear_law, linearise, operating_point

BASE = scenarios.path("example2")  # Table III's gains, the manoeuvre, the limits
SCENARIO = scenarios.HERE / "example2-10ms.toml"  # the design's MTJ, shipped
DT = 0.01  # the paper's (and the rig's) 10 ms
KD_DT_LAMBDA = 0.5  # dt·Kd·λ_max per block: a sampled PD loop on 1/λ is unstable from 2; a quarter of that
K_MARGIN = 2.0  # MTJ's constant k: its distance from 1 this many times the boundary's (1 − k = 2 (1 − k_b))
MB_KD_DT = 0.5  # MB's Kd·dt (its decoupled loop is unstable from 2); also keeps M̂·Kd × the 1e-4 m/s
#                 velocity resolution (0.6 N on the thrusters) well inside their 2 N
MB_ZETA = 1.0  # MB: critically damped ë + Kd ė + Kp e = 0
DIGITS = 4  # significant digits of a derived gain (what the toml holds)


def _round(v: np.ndarray | float) -> np.ndarray:
    a = np.atleast_1d(np.asarray(v, dtype=float))
    return np.array([float(f"{x:.{DIGITS}g}") for x in a])


def blocks(s) -> list[tuple[str, slice]]:
    """(name, task axes) of each task block of the scenario's ``controller.task``."""
    out, i = [], 0
    for block in parse(s.controller.task):
        out.append((block.text, slice(i, i + block.dim)))
        i += block.dim
    return out


@dataclass(frozen=True)
class Design:
    kp: np.ndarray  # TJ/MTJ per task axis
    kd: np.ndarray
    k: float  # MTJ's constant regulating factor
    k_boundary: float
    mb_kp: float
    mb_kd: float
    tj_kp: np.ndarray  # TJ at MTJ's low-frequency stiffness
    tj_kd: np.ndarray
    lambda_max: dict  # block → the largest task-space inverse inertia at the start

    def sets(self, law: str) -> tuple[str, ...]:
        """The law's ``--set`` lines on example2.toml (or example2-10ms.toml): ``mtj``, ``mb``, ``tj``
        (at equal peaks) or ``tj_same`` (TJ with MTJ's gains, k = 0)."""
        def vec(v) -> str:
            return "[" + ", ".join(f"{x:g}" for x in v) + "]"

        if law == "mtj":
            return ("controller.law=mtj", f"controller.kp={vec(self.kp)}", f"controller.kd={vec(self.kd)}",
                    "controller.k_mode=one", f"controller.k_scale={self.k:g}", "controller.accel_term=false")
        if law == "mb":
            return ("controller.law=ct", f"controller.kp={self.mb_kp:g}", f"controller.kd={self.mb_kd:g}")
        if law == "tj":
            return ("controller.law=tj", f"controller.kp={vec(self.tj_kp)}", f"controller.kd={vec(self.tj_kd)}")
        if law == "tj_same":
            return ("controller.law=tj", f"controller.kp={vec(self.kp)}", f"controller.kd={vec(self.kd)}")
        raise ValueError(f"unknown law {law!r}: mtj, mb, tj, tj_same")


def _start(sets: tuple[str, ...] = ()):
    """(scenario, M⁻¹, M̂) on example2.toml with `sets`, linearised at the manoeuvre's start."""
    s = load_scenario(BASE, ["engine=inproc", *sets])
    spec = plant_spec(s, build=False)
    minv, m_hat, _, _ = linearise(s, spec, operating_point(s, spec))
    return s, minv, m_hat


def design(dt: float = DT) -> Design:
    """The gains, from the sampled linear analysis at the manoeuvre's start (module docstring)."""
    s, minv, m_hat = _start()
    kp0, kd0 = np.array(s.controller.kp, dtype=float), np.array(s.controller.kd, dtype=float)
    kp, kd = kp0.copy(), kd0.copy()
    lam = {}
    for name, b in blocks(s):
        lmax = float(np.linalg.eigvalsh(0.5 * (minv[b, b] + minv[b, b].T)).max())
        lam[name] = lmax
        cap = KD_DT_LAMBDA / (dt * lmax)
        kd[b] = np.minimum(kd0[b], cap)
        kp[b] = kd[b] * kp0[b] / kd0[b]
    kp, kd = _round(kp), _round(kd)
    law = linear_law(load_scenario(BASE, ["engine=inproc", *_mtj_sets(kp, kd, 1.0)]), m_hat)
    kb = an.k_boundary(minv, law, dt)
    k = float(_round(1 - K_MARGIN * (1 - kb))[0])
    mb_kd = MB_KD_DT / dt
    mb_kp = (mb_kd / (2 * MB_ZETA)) ** 2
    tj_kp = _round(kp / (1 - k))
    return Design(kp=kp, kd=kd, k=k, k_boundary=kb, mb_kp=float(_round(mb_kp)[0]), mb_kd=float(_round(mb_kd)[0]),
                  tj_kp=tj_kp, tj_kd=kd, lambda_max=lam)


def _mtj_sets(kp, kd, k: float) -> tuple[str, ...]:
    return ("controller.law=mtj", f"controller.kp={list(map(float, kp))}", f"controller.kd={list(map(float, kd))}",
            "controller.k_mode=one", f"controller.k_scale={k:g}")


LAWS = ("mtj", "mb", "tj", "tj_same")


def start_radii(d: Design, dt: float = DT) -> dict:
    """Each law's sampled spectral radius at the manoeuvre's start (and MTJ's k boundary)."""
    out = {}
    for law in LAWS:
        s, minv, m_hat = _start(d.sets(law))
        out[law] = an.spectral_radius(an.closed_loop(minv, linear_law(s, m_hat), dt))
    return out


def accel_radius(d: Design, k: float = 1.0, dt: float = DT) -> float:
    """MTJ with eq. (12a)'s acceleration term at the design's gains and a constant k: its spectral radius."""
    s, minv, m_hat = _start((*_mtj_sets(d.kp, d.kd, k), "controller.accel_term=true"))
    return an.spectral_radius(an.closed_loop(minv, linear_law(s, m_hat), dt))


def block_radii(d: Design, law: str = "mtj", dt: float = DT) -> dict:
    """Per block: the spectral radius of the law's loop on that block alone (its M⁻¹ block, the others
    left out), at the start — how far each block is from its boundary."""
    s, minv, m_hat = _start(d.sets(law))
    lin = linear_law(s, m_hat)
    out = {}
    for name, b in blocks(s):
        sub = lin.replace(kp=lin.kp[b], kd=lin.kd[b],
                          m_hat=None if lin.m_hat is None else np.linalg.inv(np.linalg.inv(lin.m_hat)[b, b]))
        out[name] = an.spectral_radius(an.closed_loop(minv[b, b], sub, dt))
    return out


def check_along(d: Design, times, qs, dt: float = DT) -> dict:
    """Each law's loop along the manoeuvre (:func:`mtjsim.studies.paper_example2.along.along` at the
    configurations `qs`): law → its rows (``t``, ``spectral_radius``, ``dominant``)."""
    from mtjsim.studies.paper_example2.along import along

    return {law: along(d.sets(law), dt, times, qs, k_boundary=False) for law in LAWS}


def summary(d: Design, times, qs, dt: float = DT) -> dict:
    """The design for a report: its gains per block, MTJ's k and boundary, MB's gains, each law's spectral radius
    at the start and the largest along the manoeuvre (at the configurations `qs`)."""
    s = load_scenario(BASE)
    along = check_along(d, times, qs, dt)
    return {"blocks": {name: {"lambda_max": d.lambda_max[name], "kp": float(d.kp[b][0]), "kd": float(d.kd[b][0]),
                              "tj_kp": float(d.tj_kp[b][0]), "tj_kd": float(d.tj_kd[b][0])} for name, b in blocks(s)},
            "k": d.k, "k_boundary": d.k_boundary, "mb_kp": d.mb_kp, "mb_kd": d.mb_kd,
            "start": start_radii(d, dt), "worst_along": {law: max(r["spectral_radius"] for r in rows)
                                                          for law, rows in along.items()},
            "constants": {"KD_DT_LAMBDA": KD_DT_LAMBDA, "K_MARGIN": K_MARGIN, "MB_KD_DT": MB_KD_DT, "MB_ZETA": MB_ZETA}}
