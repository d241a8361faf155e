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
