"""Example 2 under the continuous reading, the one that reproduced Example 1: every law evaluated every substep h
(in process, ideal channel), MTJ's memory F(t − 10 ms), the paper's thresholds; each law on a ladder of substeps
(:data:`CONTINUOUS_STEPS`, :func:`mtjsim.studies.paper_example1.readings.ladder`: halved until two agree), and
what the delayed loop's linear analysis (:mod:`controller.delay_analysis`) says of MTJ on this plant.

MTJ's continuous loop at k = 1 (P(s) = (I − K e^{−sΔt}) M s² + Kd s + Kp, linearised at the manoeuvre's start) has
its rightmost roots on the neutral chain near j2πn/Δt, just left of the axis: stable, with no margin. Stepped at h
with a hold, the chain tilts right by about λ_max(M⁻¹ Kd) h / (2Δt) (:func:`controller.delay_analysis.zoh_tilt`
on the coupled plant): the stepped loop grows at that rate from the round-off floor until the actuators' limits
hold it, later the smaller h: the prediction is that the figures do not converge as h halves and that the first
saturation comes about twice as late at each halving. :func:`delayed_loop` gives the loop's figures;
:func:`first_saturation` measures the runs' (the report gives both).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from controller import delay_analysis as da
from mtjsim.engine import convergence as cv
from mtjsim.engine.convergence import TOL_ERR_REL, TOL_REL
from mtjsim.engine.plan import plant_spec
from mtjsim.engine.results import read_ticks
from mtjsim.studies.analyze import linearise, operating_point
from mtjsim.studies.kit import CaseRunner
from mtjsim.studies.kit import ladder as lad
from mtjsim.studies.paper_example2.cases import CASES, CONTINUOUS, LABELS, MEMORY_DELAY, SCENARIO, scenario
from mtjsim.studies.paper_example2.metrics import manoeuvre, metrics

# What a ladder compares: the energy and each figure a claim is taken from (claims.CLAIM_FIGURES); the errors
# within 2 % or 1 µm (e₁ is tens of µm on a stable loop), the thrust within 1 %, a fraction of the run within
# 0.01, the first time τ₄ is beyond its limit within 0.1 s, MTJ's mean k within 1 %.
TOLERANCES: cv.Tolerances = {
    "energy_J": (TOL_REL, 0.0), "ee1_rms_m": (TOL_ERR_REL, 1e-6), "ee1_max_accelerating_m": (TOL_ERR_REL, 1e-6),
    "ee1_peak_switch_window_m": (TOL_ERR_REL, 1e-6), "ee1_final_m": (TOL_ERR_REL, 1e-6),
    "thrust_peak_applied_N": (TOL_REL, 0.0), "thrust_fraction": (0.0, 0.01), "tau4_first_s": (0.0, 0.1),
    "k_base_first_10s": (TOL_REL, 0.0)}


def claim_figures(folder: Path) -> dict:
    """The figures Example 2's claims are taken from, of the run in `folder` (a ladder's `figures`)."""
    base = scenario()
    t = read_ticks(folder / "ticks.csv")
    dt = float(t["t"][1] - t["t"][0]) if len(t["t"]) > 1 else base.timing.dt
    m = metrics(t, **manoeuvre(base, float(t["t"][-1]) + dt))
    return {"ee1_rms_m": m["ee1_rms_m"], "ee1_max_accelerating_m": m["ee1_max_accelerating_m"],
            "ee1_peak_switch_window_m": m["ee1_peak_switch_window_m"], "ee1_final_m": m["ee1_final_m"],
            "thrust_peak_applied_N": max(m["thrusters"]["peak_applied"]), "thrust_fraction": m["thrusters"]["fraction"],
            "tau4_first_s": m["torques"]["first_t"][0], "k_base_first_10s": m["k_base_first_10s"]}


def ladders(out: Path, duration: float, steps: Sequence[float], workers: int, runner: CaseRunner) -> dict:
    """Every law under the continuous reading, each on its ladder of `steps`: {law: the finest run's summary,
    with its ladder} (MTJ first: the longest ladder)."""
    laws = sorted(CASES, key=lambda law: law != "mtj")
    jobs = [lad.Ladder(str(out / law), (*CONTINUOUS, *CASES[law]), duration, tuple(steps), scenario=str(SCENARIO),
                       tolerances=TOLERANCES, figures=claim_figures) for law in laws]
    done = lad.pool_map(lad.ladder, jobs, workers, runner, "continuous reading")
    return {law: done[laws.index(law)] for law in CASES}


def unconverged(summaries: dict) -> dict[str, str]:
    """law → why its run had not converged on its ladder (said in the report; the claims check their own figure:
    :func:`unconverged_claims`)."""
    out = {}
    for law, s in summaries.items():
        if s.get("partial") or s.get("converged"):
            continue
        change = s.get("change") or {}
        moved = ", ".join(f"{cv.figure_name(k)} {100 * change[k]:.3g} %" for k in (s.get("moved") or [])
                          if change.get(k) is not None)
        out[law] = (f"{LABELS[law]} had not converged by a substep of {s['substep'] * 1e3:g} ms"
                    + (f" (the last halving moved {moved})" if moved else ""))
    return out


def unconverged_claims(summaries: dict) -> Callable[[str, str], dict[str, str]]:
    """(claim id, figure) → {law: why that figure of its run had not converged}, for claims.claims."""
    def which(cid: str, figure: str) -> dict[str, str]:
        reasons = {law: lad.not_converged(s, figure, LABELS[law]) for law, s in summaries.items()}
        return {law: why for law, why in reasons.items() if why}

    return which


def first_saturation(ticks: Path, limits: np.ndarray) -> float | None:
    """The first time a command of the run is beyond its limit (None: never)."""
    t = read_ticks(ticks)
    cmd = np.abs(np.column_stack([t[f"tau_cmd[{i}]"] for i in range(1, len(limits) + 1)]))
    over = (cmd > limits).any(axis=1)
    return float(t["t"][np.argmax(over)]) if over.any() else None


def delayed_loop(steps: Sequence[float], delay: float = MEMORY_DELAY, count: int = 6) -> dict:
    """MTJ's delayed loop on the free-flyer at the manoeuvre's start, k = 1 (eq. 15b at e = 0): the rightmost
    roots of the continuous loop (all on the chain), and for each substep h the stepped loop's growth (its
    dominant mode) beside the hold's tilt λ_max(M⁻¹ Kd) h / (2Δt)."""
    s = scenario(("engine=inproc", *CASES["mtj"]))
    spec = plant_spec(s, build=False)
    minv, _, _, _ = linearise(s, spec, operating_point(s, spec))
    m = np.linalg.inv(minv)
    kp, kd = np.array(s.controller.kp, dtype=float), np.array(s.controller.kd, dtype=float)
    roots = da.rightmost_roots(m, kp, kd, 1.0, delay, count=count)
    lam = float(np.max(np.linalg.eigvals(minv @ np.diag(kd)).real))
    stepped = []
    for h in steps:
        rate, freq = da.growth_rate(da.substep_loop(m, kp, kd, 1.0, delay, h), h)
        stepped.append({"substep": h, "growth_per_s": rate, "frequency_hz": freq / (2 * np.pi),
                        "tilt_predicted_per_s": lam * h / (2 * delay)})
    chain = [abs(r.imag) * delay / (2 * np.pi) for r in roots]
    return {"delay": delay, "k": 1.0, "lambda_max_minv_kd": lam, "roots": [[r.real, r.imag] for r in roots],
            "abscissa": float(max(r.real for r in roots)) if len(roots) else None,
            "roots_on_chain": bool(chain) and all(n >= 0.5 and abs(n - round(n)) < 0.05 for n in chain),
            "stepped": stepped}
