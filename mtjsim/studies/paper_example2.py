"""``mtjsim paper example2``: the paper's Example 2, the 14-DOF free-flyer capturing a drifting object,
reproduced through the real co-simulation path.

TJ, MB (computed torque with its model's masses and inertias 5 % off) and MTJ with Table III's gains
each run the whole manoeuvre (``mtjsim/scenarios/example2.toml``) as two processes over the default bus,
lockstep, at the paper's 10 ms. The claims table is computed from those runs (:func:`claims`, a pure
function of each run's :func:`metrics`); the same claims are evaluated on evidence runs at dt = 1 ms
(in-process, the same channel), beside the linear analysis of each law at the manoeuvre's start
(spectral radius of the sampled loop, MTJ's k boundary), what the planned manoeuvre needs of each
actuator (the rule the limits follow) and cond(J) along every run. Where a claim does not hold the
report says why, from these figures. Writes example2.json, example2.md, example2.html and the figures.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from controller import analysis as an
from controller.capture import EE1
from mtjsim import scenarios
from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan, make_reference, plant_spec, truth_model
from mtjsim.engine.report import markdown_to_html, md_row, mm, save_figure
from mtjsim.engine.results import read_ticks
from mtjsim.studies.analyze import linear_law, linearise, operating_point

SCENARIO = scenarios.path("example2")
TJ_KP = [300.0] * 3 + [200.0] * 9 + [100.0] * 2  # Table III
CASES: dict[str, tuple[str, ...]] = {
    "tj": ("controller.law=tj", f"controller.kp={TJ_KP}", f"controller.kd={[2 * k for k in TJ_KP]}"),
    "mb": ("controller.law=ct",),  # the scenario's Table III MB/MTJ gains and 5 % model error
    "mtj": ("controller.law=mtj",),
}
LABELS = {"tj": "TJ", "mb": "MB", "mtj": "MTJ"}
PANELS = {"tj": "(a) TJ", "mb": "(b) MB", "mtj": "(c) MTJ"}  # the paper's Figs. 6 and 7
# The readings: the paper's 10 ms over the bus (the runs the claims are about), and evidence runs at
# 1 ms in-process, through the same channel, on an ideal channel (no quantisation), and also without
# actuator limits: each removes one thing the 10 ms runs have, so that a claim's failure can be traced.
EVIDENCE = {
    "1ms": ("dt = 1 ms, in-process", ("engine=inproc",)),
    "1ms_ideal": ("dt = 1 ms, ideal channel", ("engine=inproc", "bus.ideal=true")),
    "1ms_ideal_unlimited": ("dt = 1 ms, ideal channel, no limits", ("engine=inproc", "bus.ideal=true",
                                                                    "actuators.tau_max=inf")),
}
THRUSTERS, TORQUES, JOINTS = slice(0, 3), slice(3, 6), slice(6, 14)
COND_EVERY = 10  # cond(J) from every 10th tick's true state


@dataclass(frozen=True)
class Options:
    duration: float | None = None  # None: the scenario's (80 s)
    interface: str = "auto"
    evidence: bool = True  # the dt = 1 ms runs (EVIDENCE)
    fine_dt: float = 0.001


def _transport(interface: str) -> str:
    return "engine=inproc" if interface == "inproc" else f"bus.interface={interface}"


def _scenario(sets: tuple[str, ...] = ()):
    return load_scenario(SCENARIO, list(sets))


def _run(out: Path, sets: tuple[str, ...]) -> dict:
    r = run(make_plan(_scenario(sets)), out, plots=False)
    if r.interrupted:
        raise KeyboardInterrupt(f"interrupted in {out}: partial results there")
    return r.summary


def completed(summary: dict) -> bool:
    return not summary.get("partial")


# -- what a run shows ----------------------------------------------------------------------------------


def _segment_max(values: np.ndarray, t: np.ndarray, lo: float, hi: float) -> float | None:
    sel = (t >= lo) & (t < hi)
    return float(values[sel].max()) if sel.any() else None


def _segment_mean(values: np.ndarray, t: np.ndarray, lo: float, hi: float) -> float | None:
    sel = (t >= lo) & (t < hi)
    return float(values[sel].mean()) if sel.any() else None


def saturation(cmd: np.ndarray, limit: np.ndarray, t: np.ndarray, t_switch: float) -> dict:
    """Per actuator: ticks whose command was beyond the limit (saturated: the applied value clipped to it;
    in a run without limits, what the real actuators could not have done), the first such time, the
    peak command, and its peak from the switch on."""
    over = np.abs(cmd) > limit
    first = [float(t[np.argmax(col)]) if col.any() else None for col in over.T]
    after = t >= t_switch
    return {"ticks": over.sum(axis=0).tolist(), "first_t": first, "peak_cmd": np.abs(cmd).max(axis=0).tolist(),
            "peak_cmd_after_switch": np.abs(cmd[after]).max(axis=0).tolist() if after.any() else None,
            "fraction": float(over.any(axis=1).mean())}


def metrics(ticks: dict, *, t_switch: float, reach_time: float, accel_end: float, limits: np.ndarray,
            duration: float, cond: np.ndarray | None = None) -> dict:
    """The figures every claim is computed from (a pure function of one run's ticks)."""
    t = ticks["t"]
    e1 = np.column_stack([ticks[f"e[{i}]"] for i in range(EE1.start + 1, EE1.stop + 1)])
    err = np.linalg.norm(e1, axis=1)
    cmd = np.column_stack([ticks[f"tau_cmd[{i}]"] for i in range(1, 15)])
    k_base = np.column_stack([ticks[f"k[{i}]"] for i in (1, 2, 3)]).mean(axis=1)
    base_err = np.linalg.norm(np.column_stack([ticks[f"e[{i}]"] for i in (1, 2, 3)]), axis=1)
    out = {
        "ee1_rms_m": float(np.sqrt(np.mean(err**2))),
        "ee1_max_m": float(err.max()),
        "ee1_max_accelerating_m": _segment_max(err, t, 0.0, accel_end),
        "ee1_max_before_switch_m": _segment_max(err, t, accel_end, t_switch),
        "ee1_max_just_before_switch_m": _segment_max(err, t, t_switch - 5.0, t_switch),
        "ee1_peak_after_switch_m": _segment_max(err, t, t_switch, t_switch + reach_time + 5.0),
        "ee1_final_m": _segment_mean(err, t, duration - 2.0, duration + 1.0),
        "thrusters": saturation(cmd[:, THRUSTERS], limits[THRUSTERS], t, t_switch),
        "torques": saturation(cmd[:, TORQUES], limits[TORQUES], t, t_switch),
        "joints": saturation(cmd[:, JOINTS], limits[JOINTS], t, t_switch),
        "k_base_first_10s": _segment_mean(k_base, t, 0.0, 10.0),
        "k_base_last_10s": _segment_mean(k_base, t, duration - 10.0, duration + 1.0),
        "base_err_first_10s_m": _segment_mean(base_err, t, 0.0, 10.0),
        "base_err_last_10s_m": _segment_mean(base_err, t, duration - 10.0, duration + 1.0),
        "t_switch": t_switch,
    }
    if cond is not None:
        out["cond_J_max"] = float(cond.max())
    return out


def _cond_along(s, folder: Path) -> np.ndarray:
    spec = plant_spec(s, build=False)
    model = truth_model(s, spec)
    t = read_ticks(folder / "ticks.csv")
    q = np.column_stack([t[f"q[{i}]"] for i in range(1, spec.nq + 1)])
    qd = np.zeros(spec.nv)
    return np.array([np.linalg.cond(model.evaluate(q[n], qd).J) for n in range(0, len(q), COND_EVERY)])


# -- the claims ------------------------------------------------------------------------------------------


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def claims(m: dict) -> list[dict]:
    """The paper's statements about Example 2 against one reading's runs (`m`: law → metrics)."""
    def get(law: str, key: str):
        return m.get(law, {}).get(key)

    def claim(cid: str, statement: str, measured, unit: str, holds, criterion: str, **extra) -> dict:
        return {"id": cid, "statement": statement, "measured": measured, "unit": unit,
                "holds": None if holds is None else bool(holds), "criterion": criterion, **extra}

    out = []
    r = _ratio(get("tj", "ee1_rms_m"), get("mtj", "ee1_rms_m"))
    out.append(claim("fig6_ratio", "Fig. 6: TJ's errors almost 50 times those of MTJ (first end effector)", r,
                     "TJ/MTJ RMS |e₁|", None if r is None else 25 <= r <= 100, "25 ≤ ratio ≤ 100"))
    r = _ratio(get("tj", "ee1_max_accelerating_m"), get("tj", "ee1_max_before_switch_m"))
    out.append(claim("fig6_tj_start", "Fig. 6: TJ's errors are highest at the beginning, when the system accelerates",
                     r, "TJ max |e₁| accelerating / later before the switch", None if r is None else r > 1,
                     "ratio > 1"))
    rows = {law: _ratio(get(law, "ee1_peak_after_switch_m"), get(law, "ee1_max_just_before_switch_m")) for law in m}
    vals = [v for v in rows.values() if v is not None]
    out.append(claim("switch_transient", "t ≈ 58 s: errors appear when the arms start moving (coupling and the "
                     "switch from joint to task space)", rows, "peak |e₁| after the switch / max in the 5 s before",
                     None if len(vals) < len(m) else all(v > 2 for v in vals), "> 2 for every law"))
    rows = {law: _ratio(get(law, "ee1_final_m"), get(law, "ee1_peak_after_switch_m")) for law in m}
    vals = [v for v in rows.values() if v is not None]
    out.append(claim("errors_vanish", "the errors eventually vanish in all three algorithms", rows,
                     "mean |e₁| over the last 2 s / peak after the switch",
                     None if len(vals) < len(m) else all(v < 0.1 for v in vals), "< 0.1 for every law"))
    peaks = {law: max(get(law, "thrusters")["peak_cmd"]) for law in m if get(law, "thrusters")}
    r = _ratio(peaks.get("mb"), peaks.get("tj"))
    out.append(claim("fig7_peaks", "Fig. 7: the peak thruster forces of TJ and MB are about the same", r,
                     "MB/TJ peak commanded thrust", None if r is None else 0.5 <= r <= 2.0, "0.5 ≤ ratio ≤ 2",
                     peaks=peaks))
    sat = {law: sum(get(law, "thrusters")["ticks"]) for law in m if get(law, "thrusters")}
    out.append(claim("fig7_mtj_saturates", "Fig. 7: MTJ's thruster forces reach the actuator limits", sat.get("mtj"),
                     "MTJ ticks with a thruster command beyond its limit",
                     None if "mtj" not in sat else sat["mtj"] > 0, "> 0"))
    tj_mb = {law: sat[law] for law in ("tj", "mb") if law in sat}
    out.append(claim("fig7_tj_mb_within", "Fig. 7 (implied): TJ's and MB's thruster forces stay within the limits",
                     tj_mb, "ticks with a thruster command beyond its limit",
                     None if len(tj_mb) < 2 else not any(tj_mb.values()), "0 for both"))
    first = {}
    for law in m:
        tq = get(law, "torques")
        if tq:
            first[law] = tq["first_t"][0]
    t_s = next((get(law, "t_switch") for law in m), math.nan)
    ok = len(first) == len(m) and all(v is not None and t_s - 2.0 <= v <= t_s + 10.0 for v in first.values())
    out.append(claim("fig7_torque", "Fig. 7: in all three the first base torque component reaches its limit, "
                     "from t ≈ 58 s (the arms' reaction)", first, "first time τ₄'s command is beyond its limit, s", ok,
                     f"within [t_s − 2, t_s + 10] s for every law (t_s = {t_s:.1f} s)"))
    kb, ke = get("mtj", "k_base_first_10s"), get("mtj", "k_base_last_10s")
    out.append(claim("mtj_k", "MTJ: the regulating factor of the base position is close to zero at the beginning "
                     "and almost one at the end", None if kb is None else {"first_10s": kb, "last_10s": ke},
                     "mean k of the base position", None if kb is None else (kb < 0.3 and ke > 0.8),
                     "first 10 s < 0.3 and last 10 s > 0.8"))
    return out


# -- evidence ------------------------------------------------------------------------------------------------


def linear_analysis(dts: tuple[float, ...]) -> dict:
    """Each law at the manoeuvre's start (the initial configuration, at rest): the sampled loop's
    spectral radius at each dt, MTJ's k boundary, and dt·λ_max(Kd M⁻¹) (≥ about 2: a PD loop sampled
    at dt is unstable)."""
    out: dict = {}
    for law, sets in CASES.items():
        s = _scenario(("engine=inproc", *sets))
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
            if lin.k is not None:
                entry[key]["k_boundary"] = an.k_boundary(minv, lin, dt)
        out[law] = entry
    return out


def plan_needs(out: Path, duration: float) -> dict:
    """The planned manoeuvre's needs of each actuator (over its first `duration` s): computed torque with
    the exact model on an ideal channel follows the reference exactly, so its commands are the inverse
    dynamics along it (low gains, which the exact feed-forward leaves nothing to do, keep its 10 ms loop
    stable)."""
    s = _scenario(("engine=inproc", "controller.law=ct", "controller.model_error=0", "bus.ideal=true",
                   "controller.kp=1", "controller.kd=2", "actuators.tau_max=inf", f"timing.duration={duration}"))
    r = run(make_plan(s), out, plots=False)
    t = read_ticks(out / "ticks.csv")
    cmd = np.abs(np.column_stack([t[f"tau_cmd[{i}]"] for i in range(1, 15)]))
    ref = make_reference(s)
    before = t["t"] < ref.t_switch
    return {"peak": cmd.max(axis=0).tolist(), "peak_before_switch": cmd[before].max(axis=0).tolist(),
            "peak_after_switch": cmd[~before].max(axis=0).tolist() if (~before).any() else None,
            "tracking_max_m": r.summary["max_error_m"]}


# -- the study ---------------------------------------------------------------------------------------------


def reproduce(out: Path, opts: Options = Options()) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    base = _scenario()
    duration = opts.duration or base.timing.duration
    ref = make_reference(base)
    limits = np.array(base.actuators.tau_max)
    common = {"t_switch": ref.t_switch, "reach_time": base.trajectory.reach_time,
              "accel_end": 0.5 * base.trajectory.base_move_time, "limits": limits, "duration": duration}
    where = "in-process" if opts.interface == "inproc" else "over the bus"
    readings = {"10ms": (f"dt = {base.timing.dt * 1e3:g} ms, {where}", base.timing.dt, (_transport(opts.interface),))}
    if opts.evidence:
        for name, (label, sets) in EVIDENCE.items():
            readings[name] = (label.replace("1 ms", f"{opts.fine_dt * 1e3:g} ms"), opts.fine_dt,
                              (*sets, f"timing.dt={opts.fine_dt}"))
    results: dict = {"duration_s": duration, "interface_requested": opts.interface, "t_switch": ref.t_switch,
                     "limits": limits.tolist(), "readings": {}, "incomplete": []}
    for reading, (label, dt, sets) in readings.items():
        block: dict = {"label": label, "dt": dt, "summaries": {}, "metrics": {}}
        for law, law_sets in CASES.items():
            folder = out / "runs" / reading / law
            full = (*sets, *law_sets, f"timing.duration={duration}")
            summary = _run(folder, full)
            block["summaries"][law] = _short(summary)
            if not completed(summary):
                results["incomplete"].append(f"{reading} {LABELS[law]}: {summary.get('failure')}")
                continue
            cond = _cond_along(_scenario(full), folder)
            block["metrics"][law] = metrics(read_ticks(folder / "ticks.csv"), cond=cond, **common)
        block["claims"] = claims(block["metrics"])
        results["readings"][reading] = block
    dts = (base.timing.dt, opts.fine_dt) if opts.evidence else (base.timing.dt,)
    results["linear"] = linear_analysis(dts)
    results["plan_needs"] = plan_needs(out / "runs" / "plan_needs", duration)
    for block in results["readings"].values():
        block["diagnosis"] = diagnosis(block, results["linear"])
        for c in block["claims"]:
            if c["holds"] is False:
                c["why"] = _why(c, block, results)
    plots = _figures(out, results)
    (out / "example2.json").write_text(json.dumps(results, indent=2, default=_json) + "\n")
    _report(out, results, plots)
    return results


def _json(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(type(v))


def _short(s: dict) -> dict:
    keys = ("ticks", "sim_s", "wall_s", "real_time_factor", "rms_error_m", "max_error_m", "partial", "failure",
            "bus_load", "frames_tx", "cmd_clipped_ticks", "ct_ill_conditioned_ticks", "interface", "peak_tau")
    return {k: s.get(k) for k in keys if k in s}


def _lin_key(dt: float) -> str:
    return f"{dt * 1e3:g}ms"


def diagnosis(block: dict, lin: dict) -> list[str]:
    """What shapes a reading's runs, from the linear analysis at its dt and the runs' saturation."""
    key, m, out = _lin_key(block["dt"]), block["metrics"], []
    unstable = {law: e[key]["spectral_radius"] for law, e in lin.items() if key in e
                and e[key]["spectral_radius"] >= 1.0 and law != "mtj"}
    if unstable:
        out.append("the sampled loops of " + ", ".join(f"{LABELS[law]} (spectral radius {rho:.4g})"
                                                      for law, rho in unstable.items())
                   + " are unstable at the manoeuvre's start: their commands grow until the actuators' limits "
                     "hold them")
    if "mb" in lin and key in lin["mb"] and lin["mb"][key]["dt_kd_lambda_max"] > 2:
        out.append(f"MB's decoupled loop ë = u has Kd·dt = {lin['mb'][key]['dt_kd_lambda_max']:g} > 2: unstable "
                   "whatever the plant and its model")
    mtj = lin.get("mtj", {}).get(key)
    if mtj is not None:
        kb = mtj.get("k_boundary")
        if kb is not None and math.isnan(kb):
            out.append(f"MTJ's loop is unstable for every constant k, even k = 0 (its PD part alone; spectral "
                       f"radius {mtj['spectral_radius']:.4g} at k = 1)")
        elif kb is not None and "mtj" in m:
            out.append(f"MTJ's sampled loop is stable only for a constant k below {kb:.5f} (spectral radius "
                       f"{mtj['spectral_radius']:.5g} at k = 1: a growth of "
                       f"{math.log(mtj['spectral_radius']) / block['dt']:.2g} s⁻¹): with k near 1 an "
                       "oscillation of its forces grows until the errors pull k below that, and against actuator "
                       "limits its memory F_n−1 (the force it computed, not the one applied) winds up")
    sat = {law: (x["thrusters"]["fraction"], x["torques"]["fraction"]) for law, x in m.items()}
    if sat:
        out.append("ticks with a thruster / a base torque command beyond its limit: "
                   + ", ".join(f"{LABELS[law]} {100 * a:.0f} % / {100 * b:.0f} %" for law, (a, b) in sat.items()))
    return out


def _other(r: dict, reading: str, cid: str) -> dict | None:
    block = r["readings"].get(reading)
    if block is None:
        return None
    return next((c for c in block["claims"] if c["id"] == cid), None)


def _why(c: dict, block: dict, r: dict) -> str:
    """The reason a claim does not hold in this reading: its figures, and what the other readings show."""
    m, cid, parts = block["metrics"], c["id"], []
    if cid == "fig6_ratio":
        if "tj" in m and "mtj" in m:
            parts.append(f"RMS |e₁|: TJ {mm(m['tj']['ee1_rms_m'])} mm, MTJ {mm(m['mtj']['ee1_rms_m'])} mm")
        free = _other(r, "1ms_ideal_unlimited", cid)
        if free is not None and free["measured"] is not None and block is not r["readings"]["1ms_ideal_unlimited"]:
            parts.append(f"without actuator limits (1 ms, ideal channel) the ratio is {free['measured']:.3g}: MTJ's "
                         "memory winds up against the limits")
    elif cid == "fig6_tj_start" and "tj" in m:
        parts.append(f"TJ's max |e₁| is {mm(m['tj']['ee1_max_accelerating_m'])} mm while the base accelerates and "
                     f"{mm(m['tj']['ee1_max_before_switch_m'])} mm later, before the switch")
    elif cid in ("switch_transient", "errors_vanish"):
        failing = {law: v for law, v in c["measured"].items() if v is not None and
                   (v <= 2 if cid == "switch_transient" else v >= 0.1)}
        parts.append("not for " + ", ".join(f"{LABELS[law]} ({v:.3g})" for law, v in failing.items()))
        kb = r["linear"].get("mtj", {}).get(_lin_key(block["dt"]), {}).get("k_boundary")
        if "mtj" in failing and kb is not None and not math.isnan(kb):
            parts.append("MTJ's error is its own oscillation (k near 1: see what shapes this reading), as large "
                         "before the switch as after it, and it does not decay")
        elif "mtj" in failing:
            parts.append("MTJ's loop is unstable at this dt for every k (see what shapes this reading)")
        key = _lin_key(block["dt"])
        others = set(failing) - {"mtj"}
        unstable = {law for law in others if r["linear"].get(law, {}).get(key, {}).get("spectral_radius", 0) >= 1}
        if unstable:
            parts.append(", ".join(LABELS[law] for law in sorted(unstable)) + ": unstable at this dt (see what shapes "
                         "this reading)")
        stable = others - unstable
        ideal = _other(r, "1ms_ideal", cid)
        if ideal is not None and block is not r["readings"]["1ms_ideal"] and stable:
            fixed = {law for law in stable if (ideal["measured"] or {}).get(law) is not None
                     and (ideal["measured"][law] > 2 if cid == "switch_transient" else ideal["measured"][law] < 0.1)}
            if fixed:
                parts.append("on an ideal channel it holds for " + ", ".join(
                    f"{LABELS[law]} ({ideal['measured'][law]:.3g})" for law in sorted(fixed))
                    + ": the frames' quantisation (MB: Kd·M̂ times the 1e-4 m/s velocity resolution) sets the "
                      "error floor here")
                stable -= fixed
        if cid == "errors_vanish" and stable:
            parts.append("after the capture the end effectors track a handle that keeps drifting at 2 cm/s, so a "
                         "tracking error remains: MB's slow pole −Kp/Kd = −0.5 s⁻¹ and TJ's lag")
    elif cid in ("fig7_peaks", "fig7_tj_mb_within"):
        ideal = _other(r, "1ms_ideal", cid)
        if ideal is not None and block is not r["readings"]["1ms_ideal"]:
            parts.append(f"on an ideal channel (1 ms) it is {_fmt(ideal['measured'])}: MB multiplies the velocity "
                         "error by Kd·M̂ ≈ 300 s⁻¹ × 170 kg, so each 1e-4 m/s step of the frames' velocity "
                         "resolution moves its thrust command by ≈ 5 N")
    elif cid == "fig7_torque":
        parts.append("base torque commands first beyond their limits at " + "; ".join(
            f"{LABELS[law]} " + "/".join("–" if v is None else f"{v:.1f} s" for v in x["torques"]["first_t"])
            for law, x in m.items()))
        need = r.get("plan_needs", {}).get("peak_after_switch")
        peaks = {law: x["torques"]["peak_cmd_after_switch"] for law, x in m.items()
                 if x["torques"]["peak_cmd_after_switch"] is not None}
        if need is not None and peaks:
            parts.append(f"after the switch the plan needs {_fmt(need[3:6])} N·m of the wheels (the limit is "
                         f"{r['limits'][3]:g}); the laws commanded up to "
                         + "; ".join(f"{LABELS[law]} {_fmt(v)}" for law, v in peaks.items()))
    elif cid == "mtj_k" and "mtj" in m:
        x = m["mtj"]
        parts.append(f"k follows the errors (eq. 15b: e_max = 10 mm, ė_max = 0.1 m/s on the base position): MTJ's "
                     f"base position error averages {mm(x['base_err_first_10s_m'])} mm over the first 10 s and "
                     f"{mm(x['base_err_last_10s_m'])} mm over the last 10 s, so k is {_fmt(x['k_base_first_10s'])} "
                     f"and {_fmt(x['k_base_last_10s'])} there")
    return "; ".join(parts) if parts else "see the runs' figures"


# -- figures and report ------------------------------------------------------------------------------------


def _figures(out: Path, r: dict) -> list[tuple[str, str]]:
    plots = []
    limits = np.array(r["limits"])
    for reading, block in r["readings"].items():
        laws = [law for law in CASES if law in block["metrics"]]
        if not laws:
            continue
        f, axes = plt.subplots(3, len(laws), sharex=True, figsize=(3.4 * len(laws), 6), squeeze=False)
        for j, law in enumerate(laws):
            t = read_ticks(out / "runs" / reading / law / "ticks.csv")
            for i, axis in enumerate("xyz"):
                ax = axes[i][j]
                ax.plot(t["t"], t[f"e[{EE1.start + 1 + i}]"] * 1e3, lw=0.8)
                ax.axvline(r["t_switch"], color="0.6", lw=0.6, ls="--")
                ax.grid(alpha=0.3)
                if j == 0:
                    ax.set_ylabel(f"e₁({axis}) / mm")
            axes[0][j].set_title(PANELS[law])
            axes[-1][j].set_xlabel("t / s")
        f.suptitle(f"Fig. 6: first end effector's errors, {block['label']} (dashed: the switch)")
        plots.append((save_figure(f, out / f"fig6_{reading}.png", dpi=100), f"Fig. 6, {block['label']}"))

        f, axes = plt.subplots(len(laws), 2, sharex=True, figsize=(10, 2.6 * len(laws)), squeeze=False)
        for j, law in enumerate(laws):
            t = read_ticks(out / "runs" / reading / law / "ticks.csv")
            for col, (group, unit, name) in enumerate(((THRUSTERS, "N", "thruster force"),
                                                       (TORQUES, "N·m", "base torque"))):
                ax = axes[j][col]
                for i in range(group.start, group.stop):
                    applied, cmd = t[f"tau[{i + 1}]"], t[f"tau_cmd[{i + 1}]"]
                    (line,) = ax.plot(t["t"], applied, lw=0.8, label=f"{name} {'xyz'[i - group.start]}")
                    over = np.abs(cmd) > limits[i]
                    if over.any():
                        ax.plot(t["t"][over], applied[over], ".", ms=2, color=line.get_color())
                lim = limits[group.start]
                ax.axhline(lim, color="r", lw=0.7, ls=":")
                ax.axhline(-lim, color="r", lw=0.7, ls=":")
                ax.axvline(r["t_switch"], color="0.6", lw=0.6, ls="--")
                ax.set_ylabel(f"{PANELS[law]}\n{unit}")
                ax.grid(alpha=0.3)
                if j == 0:
                    ax.set_title(f"{name}s (dots: saturated; red: limits)")
                    ax.legend(fontsize=7, ncol=3, loc="lower left")
            axes[-1][0].set_xlabel("t / s")
            axes[-1][1].set_xlabel("t / s")
        f.suptitle(f"Fig. 7: forces and torques on the spacecraft (body frame), {block['label']}")
        plots.append((save_figure(f, out / f"fig7_{reading}.png", dpi=100), f"Fig. 7, {block['label']}"))
    f, ax = plt.subplots(figsize=(7, 2.8))
    for reading, block in r["readings"].items():
        if "mtj" in block["metrics"]:
            t = read_ticks(out / "runs" / reading / "mtj" / "ticks.csv")
            k = np.column_stack([t[f"k[{i}]"] for i in (1, 2, 3)]).mean(axis=1)
            ax.plot(t["t"], k, lw=0.8, label=f"base position, {block['label']}")
    ax.set_xlabel("t / s")
    ax.set_ylabel("k (mean of 3)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("MTJ regulating factor of the base position")
    plots.append((save_figure(f, out / "mtj_k.png", dpi=100), "MTJ regulating factor"))
    return plots


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, dict):
        return ", ".join(f"{LABELS.get(k, k)} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return "/".join(_fmt(x) for x in v)
    return str(v)


def _verdict(c: dict | None) -> str:
    if c is None:
        return "–"
    if c["holds"] is None:
        return f"{_fmt(c['measured'])}: not measured"
    return f"{_fmt(c['measured'])}: {'yes' if c['holds'] else '**no**'}"


def claims_table(r: dict) -> list[str]:
    readings = list(r["readings"])
    lines = ["| paper | measure (criterion) | " + " | ".join(r["readings"][k]["label"] for k in readings) + " |",
             "|---|---|" + "---|" * len(readings)]
    first = r["readings"][readings[0]]["claims"]
    for i, c in enumerate(first):
        cells = [_verdict(r["readings"][k]["claims"][i]) for k in readings]
        lines.append(md_row([c["statement"], f"{c['unit']} ({c['criterion']})", *cells]))
    return lines


def _report(out: Path, r: dict, plots: list[tuple[str, str]]) -> None:
    lim = r["limits"]
    lines = ["# Example 2 reproduced: the 14-DOF free-flyer under TJ, MB and MTJ", "",
             f"The manoeuvre of `example2.toml` ({r['duration_s']:g} s): the base approaches and turns "
             f"while the object drifts in; the arms hold their joints until the object enters their workspace at "
             f"t_s = {r['t_switch']:.2f} s, then reach for it (10 s, quintic) and track it. Table III's gains; MB with "
             "every mass and inertia of its model 5 % off; MTJ with the paper's two threshold vectors in eq. (15b). "
             f"Limits: thrusters ±{lim[0]:g} N and wheels ±{lim[3]:g} N·m per body axis, joints ±{lim[6]:g} N·m "
             "(plant_fmu/models/README.md). e₁ is the first end effector's position error (true state).", "",
             "## Claims", "", *claims_table(r), ""]
    lines += ["### What shapes each reading", ""]
    lines += [f"- **{b['label']}**: " + "; ".join(b["diagnosis"]) + "." for b in r["readings"].values()
              if b.get("diagnosis")]
    lines += [""]
    whys = [(k, c) for k, b in r["readings"].items() for c in b["claims"] if c.get("why")]
    if whys:
        lines += ["### Why the claims that do not hold do not", ""]
        lines += [f"- **{c['statement']}** ({r['readings'][k]['label']}): {c['why']}." for k, c in whys]
        lines += [""]
    lines += ["Not checked: the thrust profiles' shapes (the paper's staircase MB, smooth TJ), which are qualitative.",
              "", "## Linear analysis at the manoeuvre's start", "",
              "The sampled loop of each law about the initial configuration at rest (`controller/analysis.py`: "
              "ÿ = J H⁻¹ Jᵀ F with a zero-order hold). A spectral radius ≥ 1 is unstable; dt·λ_max(Kd M⁻¹) "
              "over about 2 makes a sampled PD loop unstable.", "",
              "| law | cond J | dt | spectral radius | dt·λ_max(Kd M⁻¹) | MTJ k boundary |",
              "|---|---|---|---|---|---|"]
    for law, e in r["linear"].items():
        for key, v in e.items():
            if key == "cond_J":
                continue
            kb = v.get("k_boundary")
            kb_text = "–" if kb is None else ("unstable at k = 0" if math.isnan(kb) else f"{kb:.5f}")
            lines.append(f"| {LABELS[law]} | {e['cond_J']:.1f} | {key} | {v['spectral_radius']:.5g} | "
                         f"{v['dt_kd_lambda_max']:.3g} | {kb_text} |")
    need = r["plan_needs"]
    lines += ["", "## What the planned manoeuvre needs of each actuator (the rule of the limits: twice this)", "",
              "| | thrusters x/y/z / N | wheels x/y/z / N·m | joints (max) / N·m |", "|---|---|---|---|",
              f"| peak need | {_fmt(need['peak'][0:3])} | {_fmt(need['peak'][3:6])} | {max(need['peak'][6:]):.3g} |",
              f"| limit | {_fmt(lim[0:3])} | {_fmt(lim[3:6])} | {lim[6]:g} |", "",
              f"(computed torque with the exact model on an ideal channel, which followed the reference within "
              f"{mm(need['tracking_max_m'])} mm)", "", "## Runs", "",
              "Ticks with a command beyond its limit (saturated, or in a run without limits, beyond what the "
              "actuators could do), per thruster and wheel axis, and over all joints:", "",
              "| reading | law | RMS / max \\|e₁\\| / mm | thrusters x/y/z | wheels x/y/z | joints | max cond J "
              "| wall / s | bus load |",
              "|---|---|---|---|---|---|---|---|---|"]
    for block in r["readings"].values():
        for law, s in block["summaries"].items():
            m = block["metrics"].get(law)
            if m is None:
                lines.append(md_row([block["label"], LABELS[law], f"did not complete: {s.get('failure')}",
                                     *["–"] * 6]))
                continue
            lines.append(f"| {block['label']} | {LABELS[law]} | {mm(m['ee1_rms_m'])} / {mm(m['ee1_max_m'])} | "
                         f"{_fmt(m['thrusters']['ticks'])} | {_fmt(m['torques']['ticks'])} | "
                         f"{sum(m['joints']['ticks'])} | {_fmt(m.get('cond_J_max'))} | {_fmt(s.get('wall_s'))} | "
                         f"{_fmt(s.get('bus_load'))} |")
    if r.get("incomplete"):
        lines += ["", "Did not complete: " + "; ".join(r["incomplete"]) + "."]
    lines += ["", "## Figures", ""] + [f"![{alt}]({name})" for name, alt in plots]
    md = "\n".join(lines) + "\n"
    (out / "example2.md").write_text(md)
    (out / "example2.html").write_text(markdown_to_html(md, out, "Example 2"))
