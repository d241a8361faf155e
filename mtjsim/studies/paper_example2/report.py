"""Example 2's report: example2.md (its tables escaped, the claims matrix through the kit's one printer),
example2.html and example2.json (the kit's report writer)."""

from __future__ import annotations

import math
from pathlib import Path

from mtjsim.engine.report import fmt_value, mm
from mtjsim.studies.kit import ClaimsMatrix, figure_lines, matrix_lines, md_table, write_report
from mtjsim.studies.paper_example2.along import EVERY as ALONG_EVERY
from mtjsim.studies.paper_example2.cases import LABELS


def write(out: Path, r: dict, matrix: ClaimsMatrix, plots: list[tuple[str, str]]) -> Path:
    """example2.md, .html and .json; returns the Markdown's path."""
    return write_report(out, "example2", "Example 2", lines(r, matrix, plots), r)


def along_lines(r: dict) -> list[str]:
    """The linear analysis along the manoeuvre: per law and dt, the worst point before and from the switch."""
    summ = r.get("along_summary") or {}
    if not summ:
        return []
    out = ["", "## Linear analysis along the manoeuvre", "",
           f"The same loops linearised every {ALONG_EVERY:g} s along the reference run's configurations (the arms "
           "moving after the switch included; at rest, as at the start), the largest spectral radius before and "
           "from the switch, when, and the task axis that carries the dominant mode there (`along.png`).", ""]

    def part(x: dict | None) -> list[str]:
        if x is None:
            return ["–", "–"]
        where = f"t = {x['at_t']:g} s, {x['axis']}, {x['frequency_hz']:.3g} Hz"
        return [f"{x['max_spectral_radius']:.5g} (min {x['min_spectral_radius']:.5g})", where]

    rows = []
    for key, laws in summ.items():
        for law, x in laws.items():
            kb = [v.get("min_k_boundary") for v in (x["before_switch"], x["from_switch"]) if v]
            kb = [v for v in kb if v is not None]
            kb_text = "–" if not kb else ("unstable at k = 0" if all(math.isnan(v) for v in kb)
                                          else f"{min(v for v in kb if not math.isnan(v)):.5f}")
            rows.append([LABELS[law], key, *part(x["before_switch"]), *part(x["from_switch"]),
                         "yes" if x["stable_everywhere"] else "no", kb_text])
    out += md_table(["law", "dt", "max ρ before the switch", "where", "max ρ from the switch", "where",
                     "stable at every point", "MTJ min k boundary"], rows)
    return out


def continuous_lines(r: dict) -> list[str]:
    """The continuous reading: each law's ladder, and MTJ's delayed loop."""
    block = r["readings"].get("continuous")
    if not block:
        return []
    out = ["", "## The continuous reading: convergence of each law", "",
           "In process on an ideal channel, the laws evaluated every substep h with MTJ's memory F(t − 10 ms) and the "
           "paper's thresholds; h halved until two successive runs agree on the energy (1 %) and on every figure a "
           "claim is taken from (errors 2 % or 1 µm, thrust 1 %, fractions of the run 0.01, τ₄'s first time 0.1 s, "
           "k 1 %). A claim whose figure had not converged is not measurable.", ""]
    rows = []
    for law, x in block["summaries"].items():
        for g in x.get("ladder") or []:
            first = (x.get("first_saturation_s") or {}).get(f"{g['substep'] * 1e3:g}ms")
            rows.append([LABELS[law], f"{g['substep'] * 1e3:g}", fmt_value(g.get("energy_J")), mm(g.get("ee1_rms_m")),
                         fmt_value(g.get("thrust_peak_applied_N")), fmt_value(g.get("thrust_fraction")),
                         "–" if first is None else f"{first:.2f}",
                         fmt_value(x.get("converged")) if g["substep"] == x.get("substep") else ""])
    out += md_table(["law", "substep / ms", "energy / J", "RMS |e₁| / mm", "peak thrust / N",
                     "fraction beyond a thruster limit", "first beyond a limit / s", "converged"], rows)
    dl = r.get("delayed_loop")
    if dl:
        roots = ", ".join(f"{z[0]:.3g} + {z[1]:.5g}j" for z in dl["roots"][:4]) or "none found"
        where = " (all on the chain near j2πn/Δt)" if dl.get("roots_on_chain") else ""
        out += ["", "MTJ's delayed loop at the manoeuvre's start, k = 1 (`controller/delay_analysis.py`): rightmost "
                f"roots of det((I − K e^(−sΔt)) M s² + Kd s + Kp) {roots} s⁻¹{where}; stepped at h with a hold "
                "(h = the tick: the sampled controller reading F 10 ms back):", ""]
        out += md_table(["h / ms", "growth of the stepped loop / s⁻¹", "its frequency / Hz",
                         "hold's tilt λ_max(M⁻¹Kd)·h/(2Δt) / s⁻¹"],
                        ([f"{g['substep'] * 1e3:g}", f"{g['growth_per_s']:.4g}", f"{g['frequency_hz']:.4g}",
                          f"{g['tilt_predicted_per_s']:.4g}"] for g in dl["stepped"]))
    return out


def design_lines(r: dict) -> list[str]:
    """The 10 ms design: its gains, its loops' spectral radii, its runs against TJ at equal peaks."""
    d = r.get("design")
    if not d:
        return []
    c = d["constants"]
    out = ["", "## A free-flyer controller that works at 10 ms (`mtjsim run example2-10ms`)", "",
           f"From the sampled linear analysis (`mtjsim/studies/paper_example2/sampled_design.py`): per task block "
           f"Table III's gains where the sampled loop is stable with them, else Kd lowered to dt·Kd·λ_max = "
           f"{c['KD_DT_LAMBDA']:g} with Table III's Kp/Kd; MTJ with a constant k = {d['k']:g} (its boundary "
           f"{d['k_boundary']:.6g}: 1 − k = {c['K_MARGIN']:g}·(1 − k_b)); MB with Kd·dt = {c['MB_KD_DT']:g} "
           f"(Kp {d['mb_kp']:g}, Kd {d['mb_kd']:g}); TJ with the same gains (the claims' column), and TJ at MTJ's "
           "low-frequency stiffness Kp/(1 − k) (its peaks measured beside MTJ's).", ""]
    out += md_table(["block", "λ_max(M⁻¹)", "Kp / Kd", "TJ at MTJ's stiffness: Kp / Kd"],
                    ([name, f"{b['lambda_max']:.4g}", f"{b['kp']:g} / {b['kd']:g}", f"{b['tj_kp']:g} / {b['tj_kd']:g}"]
                     for name, b in d["blocks"].items()))
    names = {"mtj": "MTJ", "mb": "MB", "tj": "TJ at MTJ's stiffness", "tj_same": "TJ, the same gains"}
    out += ["", "Spectral radius of each loop at the start and the largest along the manoeuvre (every 0.5 s): "
            + "; ".join(f"{names[k]} {d['start'][k]:.6g} / {d['worst_along'][k]:.6g}" for k in names) + ".", ""]
    block = r["readings"].get("10ms_design", {})
    runs = {law: block.get("metrics", {}).get(law) for law in ("mtj", "mb", "tj")}
    runs = {("tj_same" if k == "tj" else k): v for k, v in runs.items()}
    runs["tj"] = r.get("design_tj_stiff")
    rows = []
    for key, x in runs.items():
        if not x or "failure" in x:
            rows.append([names[key], (x or {}).get("failure", "not run"), *["–"] * 5])
            continue
        rows.append([names[key], mm(x["ee1_rms_m"]), fmt_value(max(x["thrusters"]["peak_applied"])),
                     fmt_value(max(x["torques"]["peak_applied"])), fmt_value(max(x["joints"]["peak_applied"])),
                     f"{100 * x['thrusters']['fraction']:.3g} % / {100 * x['torques']['fraction']:.3g} %",
                     fmt_value(x["ee1_peak_switch_window_m"] * 1e3 if x.get("ee1_peak_switch_window_m") else None)])
    out += md_table(["run", "RMS |e₁| / mm", "peak thrust / N", "peak wheel / N·m", "peak joint / N·m",
                     "time beyond a thruster / wheel limit", "peak |e₁| in the reach's first half / mm"], rows)
    return out


def lines(r: dict, matrix: ClaimsMatrix, plots: list[tuple[str, str]]) -> list[str]:
    """example2.md, line by line."""
    lim = r["limits"]
    out = ["# Example 2 reproduced: the 14-DOF free-flyer under TJ, MB and MTJ", ""]
    if r.get("quick"):
        out += ["**A quick run** (`--quick`): the 10 ms runs only, none of the evidence readings; a claim that does "
                "not hold here has no evidence run to say why.", ""]
    out += [f"The manoeuvre of `example2.toml` ({r['duration_s']:g} s): the base approaches and turns "
            f"while the object drifts in; the arms hold their joints until the object enters their workspace at "
            f"t_s = {r['t_switch']:.2f} s, then reach for it (10 s, quintic) and track it. Table III's gains; MB with "
            "every mass and inertia of its model 5 % off; MTJ with the paper's two threshold vectors in eq. (15b). "
            f"Limits: thrusters ±{lim[0]:g} N and wheels ±{lim[3]:g} N·m per body axis, joints ±{lim[6]:g} N·m "
            "(plant_fmu/models/README.md). e₁ is the first end effector's position error (true state).", "",
            "## Claims", "", *matrix_lines(matrix), ""]
    out += ["### What shapes each reading", ""]
    out += [f"- **{b['label']}**: " + "; ".join(b["diagnosis"]) + "." for b in r["readings"].values()
            if b.get("diagnosis")]
    out += [""]
    whys = [(k, c) for k in matrix.readings for c in matrix.column(k) if c.why]
    if whys:
        out += ["### Why the claims that do not hold do not", ""]
        out += [f"- **{c.statement}** ({matrix.readings[k]}): {c.why}." for k, c in whys]
        out += [""]
    out += ["Not checked: the thrust profiles' shapes (the paper's staircase MB, smooth TJ), which are qualitative.",
            "", "## Linear analysis at the manoeuvre's start", "",
            "The sampled loop of each law about the initial configuration at rest (`controller/analysis.py`: "
            "ÿ = J H⁻¹ Jᵀ F with a zero-order hold). A spectral radius ≥ 1 is unstable; dt·λ_max(Kd M⁻¹) "
            "over about 2 makes a sampled PD loop unstable.", ""]
    rows = []
    for law, e in r["linear"].items():
        for key, v in e.items():
            if key == "cond_J":
                continue
            kb = v.get("k_boundary")
            kb_text = "–" if kb is None else ("unstable at k = 0" if math.isnan(kb) else f"{kb:.5f}")
            rows.append([LABELS[law], f"{e['cond_J']:.1f}", key, f"{v['spectral_radius']:.5g}",
                         f"{v['dt_kd_lambda_max']:.3g}", kb_text])
    out += md_table(["law", "cond J", "dt", "spectral radius", "dt·λ_max(Kd M⁻¹)", "MTJ k boundary"], rows)
    out += along_lines(r)
    out += continuous_lines(r)
    out += design_lines(r)
    need = r["plan_needs"]
    out += ["", "## What the planned manoeuvre needs of each actuator (the rule of the limits: twice this)", ""]
    out += md_table(["", "thrusters x/y/z / N", "wheels x/y/z / N·m", "joints (max) / N·m"],
                    [["peak need", fmt_value(need["peak"][0:3]), fmt_value(need["peak"][3:6]),
                      fmt_value(max(need["peak"][6:]))],
                     ["limit", fmt_value(lim[0:3]), fmt_value(lim[3:6]), fmt_value(lim[6])]])
    out += ["", f"(computed torque with the exact model on an ideal channel, which followed the reference within "
            f"{mm(need['tracking_max_m'])} mm)", "", "## Runs", "",
            "Ticks with a command beyond its limit (saturated, or in a run without limits, beyond what the "
            "actuators could do), per thruster and wheel axis, and over all joints:", ""]
    rows = []
    for block in r["readings"].values():
        for law, s in block["summaries"].items():
            m = block["metrics"].get(law)
            if m is None:
                rows.append([block["label"], LABELS[law], f"did not complete: {s.get('failure')}", *["–"] * 6])
                continue
            rows.append([block["label"], LABELS[law], f"{mm(m['ee1_rms_m'])} / {mm(m['ee1_max_m'])}",
                         fmt_value(m["thrusters"]["ticks"]), fmt_value(m["torques"]["ticks"]),
                         sum(m["joints"]["ticks"]), fmt_value(m.get("cond_J_max")), fmt_value(s.get("wall_s")),
                         fmt_value(s.get("bus_load"))])
    out += md_table(["reading", "law", "RMS / max |e₁| / mm", "thrusters x/y/z", "wheels x/y/z", "joints",
                     "max cond J", "wall / s", "bus load"], rows)
    if r.get("incomplete"):
        out += ["", "Did not complete: " + "; ".join(r["incomplete"]) + "."]
    out += figure_lines(plots)
    return out
