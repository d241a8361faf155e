"""Example 1 under the other reading of "the size of the time step Δt_n": a continuous-time simulation.

The paper says only that "the size of the time step Δt_n for the MTJ implementation" is 10 ms. Read as
the period of a digital controller (``timing.control = "sampled"``, the rig's 10 ms tick) the sampled
MTJ loop is unstable and TJ at Table II's gains too. Read as the delay of MTJ's memory in a simulation
that evaluates the laws continuously (``timing.control = "continuous"``, ``timing.memory_delay = 10 ms``:
Q(t) = Jᵀ{Kd ė(t) + Kp e(t) + k F(t − Δt_n)}), the in-process engine evaluates the law every
``timing.substep`` and the figures must converge as that step shrinks. Each case runs on a ladder of
substeps (:data:`STEPS`), halved until two successive steps agree (:func:`ladder`); the report shows the
ladder. Runs are independent in-process runs, so they go to a pool of worker processes
(:func:`pool_map`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mtjsim.engine import convergence as cv
from mtjsim.engine.convergence import TOL_ERR_ABS, TOL_ERR_REL, TOL_REL, step_label
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.results import energy_at_rows, peaks_at_rows
from mtjsim.studies.kit import CaseRunner, execute
from mtjsim.studies.paper_example1.cases import CASES, SCENARIO

MEMORY_DELAY = 0.01  # s: the paper's Δt_n
CONTINUOUS = ("engine=inproc", "bus.ideal=true", "timing.control=continuous", f"timing.memory_delay={MEMORY_DELAY}")
# Substeps (s), coarse to fine; each divides the 10 ms tick and the memory delay.
STEPS = (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5, 3.125e-5)
QUICK_FINEST = 2.5e-4  # --quick stops the ladders here
# Figs. 2 and 3's ladders stop here (each halving doubles a run's cost); Fig. 4's, the convergence figure,
# go on to the finest step.
OTHER_FINEST = 6.25e-5
# Tracking error: RMS of |e| over t ≥ 5 s. MTJ's initial error decays by eq. (17), time constant
# Kd/Kp = 2 s: after 2.5 of them (8 %) what is left is the tracking error the claims compare.
TRACK_FROM_S = 5.0
# Two successive substeps agree when the energy and the largest peak torque change by ≤ 1 %, and the
# tracking and steady RMS errors by ≤ 2 % or ≤ 0.1 mm (the errors compared are millimetres): the tolerance
# of a continuous run's own substep check (mtjsim.engine.convergence), on the tracking window's error too.
LADDER_FIGURES: cv.Tolerances = {"energy_J": (TOL_REL, 0.0), cv.PEAK: (TOL_REL, 0.0),
                                 "rms_error_tracking_m": (TOL_ERR_REL, TOL_ERR_ABS),
                                 "rms_error_steady_m": (TOL_ERR_REL, TOL_ERR_ABS)}
# A ladder is its own convergence check: its runs make none (timing.substep_check).
NO_CHECK = "timing.substep_check=false"


def workers_default() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def pool_map(fn: Callable, jobs: Sequence, workers: int, runner: CaseRunner | None = None,
             phase: str = "in-process runs") -> list:
    """fn over jobs, in order: in this process (workers ≤ 1) or in a pool of worker processes, through the
    study's case runner (its progress; a fresh one without)."""
    runner = runner or CaseRunner("mtjsim paper example1")
    return runner.map(fn, jobs, workers, keys=[_job_name(j) for j in jobs], phase=phase)


def _job_name(job) -> str:
    """A job's folder below the study's (its last parts: ``continuous/fig4/tj``)."""
    return "/".join(Path(job.out).parts[-3:])


def tracking_rms(t: np.ndarray, err: np.ndarray, start: float = TRACK_FROM_S, end: float = np.inf) -> float | None:
    keep = (t >= start - 1e-9) & (t < end - 1e-9)
    return float(np.sqrt(np.mean(err[keep] ** 2))) if keep.any() else None


@dataclass(frozen=True)
class Job:
    """One in-process run of Example 1 (or of `scenario`'s): its folder, its --set lines, its duration."""

    out: str
    sets: tuple[str, ...]
    duration: float
    series: bool = False  # return the per-row error norm and energy (for the identification)
    scenario: str = ""  # the scenario file the sets apply to ("": Example 1's)


def run_job(job: Job) -> dict:
    """Runs one job; its summary with ``rms_error_tracking_m`` (and ``series`` if asked). A run that did
    not complete keeps ``partial`` and ``failure``; Ctrl-C stops everything."""
    s = load_scenario(job.scenario or SCENARIO, [*job.sets, f"timing.duration={job.duration}"])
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


def truncate(summary: dict, duration: float) -> dict:
    """A run's figures as if it had lasted `duration` (≤ its own, whole ticks): from its series. The
    energy is the engine's at t = duration, the errors over the rows before it, the peaks over those ticks."""
    series = summary["series"]
    t, err = np.asarray(series["t"]), np.asarray(series["err"])
    n = round(float(duration / (t[1] - t[0])))
    if n > len(t):
        raise ValueError(f"{summary.get('out')}: {len(t)} rows, cannot be read at {duration} s")
    out = {k: v for k, v in summary.items() if k != "series"}
    t, err = t[:n], err[:n]
    peaks = np.asarray(series["peak_rows"])[:n]
    out.update(ticks=n, sim_s=n * (series["t"][1] - series["t"][0]), energy_J=float(series["energy"][n]),
               rms_error_m=float(np.sqrt(np.mean(err**2))), max_error_m=float(err.max()), final_error_m=float(err[-1]),
               rms_error_steady_m=tracking_rms(t, err, series["t_settle"]), peak_tau=peaks.max(axis=0).tolist(),
               rms_error_tracking_m=tracking_rms(t, err), truncated_from_s=summary.get("sim_s"))
    return out


@dataclass(frozen=True)
class Ladder:
    """A case of the continuous reading on a ladder of substeps."""

    out: str
    sets: tuple[str, ...]
    duration: float
    steps: tuple[float, ...] = STEPS
    series: bool = False
    scenario: str = ""  # as Job's


def ladder(spec: Ladder) -> dict:
    """Runs the case at each substep, coarse to fine, until two successive completed runs agree on every
    figure of :data:`LADDER_FIGURES` (:func:`mtjsim.engine.convergence.agreement`) or the steps run out.
    Returns the finest run's summary with ``ladder``: every step's figures, ``substep`` (the step the figures
    are from), ``converged``, ``change`` (from the step before) and ``moved`` (the figures that had not
    converged there; None: no two completed steps to compare)."""
    rungs, previous, last = [], None, None
    converged, change, moved = False, None, None
    for h in spec.steps:
        s = run_job(Job(str(Path(spec.out) / step_label(h)), (*spec.sets, f"timing.substep={h}", NO_CHECK),
                        spec.duration, spec.series, spec.scenario))
        rung = {"substep": h, "completed": not s.get("partial"), "energy_J": s.get("energy_J"),
                "rms_error_tracking_m": s.get("rms_error_tracking_m"),
                "rms_error_steady_m": s.get("rms_error_steady_m"), "peak_tau": s.get("peak_tau"),
                "wall_s": s.get("wall_s")}
        rungs.append(rung)
        last = s
        change, moved = None, None
        if rung["completed"] and previous is not None:
            each = cv.agreement(previous, s, LADDER_FIGURES)
            converged = all(ok for ok, _ in each.values())
            change, moved = {k: c for k, (_, c) in each.items()}, [k for k, (ok, _) in each.items() if not ok]
            if converged:
                break
        previous = s if rung["completed"] else None  # the last completed run just before this step
    assert last is not None
    last["ladder"] = rungs
    last["substep"] = rungs[-1]["substep"]
    last["converged"] = converged
    last["change"] = change
    last["moved"] = moved
    return last


def not_converged(summary: dict, figure: str, name: str) -> str | None:
    """Why `figure` (a key of :data:`LADDER_FIGURES`) of a ladder's run had not converged (None: it had, or the
    run is not a ladder's): "MTJ of fig4: peak moved 47.5 % from 0.0625 to 0.03125 ms"."""
    if "ladder" not in summary or summary.get("converged") or summary.get("partial"):
        return None
    moved = summary.get("moved")
    done = [g for g in summary["ladder"] if g["completed"]]
    if moved is None:
        return f"{name}: no two completed substeps to compare (the finest {summary['substep'] * 1e3:g} ms)"
    if figure not in moved:
        return None
    change = (summary.get("change") or {}).get(figure)
    by = "" if change is None else f" {change * 100:.1f} %"
    return (f"{name}: {figure.replace('rms_error_', 'RMS ').replace('_m', '').replace('_J', '')} moved{by} from "
            f"{done[-2]['substep'] * 1e3:g} to {done[-1]['substep'] * 1e3:g} ms")


def case_sets(fig: str, law: str, extra: Iterable[str] = ()) -> tuple[str, ...]:
    return (*CONTINUOUS, *CASES[fig][law], *extra)


def continuous_cases(out: Path, duration: float, steps: Sequence[float], workers: int,
                     extra: Iterable[str] = (), figs: Iterable[str] = tuple(CASES),
                     steps_by_fig: dict | None = None, runner: CaseRunner | None = None,
                     phase: str = "continuous reading") -> dict:
    """Every case of Figs. 2–4 (or of `figs`) under the continuous reading (the scenario's thresholds, or
    `extra`'s), each on its ladder (`steps`, or `steps_by_fig[fig]`): {fig: {law: summary}}."""
    figs = tuple(figs)
    jobs, keys = [], []
    for fig, laws in CASES.items():
        if fig not in figs:
            continue
        for law in laws:
            ladder_steps = tuple((steps_by_fig or {}).get(fig, steps))
            jobs.append(Ladder(str(out / fig / law), case_sets(fig, law, extra), duration, ladder_steps, series=True))
            keys.append((fig, law))
    order = sorted(range(len(jobs)), key=lambda i: keys[i][1] != "mtj")  # the long ladders first
    done_in_order = pool_map(ladder, [jobs[i] for i in order], workers, runner, phase)
    done = [None] * len(jobs)
    for i, s in zip(order, done_in_order, strict=True):
        done[i] = s
    results: dict[str, dict[str, Any]] = {fig: {} for fig in figs}
    for (fig, law), s in zip(keys, done, strict=True):
        results[fig][law] = s
    return results


def steps_until(finest: float) -> tuple[float, ...]:
    return tuple(h for h in STEPS if h >= finest - 1e-15)


def steps_by_figure(finest: float) -> dict[str, tuple[float, ...]]:
    """Each figure's ladder: Fig. 4's down to `finest`, the others' to OTHER_FINEST at most."""
    return {fig: steps_until(finest if fig == "fig4" else max(finest, OTHER_FINEST)) for fig in CASES}


# -- the delayed loop, linearised ----------------------------------------------------------------------


PADE_BAND = 1.2  # |s|·Δt per Padé order within which its poles are compared with the direct roots


def pade_agreement(roots: np.ndarray, poles: np.ndarray, order: int, delay: float) -> dict:
    """How close each direct root with |s|·Δt ≤ 1.2·order (about where an order-`order` Padé approximant
    of e^{−sΔt} stays accurate) is to the nearest Padé pole: the largest distance, relative to |s|."""
    band = [r for r in roots if abs(r) * delay <= PADE_BAND * order]
    gaps = [float(np.min(np.abs(poles - r)) / max(abs(r), 1.0)) for r in band]
    return {"order": order, "roots_compared": len(band), "max_relative_gap": max(gaps, default=None)}


def delayed_loop(kp: float = 30.0, kd: float = 60.0, ks: Sequence[float] = (1.0, 0.99, 0.97),
                 delay: float = MEMORY_DELAY, steps: Sequence[float] = STEPS,
                 pade_orders: Sequence[int] = (5, 9, 15)) -> dict:
    """The continuous reading's loop linearised at the arm's initial configuration (task space): the roots
    of det((I − k e^{−sΔt}) M s² + Kd s + Kp) for each k, checked against Padé approximants, where they
    lie, and what a hold of step h makes of them (the growth of the stepped loop against Kd h/(2 m Δt))."""
    from controller import delay_analysis as da
    from mtjsim.engine.plan import plant_spec
    from mtjsim.studies.analyze import linearise, operating_point

    s = load_scenario(SCENARIO, ["controller.law=mtj", f"controller.kp={kp:g}", f"controller.kd={kd:g}"])
    spec = plant_spec(s, build=False)
    minv, _, _, _ = linearise(s, spec, operating_point(s, spec))
    m = np.linalg.inv(minv)
    masses = np.linalg.eigvalsh((m + m.T) / 2)
    out: dict = {"task_inertia": m.tolist(), "masses": masses.tolist(), "kp": kp, "kd": kd, "delay": delay, "k": {}}
    for k in ks:
        roots = da.rightmost_roots(m, kp, kd, k, delay, count=64, chain=12)
        low = [r for r in roots if abs(r.imag) < np.pi / delay]
        chain = [r for r in roots if abs(r.imag) >= np.pi / delay]
        pade = [pade_agreement(roots, da.pade_poles(m, kp, kd, k, delay, n), n, delay) for n in pade_orders]
        stepped = []
        for h in steps:
            rate, freq = da.substep_growth(m, kp, kd, k, delay, h)
            stepped.append({"substep": h, "growth_per_s": rate, "frequency_rad_s": freq,
                            "chain_rate_predicted": da.zoh_tilt(masses[0], kd, h, delay)
                            + da.chain_asymptote(k, delay)})
        rate10, freq10 = da.substep_growth(m, kp, kd, k, delay, delay)
        out["k"][f"{k:g}"] = {
            "low_frequency_roots": [[r.real, r.imag] for r in sorted(low, key=lambda r: -r.real)],
            "chain": [[r.real, r.imag] for r in sorted(chain, key=lambda r: r.imag)][:24],
            "chain_asymptote": da.chain_asymptote(k, delay),
            "abscissa": max(max((r.real for r in roots), default=-np.inf), da.chain_asymptote(k, delay)),
            "pade": pade, "stepped": stepped,
            "sampled_10ms": {"growth_per_s": rate10, "frequency_rad_s": freq10},
            "max_stable_substep_light": da.max_stable_substep(masses[0], kd, k, delay)}
    return out
