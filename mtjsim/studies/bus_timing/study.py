"""The bus-timing study: per law (:mod:`.cases`), each bus layout analysed (:mod:`.stability`) and, where its tick
fits, run in process on the modelled wire; the bitrate at which the loop loses stability, checked against
perturbation runs on the wire at the measured classical layouts either side of it.

Every run is a job of the kit's :class:`~mtjsim.studies.kit.CaseRunner` (in a pool of worker processes); a run that
did not complete is reported as such and none of its figures is kept: its row says "did not complete", the figures
leave it out and a claim that needs it is not measurable (:func:`~mtjsim.studies.kit.judge`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller import analysis as an
from mtjsim.engine.errors import BadInput
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.scenario import ScenarioError
from mtjsim.studies.bus_timing import cases as cs
from mtjsim.studies.bus_timing import stability as st
from mtjsim.studies.kit import CaseRunner, ClaimsMatrix, Outcome, did_not_complete, execute, judge

WIRE = ("engine=inproc", "bus.timing=wire")
QUICK_DURATION = 3.0  # s: --quick's runs (at most)
PERTURBATION = 1e-3  # rad (or m) on every coordinate, for a decaying loop's check run (growing: × 1e-6)
KEEP = ("rms_error_m", "rms_error_steady_m", "max_error_m", "ticks", "sim_s", "wall_s")


@dataclass(frozen=True)
class Job:
    """One in-process run: its scenario, its --set lines, its folder."""

    scenario: str
    sets: tuple[str, ...]
    out: str
    oscillating: bool | None = None  # a perturbation run: whether the dominant mode oscillates (None: tracking)


def run_job(job: Job) -> dict:
    """One run; its summary (``partial`` and ``failure`` when it did not complete) with its folder and, for a
    perturbation run, the fitted rate of |e| (``decay_rate_per_s``, only when the run completed)."""
    r = execute(make_plan(load_scenario(job.scenario, list(job.sets))), Path(job.out))
    out = dict(r.summary)
    out["out"] = job.out
    if r.ok and job.oscillating is not None:
        from mtjsim.studies.analyze import _decay_rate

        t = r.log.data["t"][: r.log.rows]
        e = np.linalg.norm(r.log.data["e"][: r.log.rows], axis=1)
        out["decay_rate_per_s"] = _decay_rate(t, e, oscillating=job.oscillating)
    return out


def _fit_refusal(s) -> str | None:
    """The plan's refusal of a layout whose tick cannot fit (ScenarioError naming bus.bitrate), or None."""
    try:
        make_plan(s)
    except ScenarioError as exc:
        if exc.key == "bus.bitrate":
            return exc.reason
        raise
    return None


def _tracking_row(summary: dict | None, layout: cs.Layout, analysis: dict, refusal: str | None,
                  dt: float, compute: float) -> dict:
    row = {"layout": layout.name, "bitrate": layout.bitrate, "data_bitrate": layout.data_bitrate, "fd": layout.fd,
           "x": layout.x, "set": list(layout.sets), "bus_load_bound": analysis["bus_load"],
           "tau_model_s": analysis["tau_s"], "tau_bound_s": analysis["bound_s"], "rho": analysis["rho"],
           "fits": refusal is None, "refusal": refusal}
    if refusal is not None:
        row["outcome"] = f"does not fit (bus load {analysis['bus_load']:.0%})"
        return row
    assert summary is not None
    if summary.get("partial"):  # none of a run's figures that did not complete is kept
        row["outcome"] = f"did not complete ({summary.get('failure', 'unknown reason')})"
        row["completed"] = False
        row["out"] = summary.get("out")
        return row
    wire = summary.get("wire") or {}
    lat, sens = wire.get("latency_s") or {}, wire.get("sensors_at_s") or {}
    row.update({"outcome": "completed", "completed": True, "out": summary.get("out"),
                **{k: summary.get(k) for k in KEEP},
                "latency_mean_s": lat.get("mean"), "latency_max_s": lat.get("max"),
                "sensors_mean_s": sens.get("mean"), "late_commands": wire.get("late_commands"),
                "wire_load_measured": (None if lat.get("mean") is None else (lat["mean"] - compute) / dt)})
    return row


def _perturbation(loop: st.Loop, rho: float, tau: float) -> tuple[tuple[str, ...], dict]:
    """The --set lines of a perturbation run at the operating point (analyze's check 1, on the wire) and what the
    analysis predicts of it: the dominant pole's rate."""
    model = an.closed_loop(loop.minv, loop.law, loop.dt, tau=tau)
    poles = np.linalg.eigvals(model.closed.A)
    z = poles[np.argmax(np.abs(poles))]
    sigma = math.log(abs(z)) / loop.dt
    size = PERTURBATION if sigma <= 0 else PERTURBATION * 1e-6
    duration = (min(20.0, max(2.0, 6.0 / max(abs(sigma), 1e-3))) if sigma <= 0 else min(20.0, max(0.2, 12.0 / sigma)))
    point = ", ".join(repr(float(v)) for v in loop.x0)
    pert = ", ".join(repr(float(v) + size) for v in loop.q0)
    rest = ", ".join("0.0" for _ in range(loop.nv))
    oscillating = abs(np.angle(z)) > 1e-9
    sets = ("bus.ideal=true", "trajectory.kind=hold", f"trajectory.point=[{point}]", f"plant.q0=[{pert}]",
            f"plant.qd0=[{rest}]", "noise.q_std=0", "noise.qd_std=0", f"timing.duration={duration:.6g}")
    return sets, {"predicted_rate_per_s": sigma, "rho": rho, "duration_s": duration, "perturbation": size,
                  "oscillating": bool(oscillating)}


def study(scenario: str, out: Path, *, overrides=(), quick: bool = False, laws: tuple[str, ...] = (),
          duration: float | None = None, workers: int = 1, runner: CaseRunner | None = None) -> dict:
    """The study into `out`; returns its data (``matrix``: the checks' claims × the laws)."""
    from mtjsim.studies.bus_timing import report

    out.mkdir(parents=True, exist_ok=True)
    runner = runner or CaseRunner("mtjsim bus-timing")
    source, law_cases = cs.cases(scenario)
    laws = laws or tuple(law_cases)
    unknown = [law for law in laws if law not in law_cases]
    if unknown:
        raise BadInput(f"--laws: no case for {', '.join(unknown)} (known: {', '.join(law_cases)})")
    base = load_scenario(scenario, list(overrides))
    if duration is None:
        duration = min(base.timing.duration, QUICK_DURATION) if quick else base.timing.duration
    results: dict = {"scenario": str(scenario), "overrides": list(overrides), "cases_from": source, "quick": quick,
                     "duration_s": duration, "layouts": [layout.name for layout in cs.LAYOUTS], "laws": {}}
    plan_rows: dict = {}
    jobs: list[Job] = []
    for law in laws:
        sets = (*law_cases[law], *overrides, *WIRE)
        s = load_scenario(scenario, list(sets))
        loop = st.Loop.of(s)
        edge = st.edge(loop, quick=quick)
        rows = []
        for layout in cs.LAYOUTS:
            at = load_scenario(scenario, [*sets, *layout.sets, f"timing.duration={duration}"])
            analysis = loop.at(at)
            refusal = _fit_refusal(at)
            job = None
            if refusal is None:
                job = Job(str(scenario), (*sets, *layout.sets, f"timing.duration={duration}"),
                          str(out / "runs" / law / _folder(layout)))
                jobs.append(job)
            rows.append((layout, analysis, refusal, job))
        checks = []
        for e in edge["edges"]:
            if e["fit_limit"]:
                continue
            below = [r for r in rows if not r[0].fd and r[0].bitrate < e["bitrate"] and r[2] is None]
            above = [r for r in rows if not r[0].fd and r[0].bitrate > e["bitrate"] and r[2] is None]
            if not below or not above:
                checks.append({"edge_bitrate": e["bitrate"], "stable_above": e["stable_above"], "sides": None})
                continue
            sides = {}
            for side, (layout, analysis, _, _) in (("below", below[-1]), ("above", above[0])):
                psets, predicted = _perturbation(loop, analysis["rho"], analysis["tau_s"])
                job = Job(str(scenario), (*sets, *layout.sets, *psets),
                          str(out / "checks" / law / f"{_folder(layout)}-perturbation"), predicted["oscillating"])
                jobs.append(job)
                sides[side] = {"layout": layout.name, "bitrate": layout.bitrate, **predicted, "_job": job}
            checks.append({"edge_bitrate": e["bitrate"], "stable_above": e["stable_above"], "sides": sides})
        plan_rows[law] = (s, loop, edge, rows, checks)
    summaries = dict(zip((j.out for j in jobs), runner.map(run_job, jobs, workers, keys=[_key(out, j) for j in jobs],
                                                           phase="runs"), strict=True))
    matrix = ClaimsMatrix()
    incomplete = {_key(out, j): did_not_complete(summaries[j.out]) for j in jobs if summaries[j.out].get("partial")}
    for law, (s, loop, edge, rows, checks) in plan_rows.items():
        table = [_tracking_row(summaries[job.out] if job else None, layout, analysis, refusal, s.timing.dt,
                               s.timing.compute) for layout, analysis, refusal, job in rows]
        claims = []
        for c in checks:
            if c["sides"] is None:
                continue
            claims.append(_check_claim(law, c, summaries, out, incomplete))
        if claims:
            matrix.add(law, claims, cs.LABELS[law])
        results["laws"][law] = {"case": list(law_cases[law]), "label": cs.LABELS[law], "rho_ideal": loop.ideal(),
                                "stability": {**edge, "text": st.edge_text(edge)}, "rows": table,
                                "checks": [_check_data(c, summaries) for c in checks],
                                "claims": [c.as_dict() for c in claims]}
    results["claims_matrix"] = matrix.as_dict()
    results["incomplete"] = incomplete
    plots = report.figures(results, out)
    results["figures"] = plots
    report.write(out, results, matrix, plots)
    results["matrix"] = matrix
    return results


def _folder(layout: cs.Layout) -> str:
    return (f"fd-{layout.bitrate // 1000}k-{(layout.data_bitrate or 0) // 1000}k" if layout.fd
            else f"can-{layout.bitrate // 1000}k")


def _key(out: Path, job: Job) -> str:
    return str(Path(job.out).relative_to(out))


def _side_verdict(side: dict, summaries: dict) -> dict:
    s = summaries[side["_job"].out]
    done = not s.get("partial")
    rate = s.get("decay_rate_per_s") if done else None
    return {k: v for k, v in side.items() if k != "_job"} | {
        "out": side["_job"].out, "completed": done, "failure": None if done else s.get("failure"),
        "measured_rate_per_s": rate, "cosim_stable": None if rate is None else bool(rate < 0),
        "analysis_stable": bool(side["rho"] < 1)}


def _check_data(c: dict, summaries: dict) -> dict:
    if c["sides"] is None:
        return {"edge_bitrate": c["edge_bitrate"], "stable_above": c["stable_above"],
                "checked": "no measured classical layout that fits on one side of it"}
    return {"edge_bitrate": c["edge_bitrate"], "stable_above": c["stable_above"],
            **{side: _side_verdict(v, summaries) for side, v in c["sides"].items()}}


def _check_claim(law: str, c: dict, summaries: dict, out: Path, incomplete: dict):
    below, above = (_side_verdict(c["sides"][k], summaries) for k in ("below", "above"))
    keys = tuple(_key(out, c["sides"][k]["_job"]) for k in ("below", "above"))
    edge = c["edge_bitrate"]
    expect_above = c["stable_above"]
    words = {True: "stable", False: "unstable"}
    measured = None
    holds = None
    if below["measured_rate_per_s"] is not None and above["measured_rate_per_s"] is not None:
        measured = {below["layout"]: below["measured_rate_per_s"], above["layout"]: above["measured_rate_per_s"]}
        holds = above["cosim_stable"] is expect_above and below["cosim_stable"] is (not expect_above)
    return judge(f"edge_{edge:.0f}", f"the co-simulation on the wire is {words[expect_above]} above "
                 f"{edge / 1e3:.4g} kbit/s and {words[not expect_above]} below it, as the analysis says",
                 criterion=f"perturbation's rate of |e| {'<' if expect_above else '>'} 0 at {above['layout']}, "
                           f"{'>' if expect_above else '<'} 0 at {below['layout']}",
                 unit="1/s", measured=measured, holds=holds, cases=keys, incomplete=incomplete)


def main(args) -> Outcome:
    """``mtjsim bus-timing SCENARIO``."""
    from mtjsim.engine.outdir import make_folder
    from mtjsim.studies.registry import default_out

    out = make_folder(Path(args.out) if args.out else default_out(args.scenario, "-bus-timing"))
    laws = tuple(x for x in args.laws.split(",") if x) if args.laws else ()
    workers = args.jobs if args.jobs else min(2, os.cpu_count() or 1)
    print(f"Bus-timing study of {args.scenario} -> {out}/ (each run's folder under {out / 'runs'}/ as it "
          "completes) ...", flush=True)
    r = study(args.scenario, out, overrides=args.set, quick=args.quick, laws=laws, duration=args.duration,
              workers=workers)
    notes = [f"{law}: {d['stability']['text']}" for law, d in r["laws"].items()]
    incomplete = [f"{k}: {v}" for k, v in r["incomplete"].items()]
    return Outcome(matrix=r["matrix"], notes=notes, incomplete=incomplete,
                   report=f"{out / 'bus-timing.md'} (and bus-timing.html, bus-timing.json, the figures)")
