"""Example 2's evidence: the linear analysis of each law at the manoeuvre's start, and what the planned
manoeuvre needs of each actuator."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller import analysis as an
from mtjsim.engine.plan import make_plan, make_reference, plant_spec
from mtjsim.engine.results import read_ticks
from mtjsim.studies.analyze import linear_law, linearise, operating_point
from mtjsim.studies.kit import CaseRunner
from mtjsim.studies.paper_example2.cases import CASES, scenario


def linear_analysis(dts: tuple[float, ...], sets: tuple[str, ...] = (), *, k_boundary: bool = True) -> dict:
    """Each law at the manoeuvre's start (the initial configuration, at rest): the sampled loop's
    spectral radius at each dt, MTJ's k boundary (unless not `k_boundary`: a bisection of closed loops, the
    analysis' costly part), and dt·λ_max(Kd M⁻¹) (≥ about 2: a PD loop sampled at dt is unstable). `sets`:
    overrides of every law's scenario (e.g. a plant variant's plant.edits)."""
    out: dict = {}
    for law, law_sets in CASES.items():
        s = scenario(("engine=inproc", *sets, *law_sets))
        spec = plant_spec(s, build=False)
        minv, m_hat, jac, _ = linearise(s, spec, operating_point(s, spec))
        lin = linear_law(s, m_hat)
        kd = np.array(s.controller.kd)
        entry: dict = {"cond_J": float(np.linalg.cond(jac))}
        for dt in dts:
            key = f"{dt * 1e3:g}ms"
            model = an.closed_loop(minv, lin, dt)
            gain = (kd * np.ones(len(kd))) if law == "mb" else np.linalg.eigvals(minv @ np.diag(kd)).real
            entry[key] = {"spectral_radius": an.spectral_radius(model), "dt_kd_lambda_max": float(dt * np.max(gain))}
            if lin.k is not None and k_boundary:
                entry[key]["k_boundary"] = an.k_boundary(minv, lin, dt)
        out[law] = entry
    return out


# The reference run: computed torque with the exact model on an ideal channel, no limits, follows the plan
# exactly, so its commands are the inverse dynamics along it and its configurations the planned ones (low gains,
# which the exact feed-forward leaves nothing to do, keep its 10 ms loop stable).
REFERENCE = ("engine=inproc", "controller.law=ct", "controller.model_error=0", "bus.ideal=true", "controller.kp=1",
             "controller.kd=2", "actuators.tau_max=inf")


def reference_run(out: Path, duration: float, runner: CaseRunner):
    """The reference run over the manoeuvre's first `duration` s into `out` (its RunResult)."""
    s = scenario((*REFERENCE, f"timing.duration={duration}"))
    runner.phase("the reference run (what the plan needs)", 1)
    return runner.run("plan_needs", make_plan(s), out)


def plan_needs(out: Path, duration: float, runner: CaseRunner) -> dict:
    """The planned manoeuvre's needs of each actuator (over its first `duration` s): the reference run's
    commands (:data:`REFERENCE`)."""
    r = reference_run(out, duration, runner)
    t = read_ticks(out / "ticks.csv")
    cmd = np.abs(np.column_stack([t[f"tau_cmd[{i}]"] for i in range(1, 15)]))
    ref = make_reference(scenario())
    before = t["t"] < ref.t_switch
    return {"peak": cmd.max(axis=0).tolist(), "peak_before_switch": cmd[before].max(axis=0).tolist(),
            "peak_after_switch": cmd[~before].max(axis=0).tolist() if (~before).any() else None,
            "tracking_max_m": r.summary["max_error_m"]}
