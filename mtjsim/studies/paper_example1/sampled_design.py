"""What to do on a real 10 ms controller: where sampled MTJ is stable and still beats TJ, and a variant
that keeps MTJ's benefit when sampled — from the linear analysis and measured in runs.

Sampled at Δt, MTJ with constant k is F_n = Kp e_n + Kd ė_n + k F_{n−1}: with k = 1 a discrete integrator
of the PD force, unstable for every gain and mass (spectral radius 1 + Δt·Kp/(2Kd) on a mass); it is
stable for k below a boundary k_b(Δt·Kp/Kd) ≈ 1 − Δt·Kp/Kd (:func:`controller.analysis.k_boundary`,
here on the arm linearised at its initial configuration). Two variants are measured against TJ:

- a **leaky memory**: k constant below k_b (``k_mode = "one"``, ``k_scale = k``), F a leaky sum of the PD
  force, and the same with the paper's thresholds (``k_scale`` times eq. 15b);
- **eq. (12a)'s acceleration term**: the bracket gains ë ≈ (ė_n − ė_{n−1})/Δt, which moves the loop's
  poles inside the unit circle at k = 1 (``accel_term``).

"Stable": the run completes, ends within 5 cm of the path, and its RMS error and peak torque over the
last third of the run are at most 1.5 times those over the middle third; for a constant k (leaky, and the
acceleration term) the linearised sampled loop's spectral radius must also be below 1 (a slow growth, as
at k = 1, need not show within a run). "Better than TJ" is measured two ways: a tracking error (RMS |e|
over t ≥ 5 s) at least 1.25 times lower than TJ's with the same gains (k = 0: what the memory adds), and
than every TJ that is stable at 10 ms with a torque peak no larger (the paper's fair comparison: equal
peaks). All runs are the rig's sampled loop (in-process, the CAN path's channel, ``ticks.csv`` identical
to a run over the bus), Fig. 4's trajectory, ω = 1 rad/s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller import analysis as an
from controller.law import LinearForm
from controller.laws import LAWS
from mtjsim.engine.plan import load_scenario, plant_spec
from mtjsim.studies.analyze import linear_law, linearise, operating_point
from mtjsim.studies.kit import CaseRunner
from mtjsim.studies.paper_example1 import readings as rd

DT = 0.01
KD = 60.0  # Table II's MTJ damping; Kp follows from the ratio Δt·Kp/Kd
RATIOS = (0.0025, 0.005, 0.01, 0.02)  # Δt·Kp/Kd (Table II: 0.005)
K_VALUES = (0.5, 0.8, 0.9, 0.95, 0.98, 0.99, 0.994, 1.0)
THRESHOLDS = (0.01, 0.1, 1.0, 10.0, 1000.0)  # e_max = ė_max
TJ_SCALES = (1, 2, 3, 4, 5)  # TJ at scale × (30, 60); 5 is Table II's TJ (150, 300)
SAMPLED = ("engine=inproc", "trajectory.omega=1")
FINAL_ERROR_LIMIT = 0.05  # m: a run that ends further than this from the path did not track
GROWTH_LIMIT = 1.5  # a run whose RMS error or peak torque over its last third exceeds this × its middle third's
BETTER = 1.25  # "beats TJ": a tracking error at least this many times smaller


def gains(ratio: float) -> tuple[float, float]:
    return ratio * KD / DT, KD


def _mtj_sets(ratio: float, *extra: str) -> tuple[str, ...]:
    kp, kd = gains(ratio)
    return (*SAMPLED, "controller.law=mtj", f"controller.kp={kp:g}", f"controller.kd={kd:g}", *extra)


def linear_map(ratios=RATIOS) -> list[dict]:
    """Per Δt·Kp/Kd: the sampled loop's k boundary, and its spectral radius with the acceleration term at
    k = 1 and without at k = 1 (the arm linearised at its initial configuration)."""
    rows = []
    for ratio in ratios:
        kp, kd = gains(ratio)
        s = load_scenario(rd.SCENARIO, ["controller.law=mtj", f"controller.kp={kp:g}", f"controller.kd={kd:g}"])
        spec = plant_spec(s, build=False)
        minv, m_hat, _, _ = linearise(s, spec, operating_point(s, spec))
        law = linear_law(s, m_hat)
        accel = linear_law(load_scenario(rd.SCENARIO, [*s.overrides, "controller.accel_term=true"]), m_hat)
        rows.append({"ratio": ratio, "kp": kp, "kd": kd, "k_boundary": an.k_boundary(minv, law, DT),
                     "rho_k1": an.spectral_radius(an.closed_loop(minv, law.replace(k=1.0), DT)),
                     "rho_accel_k1": an.spectral_radius(an.closed_loop(minv, accel.replace(k=1.0), DT)),
                     "paper_condition": ratio < 2})
    return rows


def _variants() -> list[tuple[str, dict, tuple[str, ...]]]:
    """(name, description, sets) of every run of the study."""
    out = []
    for scale in TJ_SCALES:
        out.append((f"tj_x{scale}", {"law": "tj", "kp": 30 * scale, "kd": 60 * scale},
                    (*SAMPLED, "controller.law=tj", f"controller.kp={30 * scale}", f"controller.kd={60 * scale}")))
    for ratio in RATIOS:
        kp, kd = gains(ratio)
        out.append((f"tj_r{ratio:g}", {"law": "tj", "kp": kp, "kd": kd, "ratio": ratio},
                    (*SAMPLED, "controller.law=tj", f"controller.kp={kp:g}", f"controller.kd={kd:g}")))
        for k in K_VALUES:
            out.append((f"leaky_r{ratio:g}_k{k:g}", {"law": "mtj", "variant": "leaky", "k": k, "ratio": ratio,
                                                     "kp": kp, "kd": kd},
                        _mtj_sets(ratio, "controller.k_mode=one", f"controller.k_scale={k:g}")))
        out.append((f"accel_r{ratio:g}", {"law": "mtj", "variant": "accel", "ratio": ratio, "kp": kp, "kd": kd},
                    _mtj_sets(ratio, "controller.accel_term=true")))
    for e in THRESHOLDS:
        out.append((f"thresholds_{e:g}", {"law": "mtj", "variant": "thresholds", "e_max": e, "ratio": 0.005},
                    _mtj_sets(0.005, f"controller.e_max={e:g}", f"controller.edot_max={e:g}")))
    out.append(("thresholds_leaky", {"law": "mtj", "variant": "thresholds × 0.99", "e_max": 1000.0, "ratio": 0.005,
                                     "k_scale": 0.99},
                _mtj_sets(0.005, "controller.k_scale=0.99")))
    return out


def _stable_run(s: dict) -> bool:
    """Measured: the run completed, ended near the path, and neither its error nor its torque is growing."""
    if s.get("partial") or s.get("final_error_m") is None or s["final_error_m"] >= FINAL_ERROR_LIMIT:
        return False
    t, err = np.asarray(s["series"]["t"]), np.asarray(s["series"]["err"])
    peak = np.asarray(s["series"]["peak_rows"]).max(axis=1)
    third = t[-1] / 3
    middle, last = (t >= third) & (t < 2 * third), t >= 2 * third
    err_ok = np.sqrt(np.mean(err[last] ** 2)) <= GROWTH_LIMIT * np.sqrt(np.mean(err[middle] ** 2))
    return bool(err_ok and peak[last].max() <= GROWTH_LIMIT * peak[middle].max())


def _linear_radius(info: dict, minv: np.ndarray) -> float | None:
    """The linearised sampled loop's spectral radius for a constant-k variant (None for k of eq. 15b)."""
    if info.get("variant") == "leaky":
        k, accel = info["k"], False
    elif info.get("variant") == "accel":
        k, accel = 1.0, True
    else:
        return None
    mtj = LAWS["mtj"]
    form = LinearForm(mtj, np.full(2, info["kp"]), np.full(2, info["kd"]), mtj.Options(accel_term=accel), k=k)
    return an.spectral_radius(an.closed_loop(minv, form, DT))


def _arm_minv() -> np.ndarray:
    s = load_scenario(rd.SCENARIO)
    spec = plant_spec(s, build=False)
    return linearise(s, spec, operating_point(s, spec))[0]


def study(out: Path, duration: float = 20.0, workers: int = 1, runner: CaseRunner | None = None) -> dict:
    if duration < 2 * rd.TRACK_FROM_S:
        raise ValueError(f"the 10 ms study compares tracking errors over t ≥ {rd.TRACK_FROM_S:g} s: needs runs of at "
                         f"least {2 * rd.TRACK_FROM_S:g} s, got {duration:g}")
    variants = _variants()
    jobs = [rd.Job(str(out / name), sets, duration, series=True) for name, _, sets in variants]
    done = rd.pool_map(rd.run_job, jobs, workers, runner, "10 ms controller study")
    runs = {}
    minv = _arm_minv()
    for (name, info, _), s in zip(variants, done, strict=True):
        rho = _linear_radius(info, minv)
        measured = _stable_run(s)
        runs[name] = {**info, "stable": measured and (rho is None or rho < 1), "stable_run": measured,
                      "linear_spectral_radius": rho, **{k: s.get(k) for k in (
            "rms_error_tracking_m", "rms_error_steady_m", "final_error_m", "energy_J", "peak_tau", "k_mean",
            "cmd_clipped_ticks", "partial", "failure")}}
        runs[name]["peak"] = max(s["peak_tau"]) if s.get("peak_tau") else None
    frontier = sorted(((r["peak"], r["rms_error_tracking_m"], n) for n, r in runs.items()
                       if r["law"] == "tj" and r["stable"]), key=lambda x: x[0])
    for r in runs.values():
        if r["law"] != "mtj":
            continue
        same = runs.get(f"tj_r{r['ratio']:g}")
        r["beats_tj_same_gains"] = bool(r["stable"] and same and same["stable"]
                                        and BETTER * r["rms_error_tracking_m"] < same["rms_error_tracking_m"])
        if same and same["stable"] and r["stable"]:
            r["gain_over_tj_same_gains"] = same["rms_error_tracking_m"] / r["rms_error_tracking_m"]
        rivals = [(e, n) for p, e, n in frontier if r["peak"] is not None and p <= r["peak"] * 1.0001]
        best = min(rivals, default=None)
        r["best_tj_at_peak"] = None if best is None else {"run": best[1], "rms_error_tracking_m": best[0]}
        r["beats_tj_at_peak"] = bool(r["stable"] and (best is None or BETTER * r["rms_error_tracking_m"] < best[0]))
    return {"linear": linear_map(), "runs": runs, "tj_frontier": [{"peak": p, "rms_error_tracking_m": e, "run": n}
                                                                 for p, e, n in frontier],
            "ranges": _ranges(runs), "duration_s": duration}


def _ranges(runs: dict) -> dict:
    """Per ratio: the constant k for which the leaky memory is stable and beats TJ (both ways)."""
    out = {}
    for ratio in RATIOS:
        leaky = [r for r in runs.values() if r.get("variant") == "leaky" and r["ratio"] == ratio]
        good = [r["k"] for r in leaky if r["beats_tj_same_gains"] and r["beats_tj_at_peak"]]
        stable = [r["k"] for r in leaky if r["stable"]]
        out[f"{ratio:g}"] = {"k_good": [min(good), max(good)] if good else None, "k_stable": sorted(stable)}
    return out


def headline(d: dict) -> list[str]:
    """The study's findings as sentences (for the report and the README)."""
    lines = []
    lin = {r["ratio"]: r for r in d["linear"]}
    runs = d["runs"]
    paper = lin.get(0.005)
    if paper:
        lines.append(f"At Table II's Δt·Kp/Kd = 0.005 the sampled MTJ loop is stable only for a constant k < "
                     f"{paper['k_boundary']:.4f} (spectral radius {paper['rho_k1']:.5f} at k = 1); with eq. (12a)'s "
                     f"acceleration term it is stable at k = 1 (spectral radius {paper['rho_accel_k1']:.5f}).")
    for ratio, rng in d["ranges"].items():
        if rng["k_good"]:
            lines.append(f"Δt·Kp/Kd = {ratio}: a leaky memory k ∈ [{rng['k_good'][0]:g}, {rng['k_good'][1]:g}] "
                         f"(of {', '.join(f'{k:g}' for k in K_VALUES)}) is stable and beats TJ both ways; k_b = "
                         f"{lin[float(ratio)]['k_boundary']:.4f}.")
        else:
            lines.append(f"Δt·Kp/Kd = {ratio}: no tried constant k is stable and better than TJ both ways "
                         f"(stable: {', '.join(f'{k:g}' for k in rng['k_stable']) or 'none'}).")
    good = [r["e_max"] for r in runs.values() if r.get("variant") == "thresholds" and r["beats_tj_same_gains"]
            and r["beats_tj_at_peak"]]
    lines.append(f"With eq. (15b) at Table II's gains, e_max = ė_max ∈ {{{', '.join(f'{e:g}' for e in good)}}} (of "
                 f"{', '.join(f'{e:g}' for e in THRESHOLDS)}) is stable and beats TJ both ways: the errors keep k "
                 "below 1 by enough" if good else "With eq. (15b) no tried threshold is stable and better than TJ.")
    acc = runs.get("accel_r0.005")
    tj = runs.get("tj_r0.005")
    if acc and tj:
        lines.append(f"Eq. (12a)'s acceleration term at Table II's gains, thresholds 1000: tracking RMS "
                     f"{_mm(acc['rms_error_tracking_m'])} mm against TJ's {_mm(tj['rms_error_tracking_m'])} mm with "
                     f"the same gains, peak {acc['peak'] or 0:.1f} N·m, {acc['energy_J'] or 0:.1f} J "
                     f"({'stable' if acc['stable'] else 'NOT stable'}).")
    best_tj = min((f for f in d["tj_frontier"]), key=lambda f: f["rms_error_tracking_m"], default=None)
    if best_tj:
        lines.append(f"The best TJ stable at 10 ms ({best_tj['run']}) tracks to {_mm(best_tj['rms_error_tracking_m'])} "
                     f"mm with a {best_tj['peak']:.1f} N·m peak.")
    return lines


def _mm(v: float | None) -> str:
    return "–" if v is None else f"{v * 1e3:.2f}"  # hundredths of a millimetre: the study's differences


def recommended(d: dict) -> dict:
    """The study's answer in numbers (for example1.json)."""
    runs = d["runs"]
    return {"leaky_k_ranges": d["ranges"],
            "accel_term": {n: {k: r[k] for k in ("stable", "rms_error_tracking_m", "beats_tj_same_gains",
                                                  "beats_tj_at_peak", "peak", "energy_J")}
                           for n, r in runs.items() if r.get("variant") == "accel"},
            "k_boundary": {f"{r['ratio']:g}": r["k_boundary"] for r in d["linear"]},
            "ratio_note": "Δt·Kp/Kd with Kd = 60 and Δt = 10 ms"}

