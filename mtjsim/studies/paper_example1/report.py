"""Example 1's report: example1.md (its tables escaped, the claims matrix through the kit's one printer),
example1.html and example1.json (the kit's report writer)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mtjsim.engine.report import fmt_value, md_row, mm
from mtjsim.studies.kit import ClaimsMatrix, figure_lines, matrix_lines, md_table, write_report
from mtjsim.studies.paper_example1 import cases as cs
from mtjsim.studies.paper_example1 import identify as ident
from mtjsim.studies.paper_example1 import readings as rd
from mtjsim.studies.paper_example1 import sampled_design as design
from mtjsim.studies.paper_example1.cases import LABELS, READING_LABELS


def write(out: Path, r: dict, matrix: ClaimsMatrix, plots: list[tuple[str, str]]) -> Path:
    """example1.md, .html and .json; returns the Markdown's path."""
    return write_report(out, "example1", "Example 1", lines(r, matrix, plots), r)


def lines(r: dict, matrix: ClaimsMatrix, plots: list[tuple[str, str]]) -> list[str]:
    """example1.md, line by line."""
    window, other = r.get("track_from_s", rd.TRACK_FROM_S), r.get("t_settle_s", 2.0)
    out = ["# Example 1 reproduced: the 2-link arm under TJ, MTJ and MB", ""]
    if r.get("quick"):
        out += [f"**A quick run** (`--quick`): no evidence runs, noise study, identification or 10 ms design, and "
                f"the continuous reading's ladders stop at a substep of {r.get('finest_step', 0) * 1e3:g} ms: a "
                "claim whose figure had not converged by then is not measurable (not converged), and the full run "
                "may give other verdicts.", ""]
    out += [f"Every case ran as two processes (plant FMU, controller) over CAN, lockstep, dt = 10 ms with a "
            f"zero-order hold, {r['duration_s']:g} s each; energy ∫(|τ1 q̇1| + |τ2 q̇2|) dt by the trapezoid rule "
            "with τ held over each tick; errors are |e| = |x_des − x| of the true tip. The claims compare the RMS "
            f"|e| over t ≥ {window:g} s (the runs table's too); where the other plausible window, t ≥ {other:g} s "
            "(metrics.t_settle), changes a verdict, the cell gives both and says which it rests on.", "",
            "## Claims", "", *matrix_lines(matrix), ""]
    whys = [c for c in matrix.column("sampled") if c.why]
    if whys:
        out += ["### Why the claims that do not hold do not", ""]
        out += [f"- **{c.statement}**: {c.why}." for c in whys]
        out += [""]
    if r.get("implied_duration_s"):
        out += ["Energies: at the energy rates measured in Fig. 4's runs, each law would reach the paper's figure "
                "after " + ", ".join(f"{LABELS[k]} {cs.PAPER_ENERGY_J[k]:g} J at t = {v:.3g} s"
                                     for k, v in r["implied_duration_s"].items())
                + f" (the runs last {r['duration_s']:g} s).", ""]
    out += ["## Runs", ""]
    out += md_table(["case", "law", f"RMS t ≥ {window:g} s / mm (the claims')", f"RMS t ≥ {other:g} s / mm",
                     "RMS, whole run / mm", "max / mm", "energy / J", "peak τ / N·m", "k_min"],
                    ([fig, LABELS[law], mm(s.get(cs.TRACKING)), mm(s.get("rms_error_steady_m")),
                      mm(s.get("rms_error_m")), mm(s.get("max_error_m")), fmt_value(s.get("energy_J")),
                      "/".join(f"{p:.0f}" for p in s.get("peak_tau", [])), fmt_value(s.get("k_min"))]
                     for fig in cs.CASES for law, s in r[fig].items()))
    if "evidence" in r:
        ev = r["evidence"]
        out += ["", "## Evidence: dt = 1 ms (in-process loop)", ""]
        out += md_table(["case", "law", "steady RMS / mm", "energy / J"],
                        ([fig, LABELS[law], mm(s.get("rms_error_steady_m")), fmt_value(s.get("energy_J"))]
                         for fig, laws in ev["dt_1ms"].items() for law, s in laws.items()))
        out += ["", "## Evidence: the linear analysis at 10 ms (spectral radius; ≥ 1 is unstable)", ""]
        out += md_table(["case", "law", "spectral radius", "MTJ k boundary"],
                        ([fig, LABELS[law], f"{e['spectral_radius']:.5f}", fmt_value(e.get("k_boundary"))]
                         for fig, laws in ev["linear"].items() for law, e in laws.items()))
        out += ["", "MTJ with smaller thresholds (Fig. 4): "
                + "; ".join(f"{k}: steady RMS {mm(v.get('rms_error_steady_m'))} mm, k_min "
                            f"{fmt_value(v.get('k_min'))}" for k, v in ev["thresholds"].items()) + ".",
                "", "Not checked: the centres of mass (taken at mid-link, the paper gives none)."]
    if "noise_study" in r:
        ns = r["noise_study"]
        out += ["", f"## Noise study (Fig. 4 cases, σ_q = {ns['sigma']['q_rad']:g} rad, σ_q̇ = "
                f"{ns['sigma']['qd_rad_s']:g} rad/s)", ""]
        out += md_table(["law", "steady RMS clean / mm", "noisy / mm",
                         f"torque RMS above {ns['cutoff_hz']:g} Hz clean", "noisy"],
                        ([LABELS[law], mm(row["clean"]["rms_error_steady_m"]), mm(row["noisy"]["rms_error_steady_m"]),
                          fmt_value(row["clean"]["torque_rms_above_cutoff"]),
                          fmt_value(row["noisy"]["torque_rms_above_cutoff"])] for law, row in ns["laws"].items()))
    out += _reading_report(r, matrix)
    out += figure_lines(plots)
    return out


def _root(z) -> str:
    return f"{z[0]:.4g} {'+' if z[1] >= 0 else '−'} {abs(z[1]):.4g}j"


FIT_COST_PER_RESIDUAL = 4.0  # a fit "reproduces" the paper's numbers when its residuals average ≤ 2 σ


def conclusion(r: dict) -> list[str]:
    """Which reading the paper's numbers come out under, from the identification and the columns."""
    idn = r.get("identification")
    if not idn or not idn.get("best"):
        return []
    b, sh = idn["best"], idn["sharpness"]
    per = {row["reading"]: row for row in sorted(idn["table"], key=lambda x: -x["cost"])}
    n = len(b["residuals"])
    fits = b["cost"] <= FIT_COST_PER_RESIDUAL * n
    head = (f"The paper's numbers come out under the **{b['reading']}** reading" if fits else
            f"No grid point reproduces the paper's numbers (the best, {b['reading']}, is off by more than "
            f"{FIT_COST_PER_RESIDUAL ** 0.5:g} σ per residual on average)")
    lines = [f"{head}: best fit e_max = {b['e_max']:g} m, ė_max = {b['edot_max']:g} m/s, T = {b['T']:.2f} s, "
             f"cost {b['cost']:.4g} (a sum of squared residuals in units of the paper's precision; {n} residuals)."]
    for reading, row in per.items():
        best_of = min((x["cost"] for x in idn["table"] if x["reading"] == reading), default=float("inf"))
        note = f" ({row['note']})" if row.get("note") and not np.isfinite(best_of) else ""
        lines.append(f"Best {reading} cost: {best_of:.4g}{note}.")
    lines.append(f"Within Δcost ≤ 1 of the best: readings {', '.join(sh['readings'])}; e_max ∈ [{sh['e_max'][0]:g}, "
                 f"{sh['e_max'][1]:g}], ė_max ∈ [{sh['edot_max'][0]:g}, {sh['edot_max'][1]:g}], T ∈ "
                 f"[{sh['T'][0]:.2f}, {sh['T'][1]:.2f}] s.")
    return lines


def _reading_report(r: dict, matrix: ClaimsMatrix) -> list[str]:
    lines: list[str] = []
    if len(matrix.readings) > 1:
        lines += ["", "## The claims under each reading", "",
                  f"Errors are the tracking RMS |e| over t ≥ {rd.TRACK_FROM_S:g} s (after 2.5 time constants Kd/Kp of "
                  "MTJ's eq. (17) transient). Sampled: the runs over the bus above. "
                  "Continuous: in-process, the laws evaluated every substep h with MTJ's memory F(t − 10 ms), "
                  "h halved until the figures agree (energy and peak within 1 %, errors within 2 % or 0.1 mm). "
                  "Identified: the same at the fitted thresholds and duration.", ""]
        lines += conclusion(r)
        lines += [""]
        for cid in matrix.ids():
            row = matrix.row(cid)
            lines.append(f"- **{next(iter(row.values())).statement}**")
            for name, c in row.items():
                why = c.incomplete or c.why
                lines.append(f"  - {READING_LABELS[name]}: {c.verdict}" + (f" — {why}" if why else ""))
    if r.get("continuous"):
        lines += ["", "## Continuous reading: convergence of each case", ""]
        lines += md_table(["case", "law", "substep / ms", "energy / J", "tracking RMS / mm", "peak τ / N·m",
                           "converged"],
                          ([fig, LABELS[law], f"{g['substep'] * 1e3:g}", fmt_value(g["energy_J"]),
                            mm(g["rms_error_tracking_m"]), "/".join(f"{p:.1f}" for p in g.get("peak_tau") or []),
                            fmt_value(s["converged"]) if g["substep"] == s["substep"] else ""]
                           for fig, laws in r["continuous"].items() for law, s in laws.items()
                           for g in s.get("ladder", [])))
    dl = r.get("delayed_loop")
    if dl:
        lines += ["", "## The delayed loop, linearised (continuous reading)", "",
                  f"Task-space plant M ÿ = F at the initial configuration, M's eigenvalues "
                  f"{', '.join(f'{m:.3f}' for m in dl['masses'])} kg, Kp = {dl['kp']:g}, Kd = {dl['kd']:g}, "
                  f"Δt = {dl['delay'] * 1e3:g} ms; characteristic equation det((I − k e^(−sΔt)) M s² + Kd s + Kp) = 0, "
                  "roots by a direct search (Newton), checked against python-control Padé approximants.", "",
                  "| k | low-frequency roots (s⁻¹) | first chain roots | chain asymptote ln k/Δt | sup Re s "
                  "| Padé check (order: largest relative gap) |", "|---|---|---|---|---|---|"]
        for k, v in dl["k"].items():
            low = ", ".join(_root(z) for z in v["low_frequency_roots"][:4])
            chain = ", ".join(_root(z) for z in v["chain"][:3])
            pade = "; ".join(f"{p['order']}: {fmt_value(p['max_relative_gap'])} ({p['roots_compared']} roots)"
                             for p in v["pade"])
            lines.append(md_row([k, low, chain, f"{v['chain_asymptote']:.3g}", f"{v['abscissa']:.3g}", pade]))
        lines += ["", "Where they lie: the slow roots −Kp/Kd of eq. (17), a damped pair near √(Kd/(mΔt)) per axis, and "
                  "a chain near (ln k + j2πn)/Δt whose real parts approach ln k/Δt from the left. With k = 1 nothing "
                  "grows in the continuous loop, but its stability has no margin: the chain reaches the imaginary "
                  "axis as n grows. Stepping it with a hold of step h tilts the chain by about Kd h/(2 m Δt) "
                  "(m the lightest task mass), so every h > 0 is unstable at k = 1 and the figures converge only as "
                  "h → 0 or where k < 1 leaks faster than that (the stepped loop's growth is its slowest mode: "
                  "−0.5 s⁻¹, eq. (17)'s root, once the chain decays faster):", "",
                  "| k | h / ms | growth of the stepped loop / s⁻¹ | predicted chain rate Kd h/(2mΔt) + ln k/Δt |",
                  "|---|---|---|---|"]
        for k, v in dl["k"].items():
            for g in v["stepped"]:
                lines.append(md_row([k, f"{g['substep'] * 1e3:g}", f"{g['growth_per_s']:.3f}",
                                     f"{g['chain_rate_predicted']:.3f}"]))
            lines.append(md_row([k, "10 (sampled)", f"{v['sampled_10ms']['growth_per_s']:.3f}", ""]))
    idn = r.get("identification")
    if idn and idn.get("best"):
        b = idn["best"]
        lines += ["", "## The unstated parameters, identified", "",
                  f"Grid: reading × e_max {idn['grid']['e_max']} × ė_max {idn['grid']['edot_max']}, each MTJ run "
                  f"{idn['duration_max_s']:g} s (continuous: on its ladder), every duration T from "
                  f"{ident.T_MIN:g} s to the run's length from the same runs. Residuals in units of the paper's "
                  "precision (energies σ = 1 %, ratio and peaks σ = 0.25 in log).", "",
                  "Best fit: " + ", ".join(f"{k} = {fmt_value(b[k])}"
                                           for k in ("reading", "e_max", "edot_max", "T", "cost")),
                  "", "| residual | value |", "|---|---|"]
        lines += [md_row([k, f"{v:+.3f}"]) for k, v in b["residuals"].items()]
        lines += ["", "| reading | e_max | ė_max | best T / s | cost | note |", "|---|---|---|---|---|---|"]
        for row in sorted(idn["table"], key=lambda x: (x["reading"], x["e_max"], x["edot_max"])):
            lines.append(md_row([row["reading"], f"{row['e_max']:g}", f"{row['edot_max']:g}", fmt_value(row["T"]),
                                 fmt_value(row["cost"]), row.get("note", "")]))
        lines += ["", "Sharpness (profile: the lowest cost at each value):", ""]
        for name, prof in idn["profiles"].items():
            lines.append(f"- {name}: " + ", ".join(f"{k}: {fmt_value(v)}" for k, v in prof.items()))
    d = r.get("design")
    if d:
        lines += ["", "## What to do on a 10 ms controller", ""]
        lines += [f"- {x}" for x in d.get("headline", [])]
        lines += ["", f"Stable: the run's error and peak torque not growing (last third ≤ {design.GROWTH_LIMIT:g}× the "
                  "middle third's), and for a constant k the linearised loop's spectral radius ρ < 1. Beats TJ: a "
                  f"tracking error at least {design.BETTER:g}× smaller than TJ's with the same gains, or than every TJ "
                  "stable at 10 ms with no larger peak torque.", "",
                  "| run | stable | ρ (linear) | tracking RMS / mm | peak τ / N·m | energy / J "
                  "| beats TJ, same gains | beats TJ, same peak |", "|---|---|---|---|---|---|---|---|"]
        for name, x in d["runs"].items():
            rho = x.get("linear_spectral_radius")
            lines.append(md_row([name, fmt_value(x["stable"]), "" if rho is None else f"{rho:.5f}",
                                 mm(x["rms_error_tracking_m"]), fmt_value(x["peak"]), fmt_value(x["energy_J"]),
                                 _yn(x.get("beats_tj_same_gains")), _yn(x.get("beats_tj_at_peak"))]))
    return lines


def _yn(v) -> str:
    return "" if v is None else ("yes" if v else "no")
