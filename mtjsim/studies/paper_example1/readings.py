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

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtjsim.engine import convergence as cv
from mtjsim.engine.plan import load_scenario
from mtjsim.studies.kit import CaseRunner
from mtjsim.studies.kit import ladder as lad
from mtjsim.studies.kit.ladder import (
    NO_CHECK,
    TRACK_FROM_S,
    not_converged,
    pool_map,
    run_job,
    tracking_rms,
    workers_default,
)
from mtjsim.studies.paper_example1.cases import CASES, SCENARIO

MEMORY_DELAY = 0.01  # s: the paper's Δt_n
CONTINUOUS = lad.continuous_sets(MEMORY_DELAY)
# Substeps (s), coarse to fine; each divides the 10 ms tick and the memory delay.
STEPS = (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5, 3.125e-5)
QUICK_FINEST = 2.5e-4  # --quick stops the ladders here
# Figs. 2 and 3's ladders stop here (each halving doubles a run's cost); Fig. 4's, the convergence figure,
# go on to the finest step.
OTHER_FINEST = 6.25e-5
# The figures a ladder compares (the energy, the largest peak torque, the tracking and steady RMS errors) and
# their tolerances: the kit's, those of a continuous run's own substep check.
LADDER_FIGURES: cv.Tolerances = lad.FIGURES
__all__ = ["NO_CHECK", "TRACK_FROM_S", "not_converged", "pool_map", "run_job", "tracking_rms", "workers_default"]


@dataclass(frozen=True)
class Job(lad.Job):
    """One in-process run of Example 1 (kit.ladder.Job on example1.toml)."""

    scenario: str = str(SCENARIO)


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
    if "ladder" in summary:  # its convergence was judged over the whole runs, not at this duration: said so
        out["ladder_duration_s"] = summary.get("sim_s")
    return out


@dataclass(frozen=True)
class Ladder(lad.Ladder):
    """A case of Example 1's continuous reading on a ladder of substeps (kit.ladder.Ladder on example1.toml)."""

    steps: tuple[float, ...] = STEPS
    scenario: str = str(SCENARIO)
    tolerances: cv.Tolerances = field(default_factory=lambda: dict(LADDER_FIGURES))


ladder = lad.ladder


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
