"""Example 2 under the continuous reading, the one that reproduced Example 1: every law evaluated every substep h
(in process, ideal channel), MTJ's memory F(t − 10 ms), the paper's thresholds; each law on a ladder of substeps
(:data:`CONTINUOUS_STEPS`, :func:`mtjsim.studies.paper_example1.readings.ladder`: halved until two agree), and
what the delayed loop's linear analysis (:mod:`controller.delay_analysis`) says of MTJ on this plant.

MTJ's continuous loop at k = 1 (P(s) = (I − K e^{−sΔt}) M s² + Kd s + Kp, linearised at the manoeuvre's start) has
its rightmost roots on the neutral chain near j2πn/Δt, just left of the axis: stable, with no margin. Stepped at h
with a hold, the chain tilts right by about λ_max(M⁻¹ Kd) h / (2Δt) (:func:`controller.delay_analysis.zoh_tilt`
on the coupled plant): the stepped loop grows at that rate from the round-off floor until the actuators' limits
hold it, later the smaller h — the run's first saturation comes at a time about proportional to 1/h, and the
figures do not converge as h halves. :func:`delayed_loop` gives those figures; :func:`first_saturation` measures
the run's side.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from controller import delay_analysis as da
from mtjsim.engine.plan import plant_spec
from mtjsim.engine.results import read_ticks
from mtjsim.studies.analyze import linearise, operating_point
from mtjsim.studies.kit import CaseRunner
from mtjsim.studies.paper_example1 import readings as rd
from mtjsim.studies.paper_example2.cases import CASES, CONTINUOUS, LABELS, MEMORY_DELAY, SCENARIO, scenario


def ladders(out: Path, duration: float, steps: Sequence[float], workers: int, runner: CaseRunner) -> dict:
    """Every law under the continuous reading, each on its ladder of `steps`: {law: the finest run's summary,
    with its ladder} (MTJ first: the longest ladder)."""
    laws = sorted(CASES, key=lambda law: law != "mtj")
    jobs = [rd.Ladder(str(out / law), (*CONTINUOUS, *CASES[law]), duration, tuple(steps), scenario=str(SCENARIO))
            for law in laws]
    done = rd.pool_map(rd.ladder, jobs, workers, runner, "continuous reading")
    return {law: done[laws.index(law)] for law in CASES}


def unconverged(summaries: dict) -> dict[str, str]:
    """law → why its run had not converged on its ladder (a claim that needs it is not measurable)."""
    out = {}
    for law, s in summaries.items():
        if s.get("partial") or s.get("converged"):
            continue
        change = s.get("change") or {}
        moved = ", ".join(f"{k.replace('rms_error_', 'RMS ').replace('_m', '').replace('_J', '')} "
                          f"{100 * change[k]:.3g} %" for k in (s.get("moved") or []) if change.get(k) is not None)
        out[law] = (f"{LABELS[law]} had not converged by a substep of {s['substep'] * 1e3:g} ms"
                    + (f" (the last halving moved {moved})" if moved else ""))
    return out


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
    return {"delay": delay, "k": 1.0, "lambda_max_minv_kd": lam, "roots": [[r.real, r.imag] for r in roots],
            "abscissa": float(max(r.real for r in roots)) if len(roots) else None, "stepped": stepped}
