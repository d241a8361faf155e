"""The engine's one entry point: a plan → a run → a :class:`~mtjsim.engine.results.RunResult`.

``engine = "inproc"`` runs the in-process reference loop (:mod:`mtjsim.engine.engine_inproc`); ``can`` runs
the plant and the controller as two nodes over CAN (:mod:`mtjsim.engine.engine_can`). Both give a TickLog;
the rest is common: ``ticks.csv``, ``summary.json``, ``scenario.json`` (the resolved scenario),
``report.md`` and the plots unless ``plots=False`` (and, over CAN, the CAN log, ``bus.dbc`` and the
nodes' own logs in ``nodes/``). A run that fails part-way still writes what it has, marked
``"partial": true`` with the reason, and its result says so: :func:`run` never raises for a failed
run (studies decide what to do with it); the CLI turns it into exit status 1.

A completed ``timing.control = "continuous"`` run checks its substep (:mod:`mtjsim.engine.convergence`,
unless ``timing.substep_check = false``): the same plan once more at half the substep, in process and without
plots, into ``convergence/h…/`` inside the run's folder; summary.json's ``convergence`` block compares the two,
and a run that has not converged is degraded.
"""

from __future__ import annotations

import json
from pathlib import Path

from bridge.node import peak_rss_kb
from mtjsim.engine import convergence
from mtjsim.engine.outdir import staged
from mtjsim.engine.plan import RunPlan, check_bus_here
from mtjsim.engine.progress import Progress
from mtjsim.engine.results import RunResult, column_units, fill_task_columns, summarize, write_summary

# A realtime run is "degraded" (summary.json "degraded": true, with the reasons) when, of its ticks,
DEGRADED_DEADLINE_MISSES = 0.01  # more than 1 % missed a deadline (plant and controller together),
DEGRADED_LATE_COMMANDS = 0.05  # more than 5 % had no answer by the plant's wait limit,
DEGRADED_SKIPPED = 0.05  # the controller skipped more than 5 % (no new sensor set at its tick),
# or the watchdog tripped at all, or (any mode) the bus log is incomplete or the run was under attack (a second
# sender on a stream that carries no MAC: bridge.senders.SecondSender).


def degradation(summary: dict, mode: str) -> list[str]:
    """Why a run's figures cannot be taken at face value (empty: they can)."""
    reasons = []
    unconverged = convergence.reason(summary)  # a continuous run's substep check (any mode)
    if unconverged:
        reasons.append(unconverged)
    ticks = max(summary.get("ticks") or 0, 1)
    if summary.get("log_complete") is False:
        reasons.append(f"the CAN log is incomplete: {summary.get('log_incomplete_reason', '')}")
    if summary.get("under_attack"):
        conflicts = summary.get("sender_conflicts", {})
        reasons.append(f"under attack: a second sender on {', '.join(sorted(conflicts))} "
                       f"({sum(conflicts.values())} conflicting frames on streams that carry no MAC: some of what the "
                       "nodes took may be a third party's)")
    if summary.get("nonfinite_commands"):
        reasons.append(f"the law gave {summary['nonfinite_commands']} non-finite command(s), the first at tick "
                       f"{summary.get('nonfinite_first_tick')}: none was sent, the plant held the last command, then "
                       "applied zero torque (the watchdog)")
    if mode != "realtime":
        return reasons
    misses = summary.get("deadline_misses", 0)
    if misses > DEGRADED_DEADLINE_MISSES * ticks:
        reasons.append(f"{misses} deadline misses in {ticks} ticks (> {DEGRADED_DEADLINE_MISSES:.0%})")
    late = summary.get("late_commands", 0)
    if late > DEGRADED_LATE_COMMANDS * ticks:
        reasons.append(f"{late} late commands in {ticks} ticks (> {DEGRADED_LATE_COMMANDS:.0%})")
    skipped = summary.get("timing", {}).get("controller_skipped_ticks", 0)
    if skipped > DEGRADED_SKIPPED * ticks:
        reasons.append(f"the controller skipped {skipped} ticks (> {DEGRADED_SKIPPED:.0%})")
    if summary.get("watchdog_trips", 0):
        reasons.append(f"the watchdog tripped {summary['watchdog_trips']} time(s): zero torque was applied")
    return reasons


def law_failure(plan: RunPlan, log, figures: dict) -> str | None:
    """A run that ends in the watchdog's zero torque because the law's commands are not finite (it overflows:
    a gain such as controller.kp = 1e308, whatever it multiplies) failed: its figures are the watchdog's, not the
    law's. A law that recovers (non-finite now and then) only degrades the run (:func:`degradation`)."""
    since = figures.get("nonfinite_since_tick")
    if since is None or not log.rows or log.data["cmd_age"][log.rows - 1] < plan.scenario.timing.watchdog_ticks:
        return None
    c = plan.scenario.controller
    return (f"the law's commands were not finite from tick {since} to the end of the run "
            f"({figures.get('nonfinite_commands')} non-finite in all, the first at tick "
            f"{figures.get('nonfinite_first_tick')}): none was sent, and the run ended in the watchdog's zero torque; "
            f"the law overflows with these values (controller.kp = {c.kp}, controller.kd = {c.kd}, "
            f"controller.model_error = {c.model_error:g})")


def run(plan: RunPlan, out: Path, *, plots: bool = True, progress: bool = False) -> RunResult:
    """Runs the plan into `out`, which it owns: written in a staging folder beside it and moved into place
    at the end, replacing an earlier run's folder (mtjsim.engine.outdir). BadInput if `out` cannot be used."""
    check_bus_here(plan.scenario)  # before anything is written
    with staged(Path(out)) as tmp:
        result = _run(plan, tmp, plots=plots, progress=progress)
    result.out = Path(out)
    return result


def _run(plan: RunPlan, out: Path, *, plots: bool, progress: bool, label: str = "") -> RunResult:
    s = plan.scenario
    bar = Progress(s.ticks, f"{plan.law_name} {plan.engine}{label}") if progress else None
    if plan.engine == "inproc":
        from mtjsim.engine.engine_inproc import run_inproc

        log, figures = run_inproc(plan, bar)
        figures["interface"] = "inproc (ideal channel)" if s.bus.ideal else "inproc"
    else:
        from mtjsim.engine.engine_can import run_can

        log, figures = run_can(plan, out, bar)
    fill_task_columns(log, plan.truth, plan.reference)
    failure = figures.pop("failure", None) or law_failure(plan, log, figures)
    interrupted = bool(figures.pop("interrupted", False))
    wall = figures.pop("wall_s")
    extra = {**figures, "engine": plan.engine, "real_time_factor": log.rows * log.dt / wall if wall > 0 else None,
             "scenario": s.source, "overrides": s.overrides,
             "runner_max_rss_kb": peak_rss_kb()}  # this process's peak memory so far: the run, before its report
    if failure:
        extra["failure"] = failure
    if interrupted:
        extra["interrupted"] = True
    summary = summarize(log, law=plan.law_name, t_settle=s.metrics.t_settle, wall_s=wall, partial=failure is not None,
                        has_k=plan.has_regulating_factor, extra=extra)
    if plan.law_timing.continuous and s.timing.substep_check and failure is None and not interrupted:
        checks: list[RunResult] = []

        def halved(p: RunPlan, folder: Path) -> dict:
            checks.append(_run(p, folder, plots=False, progress=progress,
                               label=f", substep check at {p.law_timing.step * 1e3:g} ms"))
            return checks[-1].summary

        summary["convergence"] = convergence.check_substep(plan, summary, out, halved)
        interrupted = any(r.interrupted for r in checks)  # Ctrl-C during the check: the run stops there
    reasons = degradation(summary, s.timing.mode)
    summary["degraded"] = bool(reasons)
    summary["degraded_reasons"] = reasons
    spec = plan.spec
    log.write_csv(out / "ticks.csv", column_units(log, spec.units_q, spec.units_qd, spec.units_tau))
    write_summary(out / "summary.json", summary)
    (out / "scenario.json").write_text(json.dumps(s.to_dict(), indent=2) + "\n")
    if plots:
        from bridge.wiretime import WireModel
        from mtjsim.engine.report import write_report

        rig = plan.plant_node
        wire = None if rig.wire is None else WireModel(plan.codec, rig.wire, rig.compute, plan.dt)
        write_report(out, log, summary, s.to_dict(), plan.title, has_k=plan.has_regulating_factor, wire=wire)
    return RunResult(summary, log, out, failure, interrupted)
