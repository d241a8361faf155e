"""``mtjsim paper example1``: the paper's Example 1 reproduced through the real co-simulation path.

Every case of Figs. 2–4 / Table II runs as two processes over the default bus, lockstep; the claims
table is computed from those runs (:mod:`.claims`, a pure function of the summaries); where a claim
does not hold the report gives the evidence of extra runs: the same cases at dt = 1 ms in the
in-process loop, MTJ with smaller regulating thresholds, the linear analysis of each case, and a noise
study. Writes example1.json, example1.md, example1.html and the figures.

Which simulation did the paper run? The claims are measured under two readings of its "time step Δt_n
= 10 ms" (:mod:`.readings`): the sampled 10 ms controller (the runs over the bus) and a
continuous-time simulation whose MTJ memory is F(t − 10 ms) (in-process, on a ladder of substeps until
the figures converge), and a third time with the parameters the paper leaves out — thresholds, duration,
reading — identified by fitting its numbers (:mod:`.identify`). The delayed loop's linear analysis
(:mod:`controller.delay_analysis`) and what to do on a real 10 ms controller (:mod:`.sampled_design`)
complete the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtjsim.engine.errors import BadInput
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.studies.kit import CaseRunner, Outcome, completed, did_not_complete, study_folder, transport
from mtjsim.studies.paper_example1 import cases as cs
from mtjsim.studies.paper_example1 import identify as ident
from mtjsim.studies.paper_example1 import readings as rd
from mtjsim.studies.paper_example1 import sampled_design as design
from mtjsim.studies.paper_example1.cases import LABELS, PAPER_ENERGY_J, TRACKING, key
from mtjsim.studies.paper_example1.claims import claims_json, matrix
from mtjsim.studies.paper_example1.evidence import evidence, noise_study
from mtjsim.studies.paper_example1.figures import figures, reading_figures
from mtjsim.studies.paper_example1.report import write


@dataclass(frozen=True)
class Options:
    duration: float = 20.0
    interface: str = "auto"
    evidence: bool = True
    noise: bool = True
    readings: bool = True  # the continuous reading's column, its convergence and its linear analysis
    identify: bool = True  # the unstated parameters fitted, and the column at them
    design: bool = True  # what to do on a 10 ms controller
    finest_step: float = rd.STEPS[-1]  # the continuous ladders stop here (--quick: readings.QUICK_FINEST)
    workers: int = field(default_factory=rd.workers_default)  # processes for the in-process runs
    quick: bool = False  # --quick: said in the report (what it leaves out, where its ladders stop)


class _Cases:
    """The study's bus cases through its runner: each summary with the tracking RMS (RMS |e| over
    t ≥ readings.TRACK_FROM_S, none for a run that did not complete)."""

    def __init__(self, runner: CaseRunner, interface: str, duration: float):
        self.runner, self.interface, self.duration = runner, interface, duration

    def __call__(self, case: str, out: Path, sets: tuple[str, ...]) -> dict:
        s = load_scenario(cs.SCENARIO, [transport(self.interface), f"timing.duration={self.duration}", *sets])
        r = self.runner.run(case, make_plan(s), out)
        summary = dict(r.summary)
        t = r.log.data["t"][: r.log.rows]
        err = np.linalg.norm(r.log.data["e"][: r.log.rows], axis=1)
        summary[TRACKING] = rd.tracking_rms(t, err) if r.ok else None
        return summary


def reproduce(out: Path, opts: Options = Options(), runner: CaseRunner | None = None) -> dict:
    """Runs the study into `out` (example1.json, .md, .html, the figures, every run's folder); returns
    its results (``matrix``: the claims × readings)."""
    out.mkdir(parents=True, exist_ok=True)
    runner = runner or CaseRunner("mtjsim paper example1")
    run_case = _Cases(runner, opts.interface, opts.duration)
    base = load_scenario(cs.SCENARIO)
    results: dict = {"duration_s": opts.duration, "dt": base.timing.dt, "interface_requested": opts.interface,
                     "track_from_s": rd.TRACK_FROM_S, "t_settle_s": base.metrics.t_settle, "quick": opts.quick,
                     "finest_step": opts.finest_step}
    incomplete = []
    runner.phase("cases", sum(len(laws) for laws in cs.CASES.values()))
    for fig, laws in cs.CASES.items():
        results[fig] = {}
        for law, sets in laws.items():
            results[fig][law] = run_case(key(fig, law), out / "runs" / fig / law, sets)
            if not completed(results[fig][law]):
                incomplete.append(f"{fig} {LABELS[law]}: {did_not_complete(results[fig][law])}")
    results["incomplete"] = incomplete
    if opts.evidence:
        results["evidence"] = evidence(out, opts.duration, opts.workers, runner)
    if opts.noise:
        results["noise_study"] = noise_study(out, run_case, runner)
    results["energy_rate_J_per_s"] = {law: s["energy_J"] / s["sim_s"] for law, s in results["fig4"].items()
                                      if s.get("sim_s") and completed(s)}
    results["implied_duration_s"] = {law: PAPER_ENERGY_J[law] / rate
                                     for law, rate in results["energy_rate_J_per_s"].items() if rate > 0}
    columns = _readings(out, opts, results, runner)
    m = matrix(columns, results)
    results["matrix"] = m
    results["claims"] = claims_json(m)
    results["claims_matrix"] = m.as_dict()
    plots = figures(out, results)
    plots += reading_figures(out, results)
    write(out, {k: v for k, v in results.items() if k != "matrix"}, m, plots)
    return results


def _readings(out: Path, opts: Options, r: dict, runner: CaseRunner) -> dict[str, dict]:
    """The continuous column (each case on its ladder of substeps), the delayed loop's analysis, the
    identification and the column at its parameters, the 10 ms controller study; returns each reading's
    runs (reading → {fig: {law: summary}}), the sampled first."""
    columns = {"sampled": {fig: r[fig] for fig in cs.CASES}}
    if opts.readings:
        steps = rd.steps_until(opts.finest_step)
        by_fig = rd.steps_by_figure(opts.finest_step)
        r["continuous_steps"] = {fig: list(v) for fig, v in by_fig.items()}
        columns["continuous"] = rd.continuous_cases(out / "continuous", opts.duration, steps, opts.workers,
                                                    steps_by_fig=by_fig, runner=runner)
        r["continuous"] = columns["continuous"]
        r["delayed_loop"] = rd.delayed_loop()
        if opts.identify:
            fig4 = columns["continuous"]["fig4"]
            extra = []
            if all(not s.get("partial") for s in fig4.values()) and opts.duration >= ident.T_MIN:
                extra.append({"reading": "continuous", "e_max": 1000.0, "edot_max": 1000.0,
                              "series": {law: s["series"] for law, s in fig4.items()},
                              "note": "the scenario's thresholds, from the continuous column"
                                      + ("" if all(s.get("converged") for s in fig4.values()) else
                                         " (not every case converged)")})
            r["identification"] = ident.identify(out / "identify", workers=opts.workers, steps=steps,
                                                 extra_points=extra, runner=runner)
            best = r["identification"].get("best")
            if best:
                columns["identified"] = _identified_cases(out / "identified", r, opts, steps, runner)
                r["identified"] = columns["identified"]
    if opts.design and opts.duration < 2 * rd.TRACK_FROM_S:
        r["design_skipped"] = f"runs of {opts.duration:g} s are too short for the 10 ms study"
    elif opts.design:
        r["design"] = design.study(out / "design", duration=opts.duration, workers=opts.workers, runner=runner)
        r["design"]["headline"] = design.headline(r["design"])
        r["design"]["recommended"] = design.recommended(r["design"])
    return columns


def _identified_cases(out: Path, r: dict, opts: Options, steps: tuple[float, ...], runner: CaseRunner) -> dict:
    """Every case at the identified thresholds and duration, under the identified reading: Fig. 4's are
    the fit's own runs read at the identified duration; Figs. 2 and 3 run at it."""
    idn = r["identification"]
    best = idn["best"]
    extra = (f"controller.e_max={best['e_max']:g}", f"controller.edot_max={best['edot_max']:g}")
    duration = round(best["T"], 2)
    runs = idn.get("_summaries", {})
    key = (best["reading"], "mtj", best["e_max"], best["edot_max"])
    if key in runs:
        fig4 = {law: runs[(best["reading"], law, None, None)] for law in ident.FIXED}
        fig4["mtj"] = runs[key]
    else:  # the scenario's own thresholds: the continuous column's runs
        fig4 = dict(r["continuous"]["fig4"])
    fig4 = {law: rd.truncate(fig4[law], duration) if not fig4[law].get("partial") else fig4[law]
            for law in cs.CASES["fig4"]}
    others = tuple(fig for fig in cs.CASES if fig != "fig4")
    if best["reading"] == "continuous":
        rest = rd.continuous_cases(out, duration, steps, opts.workers, extra, figs=others,
                                   steps_by_fig=rd.steps_by_figure(steps[-1]), runner=runner,
                                   phase="identified column")
    else:
        jobs = [rd.Job(str(out / fig / law), (*ident.SAMPLED, *cs.CASES[fig][law], *extra), duration)
                for fig in others for law in cs.CASES[fig]]
        done = iter(rd.pool_map(rd.run_job, jobs, opts.workers, runner, "identified column"))
        rest = {fig: {law: next(done) for law in cs.CASES[fig]} for fig in others}
    return {**rest, "fig4": fig4}


def main(args) -> Outcome:
    """``mtjsim paper example1`` (and ``mtjsim`` alone)."""
    duration = 20.0 if args.duration is None else args.duration
    jobs = getattr(args, "jobs", None)
    jobs = rd.workers_default() if jobs is None else jobs
    if jobs < 1:
        raise BadInput(f"--jobs: needs at least 1 process, got {jobs}")
    opts = Options(duration=duration, interface=args.interface, evidence=not args.quick, noise=not args.quick,
                   identify=not args.quick, design=not args.quick,
                   finest_step=rd.QUICK_FINEST if args.quick else rd.STEPS[-1], workers=jobs, quick=args.quick)
    out = Path(args.out)
    with study_folder(out, f"Reproducing the paper's Example 1 over the bus ({args.interface}), {duration:g} s per "
                           "case") as tmp:
        r = reproduce(tmp, opts)
    m = r["matrix"]
    return Outcome(matrix=m, notes=[f"- {c.id}: {c.why}" for c in m.column("sampled") if c.why],
                   report=f"{out / 'example1.md'} (and example1.html, example1.json)", incomplete=r["incomplete"],
                   failed=None if m.any_measured() else "no case completed: the reproduction can say nothing")
