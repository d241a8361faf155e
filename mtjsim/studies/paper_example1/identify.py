"""The paper's unstated parameters of Example 1, identified from what it states in numbers.

Unstated: the MTJ thresholds e_max, ė_max ("chosen large so that k ≈ 1"), the run's duration T (the
energies grow with it) and the reading of Δt_n (sampled 10 ms controller, or a continuous simulation
with a 10 ms memory). Stated, for Fig. 4 / Table II at ω = 1 rad/s: the energies ∫(|τ1 q̇1| + |τ2 q̇2|)dt
of TJ, MTJ, MB 1 and MB 2 (153, 156, 153, 154 J), "the peaks of joint torques for all four algorithms
are about the same", MTJ's errors "about five times smaller" than TJ's and "even better" than MB 2's.

Each grid point (reading, e_max, ė_max) is one MTJ run of ``T_MAX`` seconds (the laws without thresholds
run once per reading); every duration T ≤ T_MAX comes from the same runs (the energy at each row, the
tracking error over [track_from, T)). The residuals, in units of how precisely the paper states them
(:class:`Targets`): ln(E/E_paper)/σ_E for the four energies (σ_E = 1 %: three digits, and our arm's
centres of mass are an assumption), ln(ratio/5)/σ_R for TJ/MTJ (σ_R = 0.25: "about five"),
ln(peak_MTJ / mean of the others' peaks)/σ_P ("about the same", σ_P = 0.25) and a one-sided
ln(MTJ/MB2)/σ_R where MTJ is not better than MB 2. The cost is their sum of squares; :func:`fit` gives
the best point, its residuals and the sharpness: the profile of the cost along each parameter and the
set within Δcost ≤ 1 of the best (one standard deviation for one parameter).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtjsim.studies.kit import CaseRunner
from mtjsim.studies.paper_example1 import readings as rd
from mtjsim.studies.paper_example1.cases import CASES

T_MIN, T_MAX = 10.0, 21.0  # s: the durations tried
# Thresholds spaced ×3 up to where k ≈ 1 (above 1 the figures stop depending on them, and the continuous
# reading needs ever finer substeps); the scenario's 1000 joins as a point of its own (its runs are the
# continuous column's).
GRID = {"e_max": (0.1, 0.3, 1.0), "edot_max": (0.1, 0.3, 1.0)}
READINGS = ("sampled", "continuous")
FIXED = ("tj", "mb1", "mb2")  # the Fig. 4 laws without thresholds
SAMPLED = ("engine=inproc",)  # the rig's channel in the in-process loop (the CAN path's ticks.csv, byte for byte)


@dataclass(frozen=True)
class Targets:
    energy_J: dict = field(default_factory=lambda: {"tj": 153.0, "mtj": 156.0, "mb1": 153.0, "mb2": 154.0})
    ratio: float = 5.0
    peak_ratio: float = 1.0  # MTJ's peak over the others' mean ("about the same")
    mtj_better_than_mb2: bool = True  # the one-sided statement; off for numbers that do not make it
    track_from: float = rd.TRACK_FROM_S
    sigma_energy: float = 0.01
    sigma_ratio: float = 0.25
    sigma_peak: float = 0.25


PAPER = Targets()


def _tracking_curve(t: np.ndarray, err: np.ndarray, start: float) -> np.ndarray:
    """RMS of err over start ≤ t < T for T = t_n, n = 0 … rows (nan where the window is empty)."""
    sq = np.where(t >= start - 1e-9, err**2, 0.0)
    count = np.concatenate([[0], np.cumsum(t >= start - 1e-9)])
    total = np.concatenate([[0.0], np.cumsum(sq)])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(total / np.where(count > 0, count, np.nan))


def residual_curves(series: dict, targets: Targets) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(T, {name: residual at each T}) for one grid point: `series` holds each Fig. 4 law's run
    (``t``, ``err``, ``energy`` at each row and ``peak``); T runs over the rows the runs share."""
    rows = min(len(s["t"]) for s in series.values())
    dt = series["tj"]["t"][1] - series["tj"]["t"][0]
    n = np.arange(rows + 1)
    durations = n * dt
    out: dict[str, np.ndarray] = {}
    for law, paper in targets.energy_J.items():
        energy = np.asarray(series[law]["energy"][: rows + 1], dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[f"energy_{law}"] = np.log(energy / paper) / targets.sigma_energy
    track = {law: _tracking_curve(np.asarray(series[law]["t"][:rows]), np.asarray(series[law]["err"][:rows]),
                                  targets.track_from) for law in ("tj", "mtj", "mb2")}
    with np.errstate(invalid="ignore", divide="ignore"):
        out["ratio"] = np.log(track["tj"] / track["mtj"] / targets.ratio) / targets.sigma_ratio
        if targets.mtj_better_than_mb2:
            out["mtj_vs_mb2"] = np.maximum(0.0, np.log(track["mtj"] / track["mb2"])) / targets.sigma_ratio
    others = np.mean([series[law]["peak"] for law in FIXED])
    out["peak_mtj"] = np.full(rows + 1, math.log(series["mtj"]["peak"] / others / targets.peak_ratio)
                              / targets.sigma_peak)
    return durations, out


def point_cost(series: dict | None, targets: Targets, t_min: float = T_MIN) -> dict:
    """The best duration of one grid point: {T, cost, residuals} (cost inf when a run is missing)."""
    if series is None or any(s is None for s in series.values()):
        return {"T": None, "cost": math.inf, "residuals": {}}
    durations, res = residual_curves(series, targets)
    cost = np.sum([r**2 for r in res.values()], axis=0)
    cost = np.where(np.isfinite(cost) & (durations >= t_min - 1e-9), cost, np.inf)
    i = int(np.argmin(cost))
    if not np.isfinite(cost[i]):
        return {"T": None, "cost": math.inf, "residuals": {}}
    near = durations[cost <= cost[i] + 1.0]
    return {"T": float(durations[i]), "cost": float(cost[i]),
            "residuals": {k: float(v[i]) for k, v in res.items()},
            "T_range": [float(near.min()), float(near.max())], "cost_curve": (durations, cost)}


def fit(points: list[dict], targets: Targets = PAPER, t_min: float = T_MIN) -> dict:
    """points: [{reading, e_max, edot_max, series: {law: series or None}}]. The best point, its residuals,
    each point's best cost, and the sharpness (profiles along each parameter, the Δcost ≤ 1 set)."""
    table = []
    curves = {}
    for p in points:
        c = point_cost(p["series"], targets, t_min)
        key = (p["reading"], p["e_max"], p["edot_max"])
        if "cost_curve" in c:
            curves[key] = c.pop("cost_curve")
        table.append({"reading": p["reading"], "e_max": p["e_max"], "edot_max": p["edot_max"], **c,
                      **({"note": p["note"]} if p.get("note") else {})})
    finite = [r for r in table if math.isfinite(r["cost"])]
    if not finite:
        return {"best": None, "table": table, "reason": "no grid point has every run complete"}
    best = min(finite, key=lambda r: r["cost"])
    near = [r for r in finite if r["cost"] <= best["cost"] + 1.0]
    profiles = {}
    for name in ("reading", "e_max", "edot_max"):
        values = sorted({r[name] for r in table}, key=str if name == "reading" else float)
        profiles[name] = {str(v): min((r["cost"] for r in table if r[name] == v), default=math.inf) for v in values}
    sharp = {"within_1": [{k: r[k] for k in ("reading", "e_max", "edot_max", "T", "cost")} for r in near],
             "readings": sorted({r["reading"] for r in near}),
             "e_max": [min(r["e_max"] for r in near), max(r["e_max"] for r in near)],
             "edot_max": [min(r["edot_max"] for r in near), max(r["edot_max"] for r in near)],
             "T": [min(r["T_range"][0] for r in near), max(r["T_range"][1] for r in near)]}
    key = (best["reading"], best["e_max"], best["edot_max"])
    return {"best": best, "table": table, "profiles": profiles, "sharpness": sharp,
            "best_cost_curve": {"T": curves[key][0].tolist(), "cost": np.where(np.isfinite(curves[key][1]),
                                                                                 curves[key][1], -1).tolist()}}


# -- the runs ------------------------------------------------------------------------------------------


def _job(reading: str, out: Path, sets: tuple[str, ...], duration: float, steps: tuple[float, ...]):
    if reading == "sampled":
        return rd.Job(str(out), (*SAMPLED, *sets), duration, series=True)
    return rd.Ladder(str(out), (*rd.CONTINUOUS, *sets), duration, steps, series=True)


def _execute(job) -> dict:
    return rd.run_job(job) if isinstance(job, rd.Job) else rd.ladder(job)


def identify(out: Path, *, grid: dict = GRID, readings_: tuple[str, ...] = READINGS, targets: Targets = PAPER,
             duration: float = T_MAX, t_min: float = T_MIN, steps: tuple[float, ...] = rd.STEPS,
             workers: int = 1, cases: dict | None = None, extra_points: list[dict] | None = None,
             runner: CaseRunner | None = None) -> dict:
    """Runs the grid (Fig. 4's cases, MTJ at every (e_max, ė_max), the others once per reading) and fits."""
    cases = cases or CASES["fig4"]
    jobs, keys = [], []
    for reading in readings_:
        for law in FIXED:
            jobs.append(_job(reading, out / reading / law, cases[law], duration, steps))
            keys.append((reading, law, None, None))
        for e, ed in itertools.product(grid["e_max"], grid["edot_max"]):
            sets = (*cases["mtj"], f"controller.e_max={e:g}", f"controller.edot_max={ed:g}")
            jobs.append(_job(reading, out / reading / f"mtj_e{e:g}_ed{ed:g}", sets, duration, steps))
            keys.append((reading, "mtj", e, ed))
    done = rd.pool_map(_execute, jobs, workers, runner, "identification")
    runs: dict = {}
    for key, s in zip(keys, done, strict=True):
        runs[key] = s
    points = []
    for reading in readings_:
        fixed = {law: runs[(reading, law, None, None)] for law in FIXED}
        for e, ed in itertools.product(grid["e_max"], grid["edot_max"]):
            mtj = runs[(reading, "mtj", e, ed)]
            series = {law: (s["series"] if not s.get("partial") else None) for law, s in {**fixed, "mtj": mtj}.items()}
            note = [f"{law}: {s.get('failure', 'did not complete')}" for law, s in {**fixed, "mtj": mtj}.items()
                    if s.get("partial")]
            if reading == "continuous":
                note += [f"{law}: not converged at {s['substep'] * 1e3:g} ms"
                         for law, s in {**fixed, "mtj": mtj}.items() if not s.get("partial") and not s.get("converged")]
            points.append({"reading": reading, "e_max": e, "edot_max": ed, "series": series, "note": "; ".join(note)})
    for p in extra_points or []:
        points.append(p)
    result = fit(points, targets, t_min)
    result["grid"] = {k: list(v) for k, v in grid.items()}
    result["duration_max_s"] = duration
    result["_summaries"] = runs  # the runs themselves, series included (not written to JSON)
    result["runs"] = {f"{r}/{law}" + ("" if e is None else f"/e{e:g}/ed{ed:g}"):
                      {k: s.get(k) for k in ("energy_J", "rms_error_tracking_m", "peak_tau", "substep", "converged",
                                             "partial", "k_mean")}
                      for (r, law, e, ed), s in runs.items()}
    return result
