"""Example 2's claims judged on one reading's runs (law → metrics), why each does not hold where it does
not (its figures, and what the other readings show), and what shapes each reading."""

from __future__ import annotations

import math
from collections.abc import Callable

from mtjsim.engine.report import mm
from mtjsim.studies.kit import Alternative, Claim, ClaimsMatrix, at_one_limit, judge
from mtjsim.studies.kit.claims import figure_text
from mtjsim.studies.paper_example2.cases import CASES, LABELS, THRUSTERS, TORQUES

ALL = tuple(CASES)
# Which laws' runs each claim's figure is taken from.
CLAIM_CASES: dict[str, tuple[str, ...]] = {
    "fig6_ratio": ("tj", "mtj"), "fig6_tj_start": ("tj",), "switch_transient": ALL, "errors_vanish": ALL,
    "fig7_peaks": ("tj", "mb"), "fig7_mtj_saturates": ALL, "fig7_tj_mb_within": ("tj", "mb"),
    "fig7_torque": ALL, "mtj_k": ("mtj",),
}
# The figure of a run each claim is taken from (a continuous reading's ladders compare them: a claim on a figure
# that had not converged is not measurable).
CLAIM_FIGURES: dict[str, str] = {
    "fig6_ratio": "ee1_rms_m", "fig6_tj_start": "ee1_max_accelerating_m",
    "switch_transient": "ee1_peak_switch_window_m", "errors_vanish": "ee1_final_m",
    "fig7_peaks": "thrust_peak_applied_N", "fig7_mtj_saturates": "thrust_fraction",
    "fig7_tj_mb_within": "thrust_fraction", "fig7_torque": "tau4_first_s", "mtj_k": "k_base_first_10s",
}
# How far into the manoeuvre the runs must go for a claim to be measured (s after the switch t_s, or absolute):
# Figs. 6 and 7 span the whole manoeuvre — the capture seen (t_s + reach + 5 s) —, the start's claim the time
# before the switch, the switch's the reach's first half, the regulating factor's its two 10 s windows.
NEEDS_AFTER_SWITCH = {"fig6_ratio": 15.0, "errors_vanish": 15.0, "fig7_peaks": 15.0, "fig7_mtj_saturates": 15.0,
                      "fig7_tj_mb_within": 15.0, "fig7_torque": 10.0, "switch_transient": 5.0, "fig6_tj_start": 0.0}
NEEDS_S = {"mtj_k": 20.0}


# The base-torque claim needs a plan whose arms' reaction loads the first wheel: one that needs less than this
# fraction of its limit there cannot show it.
NEED_FRACTION = 0.1


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def claims(m: dict, incomplete: dict[str, str] | None = None, *, limits=None, need: list | None = None,
           unconverged: Callable[[str, str], dict[str, str]] | None = None,
           not_measurable: dict[str, str] | None = None) -> list[Claim]:
    """The paper's statements about Example 2 against one reading's runs (`m`: law → metrics of the runs
    that completed; `incomplete`: law → why its run did not). A claim that needs a law without metrics is
    not measurable (kit.judge), "for every law" included. `limits`: the actuators' limits (the thrust
    comparison is not measurable where the compared laws all sit at them); `need`: what the planned
    manoeuvre needs of each actuator after the switch (the reference run's peaks: the base-torque claim is
    not measurable on a geometry that needs next to nothing of that wheel); `unconverged(claim id, figure)`: law →
    why that figure of its run had not converged in its substep (the continuous reading's ladders: the claim is
    then not measurable); a claim whose window the runs do not reach is not measurable;
    `not_measurable`: claim id → why the reading cannot measure it (e.g. a design whose MTJ has a constant k)."""
    missing = {law: f"{LABELS[law]}: {(incomplete or {}).get(law, 'did not complete')}" for law in CASES
               if law not in m}

    def get(law: str, key: str):
        return m.get(law, {}).get(key)

    reading_cannot = dict(not_measurable or {})
    end = min((get(law, "duration") or math.inf for law in m), default=math.inf)
    t_s = next((get(law, "t_switch") for law in m), math.nan)
    for cid, until in (*((c, t_s + a) for c, a in NEEDS_AFTER_SWITCH.items()), *NEEDS_S.items()):
        if end < until - 1e-9:
            reading_cannot.setdefault(cid, f"the runs end at {end:g} s; the claim needs them to t = {until:.4g} s")

    def claim(cid: str, statement: str, measured, unit: str, holds, criterion: str, not_measurable: str = "",
              rests_on: str = "", alternatives: tuple = (), **extra) -> Claim:
        return judge(cid, statement, criterion=criterion, unit=unit, measured=measured,
                     holds=None if holds is None else bool(holds), cases=CLAIM_CASES[cid], incomplete=missing,
                     unconverged=unconverged(cid, CLAIM_FIGURES[cid]) if unconverged else None,
                     not_measurable=reading_cannot.get(cid, "") or not_measurable,
                     rests_on=rests_on, alternatives=alternatives, **extra)

    out = []
    r = _ratio(get("tj", "ee1_rms_m"), get("mtj", "ee1_rms_m"))
    out.append(claim("fig6_ratio", "Fig. 6: TJ's errors almost 50 times those of MTJ (first end effector)", r,
                     "TJ/MTJ RMS |e₁|", None if r is None else 25 <= r <= 100, "25 ≤ ratio ≤ 100"))
    r = _ratio(get("tj", "ee1_max_accelerating_m"), get("tj", "ee1_max_before_switch_m"))
    out.append(claim("fig6_tj_start", "Fig. 6: TJ's errors are highest at the beginning, when the system accelerates",
                     r, "TJ max |e₁| accelerating / later before the switch", None if r is None else r > 1,
                     "ratio > 1"))
    rows = {law: _ratio(get(law, "ee1_peak_switch_window_m"), get(law, "ee1_max_just_before_switch_m")) for law in m}
    vals = [v for v in rows.values() if v is not None]  # a figure the run could not give: not measurable
    window = next((get(law, "switch_window_s") for law in m if get(law, "switch_window_s")), None)
    span = "" if window is None else f" in [t_s, t_s + {window[1] - window[0]:g} s]"
    whole = {law: _ratio(get(law, "ee1_peak_after_switch_m"), get(law, "ee1_max_just_before_switch_m")) for law in m}
    alt = Alternative("the peak over the whole reach and 5 s more", whole,
                      None if None in whole.values() or len(whole) < len(CASES) else all(v > 2 for v in whole.values()))
    out.append(claim("switch_transient", "t ≈ 58 s: errors appear when the arms start moving (coupling and the "
                     "switch from joint to task space)", rows,
                     f"peak |e₁|{span} (the reach's first half) / max in the 5 s before",
                     None if len(vals) < len(rows) else all(v > 2 for v in vals), "> 2 for every law",
                     rests_on="the peak over the reach's first half", alternatives=(alt,),
                     peak_t={law: get(law, "ee1_peak_switch_window_t") for law in m}))
    rows = {law: _ratio(get(law, "ee1_final_m"), get(law, "ee1_peak_after_switch_m")) for law in m}
    vals = [v for v in rows.values() if v is not None]
    out.append(claim("errors_vanish", "the errors eventually vanish in all three algorithms", rows,
                     "mean |e₁| over the last 2 s / peak after the switch",
                     None if len(vals) < len(rows) else all(v < 0.1 for v in vals), "< 0.1 for every law"))
    thrust_limit = None if limits is None else float(limits[THRUSTERS].max())
    peaks = {law: max(get(law, "thrusters")["peak_applied"]) for law in m if get(law, "thrusters")}
    commanded = {law: max(get(law, "thrusters")["peak_cmd"]) for law in m if get(law, "thrusters")}
    r = _ratio(peaks.get("mb"), peaks.get("tj"))
    compared = {law: peaks[law] for law in ("tj", "mb") if law in peaks}
    pinned = ""
    if thrust_limit is not None and len(compared) == 2 and r is not None:
        at = [law for law, v in compared.items() if at_one_limit({law: v}, thrust_limit)]
        if len(at) == 2:
            pinned = f"TJ and MB both sit at the thrusters' ±{thrust_limit:g} N limit: the ratio measures the limit"
        elif at == ["tj"] and r >= 0.5:  # TJ asked for more than it got: the true ratio is at most r
            pinned = f"TJ sits at the ±{thrust_limit:g} N limit: the ratio is only a bound (≤ {r:.3g})"
        elif at == ["mb"] and r <= 2.0:  # MB asked for more: the true ratio is at least r
            pinned = f"MB sits at the ±{thrust_limit:g} N limit: the ratio is only a bound (≥ {r:.3g})"
    out.append(claim("fig7_peaks", "Fig. 7: the peak thruster forces of TJ and MB are about the same", r,
                     "MB/TJ peak applied thrust", None if r is None else 0.5 <= r <= 2.0, "0.5 ≤ ratio ≤ 2",
                     not_measurable=pinned, peaks=peaks, peaks_commanded=commanded))
    sat = {law: get(law, "thrusters")["fraction"] for law in m if get(law, "thrusters")}
    shared = ("every law is beyond a thruster limit part of the time (" + ", ".join(
        f"{LABELS[law]} {100 * v:.1f} %" for law, v in sat.items()) + "): a saturation every law shares does not "
        "tell MTJ from the others") if len(sat) == len(CASES) and all(v > 0 for v in sat.values()) else ""
    out.append(claim("fig7_mtj_saturates", "Fig. 7: MTJ's thruster forces reach the actuator limits", sat,
                     "fraction of the run with a thruster command beyond its limit, per law",
                     None if "mtj" not in sat else sat["mtj"] > 0, "MTJ > 0 (TJ and MB: see the next claim)",
                     not_measurable=shared,
                     per_axis={law: get(law, "thrusters")["fraction_per_axis"] for law in sat}))
    tj_mb = {law: sat[law] for law in ("tj", "mb") if law in sat}
    out.append(claim("fig7_tj_mb_within", "Fig. 7 (implied): TJ's and MB's thruster forces stay within the limits",
                     tj_mb, "fraction of the run with a thruster command beyond its limit",
                     None if len(tj_mb) < 2 else not any(tj_mb.values()), "0 for both"))
    first = {}
    for law in m:
        tq = get(law, "torques")
        if tq:
            first[law] = tq["first_t"][0]
    ok = len(first) == len(m) and all(v is not None and t_s - 2.0 <= v <= t_s + 10.0 for v in first.values())
    wheel_limit = None if limits is None else float(limits[TORQUES.start])
    unmeasured = ""
    light = need is not None and wheel_limit is not None and need[TORQUES.start] < NEED_FRACTION * wheel_limit
    if not unmeasured and light:
        wheels = need[TORQUES]
        unmeasured = (f"this plant's geometry cannot show it: after the switch the plan needs at most "
                      f"{need[TORQUES.start]:.2g} N·m about x of the ±{wheel_limit:g} N·m wheel (y {wheels[1]:.2g}, "
                      f"z {wheels[2]:.2g}): the arms' reaction falls on "
                      f"{'xyz'[int(max(range(3), key=lambda i: wheels[i]))]}, so τ₄ at its limit would be the "
                      "loop's doing, not the reaction's")
    out.append(claim("fig7_torque", "Fig. 7: in all three the first base torque component reaches its limit, "
                     "from t ≈ 58 s (the arms' reaction)", first, "first time τ₄'s command is beyond its limit, s", ok,
                     f"within [t_s − 2, t_s + 10] s for every law (t_s = {t_s:.1f} s)", not_measurable=unmeasured,
                     need_after_switch=None if need is None else list(need[TORQUES])))
    kb, ke = get("mtj", "k_base_first_10s"), get("mtj", "k_base_last_10s")
    out.append(claim("mtj_k", "MTJ: the regulating factor of the base position is close to zero at the beginning "
                     "and almost one at the end", None if kb is None else {"first_10s": kb, "last_10s": ke},
                     "mean k of the base position", None if kb is None else (kb < 0.3 and ke > 0.8),
                     "first 10 s < 0.3 and last 10 s > 0.8"))
    return out


def _lin_key(dt: float) -> str:
    return f"{dt * 1e3:g}ms"


def _stepped(dl: dict, h: float) -> dict | None:
    return next((g for g in dl["stepped"] if abs(g["substep"] - h) <= 1e-12), None)


def _delayed_lines(block: dict, r: dict) -> list[str]:
    """The continuous reading (and a sampled one whose MTJ memory is older than its tick): what MTJ's delayed loop
    says, every sentence from its figures."""
    dl, out = r.get("delayed_loop"), []
    if not dl:
        return out
    if block["kind"] == "continuous":
        if dl["abscissa"] is None:
            out.append("MTJ's continuous delayed loop: no root found")
        else:
            where = "on the neutral chain near j2πn/Δt" if dl["roots_on_chain"] else "not all on the chain"
            verdict = "unstable" if dl["abscissa"] > 0 else "stable, without margin"
            out.append(f"MTJ's continuous delayed loop at k = 1 has its rightmost roots {where} (abscissa "
                       f"{dl['abscissa']:.2g} s⁻¹: {verdict})")
        steps = [g for g in dl["stepped"] if g["substep"] in (block.get("substeps") or ())]
        grows = [g for g in steps if g["growth_per_s"] > 0]
        if steps:
            out.append("stepped at h with a hold, its dominant mode " + ", ".join(
                f"{'grows' if g['growth_per_s'] > 0 else 'decays'} at {abs(g['growth_per_s']):.3g} s⁻¹ at "
                f"{g['substep'] * 1e3:g} ms (the hold's tilt λ_max(M⁻¹Kd)·h/(2Δt): {g['tilt_predicted_per_s']:.3g})"
                for g in steps) + (f"; λ_max(M⁻¹Kd) = {dl['lambda_max_minv_kd']:.4g} s⁻¹" if grows else ""))
        if grows and len(grows) == len(steps):
            out.append("every substep of the ladder grows: halving h halves the rate and delays the growth, it does "
                       "not remove it")
        first = {law: x["first_saturation_s"] for law, x in block["summaries"].items() if x.get("first_saturation_s")}
        if any(v is not None for x in first.values() for v in x.values()):
            out.append("first command beyond a limit, per substep: " + "; ".join(
                f"{LABELS[law]} " + ", ".join(f"{h} {'never' if v is None else f'{v:.2f} s'}" for h, v in x.items())
                for law, x in first.items()))
        out.extend(block.get("unconverged", {}).values())
    elif block["kind"] == "memory":
        g = _stepped(dl, block["dt"])
        if g is not None:
            out.append(f"MTJ sampled at {block['dt'] * 1e3:g} ms reading F {dl['delay'] * 1e3:g} ms back: its "
                       f"linearised loop {'grows' if g['growth_per_s'] > 0 else 'decays'} at "
                       f"{abs(g['growth_per_s']):.3g} s⁻¹ (the hold's tilt: {g['tilt_predicted_per_s']:.3g})")
    return out


def diagnosis(block: dict, r: dict) -> list[str]:
    """What shapes a reading's runs: the linear analysis at its dt (the continuous reading, and a memory older
    than the tick: the delayed loop's; the design: its loops along the manoeuvre), and the runs' saturation."""
    lin, m, kind = r["linear"], block["metrics"], block["kind"]
    out = _delayed_lines(block, r)
    key = _lin_key(block["dt"]) if kind in ("sampled", "memory") else None
    unstable = {law: e[key]["spectral_radius"] for law, e in lin.items() if key in e
                and e[key]["spectral_radius"] >= 1.0 and law != "mtj"} if key else {}
    if unstable:
        out.append("the sampled loops of " + ", ".join(f"{LABELS[law]} (spectral radius {rho:.4g})"
                                                      for law, rho in unstable.items())
                   + " are unstable at the manoeuvre's start: their commands grow until the actuators' limits "
                     "hold them")
    if kind == "design" and r.get("design"):
        worst = r["design"]["worst_along"]
        stable = all(v < 1 for v in worst.values())
        out.append(f"the design's sampled loops are {'stable' if stable else 'not all stable'} at every analysed "
                   "point of the manoeuvre (largest spectral radius " + ", ".join(f"{k} {v:.6g}"
                                                                                  for k, v in worst.items()) + ")")
    if key and "mb" in lin and key in lin["mb"] and lin["mb"][key]["dt_kd_lambda_max"] > 2:
        out.append(f"MB's decoupled loop ë = u has Kd·dt = {lin['mb'][key]['dt_kd_lambda_max']:g} > 2: unstable "
                   "whatever the plant and its model")
    mtj = lin.get("mtj", {}).get(key) if kind == "sampled" else None  # (memory: its loop is the delayed one)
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


def why(c: Claim, reading: str, r: dict, matrix: ClaimsMatrix) -> str:
    """The reason a claim does not hold in `reading`: its figures, and what the other readings show."""
    block = r["readings"][reading]
    m, cid, parts = block["metrics"], c.id, []
    if block["kind"] == "design":  # not Table III's gains: the Table III readings' explanations do not apply
        return f"measured {figure_text(c.measured, LABELS)} (see the 10 ms design's section)"
    if block["kind"] == "continuous":  # its figures, and what shapes it (the delayed loop) where MTJ saturated
        sat = [v for v in (block["summaries"].get("mtj", {}).get("first_saturation_s") or {}).values() if v]
        if "mtj" in c.cases and sat:
            return (f"measured {figure_text(c.measured, LABELS)}; MTJ's stepped delayed loop grows until the limits "
                    "hold it (see what shapes this reading)")
        return f"measured {figure_text(c.measured, LABELS)}"
    if block["kind"] == "memory" and "mtj" in c.cases:
        return f"measured {figure_text(c.measured, LABELS)}; see what shapes this reading (MTJ's delayed loop)"

    def other(name: str) -> Claim | None:  # the same claim under another reading (None: this one, or not run)
        return None if name == reading else matrix.cell(cid, name)

    if cid == "fig6_ratio":
        if "tj" in m and "mtj" in m:
            parts.append(f"RMS |e₁|: TJ {mm(m['tj']['ee1_rms_m'])} mm, MTJ {mm(m['mtj']['ee1_rms_m'])} mm")
        free = other("1ms_ideal_unlimited")
        if free is not None and free.measured is not None:
            parts.append(f"without actuator limits (1 ms, ideal channel) the ratio is {free.measured:.3g}: MTJ's "
                         "memory winds up against the limits")
    elif cid == "fig6_tj_start" and "tj" in m:
        parts.append(f"TJ's max |e₁| is {mm(m['tj']['ee1_max_accelerating_m'])} mm while the base accelerates and "
                     f"{mm(m['tj']['ee1_max_before_switch_m'])} mm later, before the switch")
    elif cid in ("switch_transient", "errors_vanish"):
        failing = {law: v for law, v in c.measured.items() if v is not None and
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
        ideal = other("1ms_ideal")
        if ideal is not None and stable:
            fixed = {law for law in stable if (ideal.measured or {}).get(law) is not None
                     and (ideal.measured[law] > 2 if cid == "switch_transient" else ideal.measured[law] < 0.1)}
            if fixed:
                parts.append("on an ideal channel it holds for " + ", ".join(
                    f"{LABELS[law]} ({ideal.measured[law]:.3g})" for law in sorted(fixed))
                    + ": the frames' quantisation (MB: Kd·M̂ times the 1e-4 m/s velocity resolution) sets the "
                      "error floor here")
                stable -= fixed
        if cid == "errors_vanish" and stable:
            parts.append("after the capture the end effectors track a handle that keeps drifting at 2 cm/s, so a "
                         "tracking error remains: MB's slow pole −Kp/Kd = −0.5 s⁻¹ and TJ's lag")
    elif cid in ("fig7_peaks", "fig7_tj_mb_within"):
        ideal = other("1ms_ideal")
        if ideal is not None:
            parts.append(f"on an ideal channel (1 ms) it is {figure_text(ideal.measured, LABELS)}: MB multiplies "
                         "the velocity error by Kd·M̂ ≈ 300 s⁻¹ × 170 kg, so each 1e-4 m/s step of the frames' velocity "
                         "resolution moves its thrust command by ≈ 5 N")
    elif cid == "fig7_torque":
        parts.append("base torque commands first beyond their limits at " + "; ".join(
            f"{LABELS[law]} " + "/".join("–" if v is None else f"{v:.1f} s" for v in x["torques"]["first_t"])
            for law, x in m.items()))
        need = r.get("plan_needs", {}).get("peak_after_switch")
        peaks = {law: x["torques"]["peak_cmd_after_switch"] for law, x in m.items()
                 if x["torques"]["peak_cmd_after_switch"] is not None}
        if need is not None and peaks:
            parts.append(f"after the switch the plan needs {figure_text(need[3:6])} N·m of the wheels (the limit is "
                         f"{r['limits'][3]:g}); the laws commanded up to "
                         + "; ".join(f"{LABELS[law]} {figure_text(v)}" for law, v in peaks.items()))
    elif cid == "mtj_k" and "mtj" in m:
        x = m["mtj"]
        parts.append(f"k follows the errors (eq. 15b: e_max = 10 mm, ė_max = 0.1 m/s on the base position): MTJ's "
                     f"base position error averages {mm(x['base_err_first_10s_m'])} mm over the first 10 s and "
                     f"{mm(x['base_err_last_10s_m'])} mm over the last 10 s, so k is "
                     f"{figure_text(x['k_base_first_10s'])} and {figure_text(x['k_base_last_10s'])} there")
    return "; ".join(parts) if parts else "see the runs' figures"
