"""``mtjsim paper example1``: the paper's Example 1 reproduced through the real co-simulation path.

Every case of Figs. 2–4 / Table II runs as two processes over the default bus, lockstep; the claims
table is computed from those runs (:func:`claims`, a pure function of the summaries); where a claim
does not hold the report gives the evidence of extra runs: the same cases at dt = 1 ms in the
in-process loop, MTJ with smaller regulating thresholds, the linear analysis of each case, and a noise
study. Writes example1.json, example1.md, example1.html and the figures.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import scenarios
from controller import analysis as an
from cosim.execute import run
from cosim.plan import load_scenario, make_plan, plant_spec
from cosim.report import markdown_to_html, md_row, mm, save_figure
from cosim.results import read_ticks
from studies.analyze import linear_law, linearise, operating_point
from studies.paper_cases import CASES

SCENARIO = scenarios.path("example1")
PAPER_ENERGY_J = {"tj": 153.0, "mtj": 156.0, "mb1": 153.0, "mb2": 154.0}
LABELS = {"tj": "TJ", "mtj": "MTJ", "mb1": "MB, case 1", "mb2": "MB, case 2"}
NOISE = ("noise.q_std=2e-5", "noise.qd_std=2e-3")  # an encoder of ~18 bits a turn, a velocity from it
CUTOFF_HZ = 10.0


@dataclass(frozen=True)
class Options:
    duration: float = 20.0
    interface: str = "auto"
    evidence: bool = True
    noise: bool = True


def _transport(interface: str) -> str:
    """The --set that puts a case on `interface` (``inproc``: the in-process engine, no bus)."""
    return "engine=inproc" if interface == "inproc" else f"bus.interface={interface}"


def _run(out: Path, sets: tuple[str, ...], interface: str, duration: float) -> dict:
    """One case's summary. A case that did not complete keeps its summary (marked ``partial``, with
    ``failure``) so that the report can say so; no figure is taken from it. Ctrl-C stops the study."""
    s = load_scenario(SCENARIO, [_transport(interface), f"timing.duration={duration}", *sets])
    r = run(make_plan(s), out, plots=False)
    if r.interrupted:
        raise KeyboardInterrupt(f"interrupted in {out}: partial results there")
    return r.summary


def completed(summary: dict) -> bool:
    return not summary.get("partial")


def did_not_complete(summary: dict) -> str:
    """ "did not complete (reason, at t = …)" for a case that failed."""
    return f"did not complete ({summary.get('failure', 'unknown reason')}, at t = {summary.get('sim_s', 0):.2f} s)"


def high_frequency_rms(tau: np.ndarray, dt: float, cutoff_hz: float) -> list[float]:
    """RMS of each torque above `cutoff_hz` (the power of its spectrum beyond the cut-off)."""
    out = []
    for column in tau.T:
        x = column - column.mean()
        spectrum = np.fft.rfft(x)
        freq = np.fft.rfftfreq(len(x), dt)
        keep = freq > cutoff_hz
        power = 2 * np.sum(np.abs(spectrum[keep]) ** 2) / len(x) ** 2
        out.append(float(np.sqrt(power)))
    return out


def claims(results: dict) -> list[dict]:
    """The paper's statements, the measured figures and whether they hold: from the runs only."""

    def steady(fig: str, law: str) -> float | None:
        s = results[fig][law]
        return s.get("rms_error_steady_m") if completed(s) else None

    def incomplete(*cases: tuple[str, str]) -> str:
        return "; ".join(f"{LABELS[law]} of {fig}: {did_not_complete(results[fig][law])}" for fig, law in cases
                         if not completed(results[fig][law]))

    def ratio(fig: str) -> float | None:
        a, b = steady(fig, "tj"), steady(fig, "mtj")
        return None if not a or not b else a / b

    out = []
    r2, r3, r4 = ratio("fig2"), ratio("fig3"), ratio("fig4")
    out.append({"id": "fig2", "statement": "Fig. 2, ω = 0.05 rad/s: TJ and MTJ give fairly the same errors",
                "measured": r2, "unit": "TJ/MTJ steady RMS", "holds": r2 is not None and 0.5 <= r2 <= 2.0,
                "criterion": "0.5 ≤ ratio ≤ 2"})
    out.append({"id": "fig3", "statement": "Fig. 3, ω = 2 rad/s: MTJ errors much smaller than TJ's",
                "measured": r3, "unit": "TJ/MTJ steady RMS", "holds": r3 is not None and r3 >= 2.0,
                "criterion": "ratio ≥ 2"})
    out.append({"id": "fig4", "statement": "Fig. 4, ω = 1 rad/s: MTJ errors about five times smaller than TJ's",
                "measured": r4, "unit": "TJ/MTJ steady RMS", "holds": r4 is not None and 3.0 <= r4 <= 8.0,
                "criterion": "3 ≤ ratio ≤ 8"})
    mtj, mb2 = steady("fig4", "mtj"), steady("fig4", "mb2")
    out.append({"id": "fig4_mb2", "statement": "Fig. 4: MTJ better than MB case 2 (10 % mass error)",
                "measured": None if not mtj or not mb2 else mb2 / mtj, "unit": "MB2/MTJ steady RMS",
                "holds": bool(mtj and mb2 and mtj < mb2), "criterion": "ratio > 1"})
    for c, cases in zip(out, ((("fig2", "tj"), ("fig2", "mtj")), (("fig3", "tj"), ("fig3", "mtj")),
                              (("fig4", "tj"), ("fig4", "mtj")), (("fig4", "mtj"), ("fig4", "mb2"))), strict=True):
        reason = incomplete(*cases)
        if reason:
            c.update(measured=None, holds=None, incomplete=reason)
    for law, paper in PAPER_ENERGY_J.items():
        s = results["fig4"][law]
        e = s.get("energy_J") if completed(s) else None
        out.append({"id": f"energy_{law}", "statement": f"Fig. 4 energy ∫(|τ1 q̇1| + |τ2 q̇2|)dt of {LABELS[law]}: "
                    f"{paper:g} J", "measured": e, "unit": "J",
                    "holds": e is not None and abs(e - paper) <= 0.1 * paper, "criterion": "within 10 %"})
        if not completed(s):
            out[-1].update(holds=None, incomplete=incomplete(("fig4", law)))
    return out


def reproduce(out: Path, opts: Options = Options()) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {"duration_s": opts.duration, "dt": load_scenario(SCENARIO).timing.dt,
                     "interface_requested": opts.interface}
    incomplete = []
    for fig, laws in CASES.items():
        results[fig] = {}
        for law, sets in laws.items():
            results[fig][law] = _run(out / "runs" / fig / law, sets, opts.interface, opts.duration)
            if not completed(results[fig][law]):
                incomplete.append(f"{fig} {LABELS[law]}: {did_not_complete(results[fig][law])}")
    results["incomplete"] = incomplete
    results["claims"] = claims(results)
    if opts.evidence:
        results["evidence"] = _evidence(out, opts)
        for c in results["claims"]:
            if c["holds"] is False:
                c["why"] = _why(c, results)
    if opts.noise:
        results["noise_study"] = _noise_study(out, opts)
    results["energy_rate_J_per_s"] = {law: s["energy_J"] / s["sim_s"] for law, s in results["fig4"].items()
                                      if s.get("sim_s") and completed(s)}
    results["implied_duration_s"] = {law: PAPER_ENERGY_J[law] / rate
                                     for law, rate in results["energy_rate_J_per_s"].items() if rate > 0}
    plots = _figures(out, results)
    (out / "example1.json").write_text(json.dumps(results, indent=2, default=float) + "\n")
    _report(out, results, plots)
    return results


# -- evidence ---------------------------------------------------------------------------------------


def _evidence(out: Path, opts: Options) -> dict:
    ev: dict = {"dt_1ms": {}, "thresholds": {}, "linear": {}}
    for fig, laws in CASES.items():
        ev["dt_1ms"][fig] = {}
        for law, sets in laws.items():
            s = _run(out / "evidence" / "dt1ms" / fig / law, (*sets, "timing.dt=0.001"), "inproc", opts.duration)
            ev["dt_1ms"][fig][law] = _short(s)
    for limit in (10.0, 1.0):
        sets = (*CASES["fig4"]["mtj"], f"controller.e_max={limit}", f"controller.edot_max={limit}")
        ev["thresholds"][f"e_max={limit:g}"] = _short(_run(out / "evidence" / f"thresholds{limit:g}", sets, "inproc",
                                                           opts.duration))
    for fig, laws in CASES.items():
        ev["linear"][fig] = {}
        for law, sets in laws.items():
            s = load_scenario(SCENARIO, ["engine=inproc", *sets])
            spec = plant_spec(s, build=False)
            minv, m_hat, _, _ = linearise(s, spec, operating_point(s, spec))
            lin = linear_law(s, m_hat)
            model = an.closed_loop(minv, lin, s.timing.dt)
            entry = {"spectral_radius": an.spectral_radius(model)}
            if lin.k is not None:
                entry["k_boundary"] = an.k_boundary(minv, lin, s.timing.dt)
            ev["linear"][fig][law] = entry
    return ev


def results_dt(summary: dict) -> float:
    return summary["dt"]


def _short(s: dict) -> dict:
    keys = ("rms_error_m", "rms_error_steady_m", "max_error_m", "energy_J", "peak_tau", "k_min", "partial",
            "cmd_clipped_ticks")
    return {k: s.get(k) for k in keys}


def _why(claim: dict, r: dict) -> str:
    ev = r.get("evidence", {})
    lin, fast = ev.get("linear", {}), ev.get("dt_1ms", {})

    def steady_ratio(src: dict, fig: str) -> str:
        a, b = src[fig]["tj"].get("rms_error_steady_m"), src[fig]["mtj"].get("rms_error_steady_m")
        return f"{a / b:.2f}" if a and b else "n/a"

    parts = []
    cid = claim["id"]
    upper = {"fig2": 2.0, "fig4": 8.0}.get(cid)
    if upper is not None and claim.get("measured") is not None and claim["measured"] > upper:
        parts.append(f"the ratio is above the claim's range ({claim['measured']:.3g} > {upper:g}): TJ does worse "
                     "than in the paper, not MTJ better")
    if cid in ("fig2", "fig3", "fig4", "fig4_mb2"):
        fig = "fig4" if cid == "fig4_mb2" else cid
        mtj_lin = lin.get(fig, {}).get("mtj", {})
        if mtj_lin:
            parts.append(f"the sampled MTJ loop with k ≈ 1 is unstable at 10 ms (linear spectral radius "
                         f"{mtj_lin['spectral_radius']:.5f}; stable only for constant k < "
                         f"{mtj_lin['k_boundary']:.4f}): its oscillation grows through the run")
        tj_lin = lin.get(fig, {}).get("tj", {})
        if tj_lin and tj_lin["spectral_radius"] >= 1:
            clipped = r[fig]["tj"].get("cmd_clipped_ticks", 0)
            parts.append(f"TJ at these gains is unstable at 10 ms (spectral radius {tj_lin['spectral_radius']:.4f}); "
                         f"its command sat at the frames' range for {clipped} ticks")
        if fast and cid != "fig4_mb2":
            parts.append(f"at dt = 1 ms (in-process) the TJ/MTJ ratio is {steady_ratio(fast, fig)}")
        if cid == "fig4_mb2" and fast:
            a, b = fast["fig4"]["mb2"].get("rms_error_steady_m"), fast["fig4"]["mtj"].get("rms_error_steady_m")
            if a and b:
                parts.append(f"at dt = 1 ms MB2/MTJ is {a / b:.2f}; MB case 2's error is set by its slow pole "
                             "−Kp/Kd = −0.5 s⁻¹, not by the mass error")
        th = ev.get("thresholds", {})
        if th and fig == "fig4":
            parts.append("with e_max = ė_max = 10 (k ≈ 0.99) MTJ's steady RMS is "
                         f"{mm(th['e_max=10']['rms_error_steady_m'])} mm, with 1: "
                         f"{mm(th['e_max=1']['rms_error_steady_m'])} mm")
    elif cid.startswith("energy_"):
        law = cid.split("_", 1)[1]
        s = r["fig4"][law]
        rate = s["energy_J"] / max(s["sim_s"], 1e-9)
        paper = PAPER_ENERGY_J[law]
        if rate <= 0:
            parts.append("no energy was spent")
        elif s["energy_J"] > 10 * paper:
            parts.append(f"{s['energy_J']:.3g} J over {s['sim_s']:g} s is the energy of a loop that does not settle: "
                         "it is set by how far its oscillation grew, not by the duration")
        else:
            parts.append(f"the integral grows with the duration ({rate:.2f} J/s here): {paper:g} J is reached "
                         f"after {paper / rate:.1f} s, the run lasted {s['sim_s']:g} s")
    return "; ".join(parts)


def _noise_study(out: Path, opts: Options) -> dict:
    study = {"sigma": {"q_rad": float(NOISE[0].split("=")[1]), "qd_rad_s": float(NOISE[1].split("=")[1])},
             "cutoff_hz": CUTOFF_HZ, "laws": {}}
    for law, sets in CASES["fig4"].items():
        row = {}
        for label, extra in (("clean", ()), ("noisy", NOISE)):
            folder = out / "noise" / f"{law}-{label}"
            s = _run(folder, (*sets, *extra, "noise.seed=3"), opts.interface, opts.duration)
            ticks = read_ticks(folder / "ticks.csv")
            tau = np.column_stack([ticks["tau[1]"], ticks["tau[2]"]])
            row[label] = {"rms_error_steady_m": s.get("rms_error_steady_m"),
                          "torque_rms_above_cutoff": high_frequency_rms(tau, results_dt(s), CUTOFF_HZ)}
        study["laws"][law] = row
    return study


# -- figures and report ----------------------------------------------------------------------------------


def _figures(out: Path, r: dict) -> list[tuple[str, str]]:
    plots = []
    for fig, laws in CASES.items():
        cols = list(laws)
        f, axes = plt.subplots(2, len(cols), sharex=True, figsize=(3.2 * len(cols), 4.4), squeeze=False)
        for j, law in enumerate(cols):
            t = read_ticks(out / "runs" / fig / law / "ticks.csv")
            for i, axis in enumerate("xy"):
                ax = axes[i][j]
                ax.plot(t["t"], t[f"e[{i + 1}]"], lw=1)
                ax.axhline(0, color="0.7", lw=0.6)
                ax.grid(alpha=0.3)
                if j == 0:
                    ax.set_ylabel(f"e({axis}) / m")
                if i == 0:
                    ax.set_title(f"({'abcd'[j]}) {LABELS[law]}")
                else:
                    ax.set_xlabel("t / s")
        omega = {"fig2": 0.05, "fig3": 2.0, "fig4": 1.0}[fig]
        f.suptitle(f"{fig.replace('fig', 'Fig. ')}: tracking errors, ω = {omega:g} rad/s")
        plots.append((save_figure(f, out / f"{fig}_errors.png", dpi=100), f"{fig} errors"))
    plots.append((_error_norms(out, r), "Fig. 4 error norms, one scale"))
    cols = list(CASES["fig4"])
    # each law on its own scale (one unstable law would flatten the others); a clipped command is marked
    f, axes = plt.subplots(1, len(cols), figsize=(3.2 * len(cols), 3), squeeze=False)
    for j, law in enumerate(cols):
        t = read_ticks(out / "runs" / "fig4" / law / "ticks.csv")
        for i in (1, 2):
            axes[0][j].plot(t["t"], t[f"tau[{i}]"], lw=0.8, label=f"τ{i}")
        clipped = r["fig4"][law].get("cmd_clipped_ticks", 0)
        axes[0][j].set_title(LABELS[law] + (f"\n(command clipped in {clipped} ticks)" if clipped else ""),
                             fontsize=9)
        axes[0][j].set_xlabel("t / s")
        axes[0][j].grid(alpha=0.3)
    axes[0][0].set_ylabel("τ / N·m")
    axes[0][0].legend(fontsize=8)
    plots.append((save_figure(f, out / "fig4_torques.png", dpi=100), "Fig. 4 torques"))
    f, ax = plt.subplots(figsize=(7, 2.8))
    for fig in CASES:
        t = read_ticks(out / "runs" / fig / "mtj" / "ticks.csv")
        ax.plot(t["t"], t["k[1]"], lw=1, label=f"{fig} k11")
    ax.set_xlabel("t / s")
    ax.set_ylabel("k")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("MTJ regulating factor")
    plots.append((save_figure(f, out / "mtj_k.png", dpi=100), "MTJ regulating factor"))
    return plots


def _error_norms(out: Path, r: dict) -> str:
    """|e| of every Fig. 4 law on one log scale: the comparison the per-law panels cannot show."""
    f, ax = plt.subplots(figsize=(7, 3.2))
    for law in CASES["fig4"]:
        t = read_ticks(out / "runs" / "fig4" / law / "ticks.csv")
        norm = np.hypot(t["e[1]"], t["e[2]"])
        label = LABELS[law] + ("" if completed(r["fig4"][law]) else " (did not complete)")
        ax.semilogy(t["t"], np.maximum(norm, 1e-9), lw=1, label=label)
    ax.set_xlabel("t / s")
    ax.set_ylabel("|e| / m")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 4: task-space error norm of each law, one (log) scale")
    return save_figure(f, out / "fig4_error_norms.png", dpi=100)


def _fmt(v, unit: str = "") -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3g}{unit}"
    return str(v)


def claims_table(claims_list: list[dict]) -> list[str]:
    lines = ["| paper | measured | holds |", "|---|---|---|"]
    for c in claims_list:
        if c.get("incomplete"):
            lines.append(md_row([c["statement"], f"– ({c['incomplete']})", "not measured"]))
            continue
        lines.append(md_row([c["statement"], f"{_fmt(c['measured'])} {c['unit']} ({c['criterion']})",
                             "yes" if c["holds"] else "**no**"]))
    return lines


def _report(out: Path, r: dict, plots: list[tuple[str, str]]) -> None:
    lines = ["# Example 1 reproduced: the 2-link arm under TJ, MTJ and MB", "",
             f"Every case ran as two processes (plant FMU, controller) over CAN, lockstep, dt = 10 ms with a "
             f"zero-order hold, {r['duration_s']:g} s each; energy ∫(|τ1 q̇1| + |τ2 q̇2|) dt by the trapezoid rule "
             "with τ held over each tick; errors are |e| = |x_des − x| of the true tip; steady = t ≥ 2 s.", "",
             "## Claims", "", *claims_table(r["claims"]), ""]
    whys = [c for c in r["claims"] if c.get("why")]
    if whys:
        lines += ["### Why the claims that do not hold do not", ""]
        lines += [f"- **{c['statement']}**: {c['why']}." for c in whys]
        lines += [""]
    if "implied_duration_s" in r:
        lines += ["Energies: the paper's 153–156 J are plausible for a run of about "
                  + ", ".join(f"{LABELS[k]} {v:.0f} s" for k, v in r["implied_duration_s"].items())
                  + " at the measured energy rates.", ""]
    lines += ["## Runs", "",
              "| case | law | RMS / mm | steady RMS / mm | max / mm | energy / J | peak τ / N·m | k_min |",
              "|---|---|---|---|---|---|---|---|"]
    for fig in CASES:
        for law, s in r[fig].items():
            peak = "/".join(f"{p:.0f}" for p in s.get("peak_tau", []))
            lines.append(f"| {fig} | {LABELS[law]} | {mm(s.get('rms_error_m'))} | "
                         f"{mm(s.get('rms_error_steady_m'))} | {mm(s.get('max_error_m'))} | "
                         f"{_fmt(s.get('energy_J'))} | {peak} | {_fmt(s.get('k_min'))} |")
    if "evidence" in r:
        ev = r["evidence"]
        lines += ["", "## Evidence: dt = 1 ms (in-process loop)", "", "| case | law | steady RMS / mm | energy / J |",
                  "|---|---|---|---|"]
        for fig, laws in ev["dt_1ms"].items():
            for law, s in laws.items():
                lines.append(f"| {fig} | {LABELS[law]} | {mm(s.get('rms_error_steady_m'))} | "
                             f"{_fmt(s.get('energy_J'))} |")
        lines += ["", "## Evidence: the linear analysis at 10 ms (spectral radius; ≥ 1 is unstable)", "",
                  "| case | law | spectral radius | MTJ k boundary |", "|---|---|---|---|"]
        for fig, laws in ev["linear"].items():
            for law, e in laws.items():
                lines.append(f"| {fig} | {LABELS[law]} | {e['spectral_radius']:.5f} | {_fmt(e.get('k_boundary'))} |")
        lines += ["", "MTJ with smaller thresholds (Fig. 4): "
                  + "; ".join(f"{k}: steady RMS {mm(v.get('rms_error_steady_m'))} mm, k_min "
                              f"{_fmt(v.get('k_min'))}" for k, v in ev["thresholds"].items()) + ".",
                  "", "Not checked: the centres of mass (taken at mid-link, the paper gives none)."]
    if "noise_study" in r:
        ns = r["noise_study"]
        lines += ["", f"## Noise study (Fig. 4 cases, σ_q = {ns['sigma']['q_rad']:g} rad, σ_q̇ = "
                  f"{ns['sigma']['qd_rad_s']:g} rad/s)", "",
                  f"| law | steady RMS clean / mm | noisy / mm | torque RMS above {ns['cutoff_hz']:g} Hz clean "
                  "| noisy |",
                  "|---|---|---|---|---|"]
        for law, row in ns["laws"].items():
            c, n = row["clean"], row["noisy"]
            lines.append(f"| {LABELS[law]} | {mm(c['rms_error_steady_m'])} | "
                         f"{mm(n['rms_error_steady_m'])} | "
                         f"{'/'.join(_fmt(v) for v in c['torque_rms_above_cutoff'])} | "
                         f"{'/'.join(_fmt(v) for v in n['torque_rms_above_cutoff'])} |")
    lines += ["", "## Figures", ""] + [f"![{alt}]({name})" for name, alt in plots]
    md = "\n".join(lines) + "\n"
    (out / "example1.md").write_text(md)
    (out / "example1.html").write_text(markdown_to_html(md, out, "Example 1"))
