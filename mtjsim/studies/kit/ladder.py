"""A continuous-reading case on a ladder of substeps, and the pool its runs go to.

``timing.control = "continuous"`` evaluates the law every ``timing.substep``; a figure of such a run is the
continuous-time law's only if it no longer moves as the substep shrinks. :func:`ladder` runs a case at each
substep of its :class:`Ladder`, coarse to fine, until two successive completed runs agree on every figure of
its tolerances (:func:`mtjsim.engine.convergence.agreement`; the study's own figures of a run through
``Ladder.figures``, a module-level function of the run's folder, so that a pool can send it), and records
which figures had not converged (:func:`not_converged`: a claim on one is not measurable). Runs are
independent in-process runs: :func:`pool_map` sends them to a pool of worker processes through the study's
case runner.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtjsim.engine import convergence as cv
from mtjsim.engine.convergence import TOL_ERR_ABS, TOL_ERR_REL, TOL_REL, step_label
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.results import energy_at_rows, peaks_at_rows
from mtjsim.studies.kit.runner import CaseRunner, execute

# A ladder is its own convergence check: its runs make none (timing.substep_check).
NO_CHECK = "timing.substep_check=false"
# Tracking error: RMS of |e| over t ≥ 5 s (both examples' MTJ and MB have Kd/Kp = 2 s: after 2.5 time constants of
# eq. (17)'s decay, 8 % of the initial error is left).
TRACK_FROM_S = 5.0
# Two successive substeps agree when the energy and the largest peak torque change by ≤ 1 %, and the tracking and
# steady RMS errors by ≤ 2 % or ≤ 0.1 mm: the tolerance of a continuous run's own substep check.
FIGURES: cv.Tolerances = {"energy_J": (TOL_REL, 0.0), cv.PEAK: (TOL_REL, 0.0),
                          "rms_error_tracking_m": (TOL_ERR_REL, TOL_ERR_ABS),
                          "rms_error_steady_m": (TOL_ERR_REL, TOL_ERR_ABS)}


def continuous_sets(delay: float) -> tuple[str, ...]:
    """The --set lines of the continuous reading: in process on an ideal channel, the law every substep, its
    memory `delay` seconds old."""
    return ("engine=inproc", "bus.ideal=true", "timing.control=continuous", f"timing.memory_delay={delay}")


def workers_default() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def pool_map(fn: Callable, jobs: Sequence, workers: int, runner: CaseRunner | None = None,
             phase: str = "in-process runs") -> list:
    """fn over jobs, in order: in this process (workers ≤ 1) or in a pool of worker processes, through the
    study's case runner (its progress; a fresh one without)."""
    runner = runner or CaseRunner("mtjsim")
    return runner.map(fn, jobs, workers, keys=["/".join(Path(j.out).parts[-3:]) for j in jobs], phase=phase)


def tracking_rms(t: np.ndarray, err: np.ndarray, start: float = TRACK_FROM_S, end: float = np.inf) -> float | None:
    keep = (t >= start - 1e-9) & (t < end - 1e-9)
    return float(np.sqrt(np.mean(err[keep] ** 2))) if keep.any() else None


@dataclass(frozen=True)
class Job:
    """One in-process run: its folder, its --set lines on `scenario`, its duration."""

    out: str
    sets: tuple[str, ...]
    duration: float
    series: bool = False  # return the per-row error norm and energy (for a fit over durations)
    scenario: str = ""  # the scenario file the sets apply to


def run_job(job: Job) -> dict:
    """Runs one job; its summary with ``rms_error_tracking_m`` (and ``series`` if asked). A run that did
    not complete keeps ``partial`` and ``failure``; Ctrl-C stops everything."""
    if not job.scenario:
        raise ValueError(f"{job.out}: a job needs its scenario")
    s = load_scenario(job.scenario, [*job.sets, f"timing.duration={job.duration}"])
    r = execute(make_plan(s), Path(job.out))
    out = dict(r.summary)
    out["out"] = job.out
    log = r.log
    t = log.data["t"][: log.rows]
    err = np.linalg.norm(log.data["e"][: log.rows], axis=1)
    out["rms_error_tracking_m"] = tracking_rms(t, err) if r.ok else None
    out["track_from_s"] = TRACK_FROM_S
    if job.series:
        out["series"] = {"t": t.tolist(), "err": err.tolist(), "energy": energy_at_rows(log).tolist(),
                         "peak": max(r.summary["peak_tau"]) if r.summary["peak_tau"] else None,
                         "peak_rows": peaks_at_rows(log).tolist(), "t_settle": s.metrics.t_settle}
    return out


@dataclass(frozen=True)
class Ladder:
    """A case of the continuous reading on a ladder of substeps: its folder (a subfolder per substep), its --set
    lines on `scenario`, its duration, the substeps (coarse to fine), the figures compared and their tolerances,
    and `figures`: the study's own figures of a run (a module-level function of the run's folder, merged into its
    summary before the comparison; None: the summary's alone)."""

    out: str
    sets: tuple[str, ...]
    duration: float
    steps: tuple[float, ...]
    series: bool = False
    scenario: str = ""
    tolerances: Mapping[str, tuple[float, float]] = field(default_factory=lambda: dict(FIGURES))
    figures: Callable[[Path], dict] | None = None


def ladder(spec: Ladder) -> dict:
    """Runs the case at each substep, coarse to fine, until two successive completed runs agree on every
    figure of its tolerances or the steps run out. Returns the finest run's summary with ``ladder``: every
    step's figures, ``substep`` (the step the figures are from), ``converged``, ``change`` (from the step
    before) and ``moved`` (the figures that had not converged there; None: no two completed steps to compare)."""
    tolerances = spec.tolerances
    rungs, previous, last = [], None, None
    converged, change, moved = False, None, None
    for h in spec.steps:
        s = run_job(Job(str(Path(spec.out) / step_label(h)), (*spec.sets, f"timing.substep={h}", NO_CHECK),
                        spec.duration, spec.series, spec.scenario))
        if spec.figures is not None and not s.get("partial"):
            s.update(spec.figures(Path(s["out"])))
        rung = {"substep": h, "completed": not s.get("partial"), "peak_tau": s.get("peak_tau"),
                "wall_s": s.get("wall_s"), **{k: s.get(k) for k in tolerances if k != cv.PEAK}}
        rungs.append(rung)
        last = s
        change, moved = None, None
        if rung["completed"] and previous is not None:
            each = cv.agreement(previous, s, tolerances)
            converged = all(ok for ok, _ in each.values())
            change, moved = {k: c for k, (_, c) in each.items()}, [k for k, (ok, _) in each.items() if not ok]
            if converged:
                break
        previous = s if rung["completed"] else None  # the last completed run just before this step
    assert last is not None
    last.update(ladder=rungs, substep=rungs[-1]["substep"], converged=converged, change=change, moved=moved)
    return last


def not_converged(summary: dict, figure: str, name: str) -> str | None:
    """Why `figure` (one its ladder compared) of a ladder's run had not converged (None: it had, or the run is not
    a ladder's): "MTJ of fig4: the largest peak torque moved 47.5 % from 0.0625 to 0.03125 ms"."""
    if "ladder" not in summary or summary.get("converged") or summary.get("partial"):
        return None
    moved = summary.get("moved")
    done = [g for g in summary["ladder"] if g["completed"]]
    over = f" (over the {summary['ladder_duration_s']:g} s runs)" if summary.get("ladder_duration_s") else ""
    if moved is None:
        return f"{name}: no two completed substeps to compare (the finest {summary['substep'] * 1e3:g} ms){over}"
    if figure not in moved:
        return None
    change = (summary.get("change") or {}).get(figure)
    by = "" if change is None else f" {change * 100:.3g} %"
    return (f"{name}: {cv.figure_name(figure)} moved{by} from {done[-2]['substep'] * 1e3:g} to "
            f"{done[-1]['substep'] * 1e3:g} ms{over}")
