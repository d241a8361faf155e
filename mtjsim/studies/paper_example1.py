"""``mtjsim paper example1``: the paper's Example 1 reproduced through the real co-simulation path.

Every case of Figs. 2–4 / Table II runs as two processes over the default bus, lockstep; the claims
table is computed from those runs (:func:`claims`, a pure function of the summaries); where a claim
does not hold the report gives the evidence of extra runs: the same cases at dt = 1 ms in the
in-process loop, MTJ with smaller regulating thresholds, the linear analysis of each case, and a noise
study. Writes example1.json, example1.md, example1.html and the figures.

Which simulation did the paper run? The claims are measured under two readings of its "time step Δt_n
= 10 ms" (:mod:`mtjsim.studies.readings`): the sampled 10 ms controller (the runs over the bus) and a
continuous-time simulation whose MTJ memory is F(t − 10 ms) (in-process, on a ladder of substeps until
the figures converge), and a third time with the parameters the paper leaves out — thresholds, duration,
reading — identified by fitting its numbers (:mod:`mtjsim.studies.identify`). The delayed loop's linear analysis
(:mod:`controller.delay_analysis`) and what to do on a real 10 ms controller (:mod:`mtjsim.studies.sampled_design`)
complete the report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from controller import analysis as an
from mtjsim import scenarios
from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan, plant_spec
from mtjsim.engine.report import markdown_to_html, md_row, mm, save_figure
from mtjsim.engine.results import read_ticks
from mtjsim.studies import identify as ident
from mtjsim.studies import readings as rd
from mtjsim.studies import sampled_design as design
from mtjsim.studies.analyze import linear_law, linearise, operating_point
from mtjsim.studies.paper_cases import CASES

SCENARIO = scenarios.path("example1")
PAPER_ENERGY_J = {"tj": 153.0, "mtj": 156.0, "mb1": 153.0, "mb2": 154.0}
LABELS = {"tj": "TJ", "mtj": "MTJ", "mb1": "MB, case 1", "mb2": "MB, case 2"}
NOISE = ("noise.q_std=2e-5", "noise.qd_std=2e-3")  # an encoder of ~18 bits a turn, a velocity from it
CUTOFF_HZ = 10.0
TRACKING = "rms_error_tracking_m"  # the claims' error: RMS |e| over t ≥ readings.TRACK_FROM_S
READINGS = ("sampled", "continuous", "identified")
READING_LABELS = {"sampled": "sampled 10 ms controller", "continuous": "continuous, memory F(t − 10 ms)",
                  "identified": "identified parameters"}


@dataclass(frozen=True)
class Options:
    duration: float = 20.0
    interface: str = "auto"
    evidence: bool = True
    noise: bool = True
    readings: bool = True  # the continuous reading's column, its convergence and its linear analysis
    identify: bool = True  # the unstated parameters fitted, and the column at them
    design: bool = True  # what to do on a 10 ms controller
    finest_step: float = rd.STEPS[-1]  # the continuous ladders stop here (--quick: readings.QUICK_FINEST)
    workers: int = field(default_factory=rd.workers_default)  # processes for the in-process runs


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
    summary = dict(r.summary)
    t = r.log.data["t"][: r.log.rows]
    err = np.linalg.norm(r.log.data["e"][: r.log.rows], axis=1)
    summary[TRACKING] = rd.tracking_rms(t, err) if r.ok else None
    return summary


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


def claims(results: dict, metric: str = "rms_error_steady_m") -> list[dict]:
    """The paper's statements, the measured figures and whether they hold: from the runs only. `metric`:
    the error the ratios compare (the steady RMS over t ≥ metrics.t_settle, or the tracking RMS)."""
    what = "tracking RMS" if metric == TRACKING else "steady RMS"

    def steady(fig: str, law: str) -> float | None:
        s = results[fig][law]
        return s.get(metric) if completed(s) else None

    def incomplete(*cases: tuple[str, str]) -> str:
        return "; ".join(f"{LABELS[law]} of {fig}: {did_not_complete(results[fig][law])}" for fig, law in cases
                         if not completed(results[fig][law]))

    def ratio(fig: str) -> float | None:
        a, b = steady(fig, "tj"), steady(fig, "mtj")
        return None if not a or not b else a / b

    out = []
    r2, r3, r4 = ratio("fig2"), ratio("fig3"), ratio("fig4")
    out.append({"id": "fig2", "statement": "Fig. 2, ω = 0.05 rad/s: TJ and MTJ give fairly the same errors",
                "measured": r2, "unit": f"TJ/MTJ {what}", "holds": r2 is not None and 0.5 <= r2 <= 2.0,
                "criterion": "0.5 ≤ ratio ≤ 2"})
    out.append({"id": "fig3", "statement": "Fig. 3, ω = 2 rad/s: MTJ errors much smaller than TJ's",
                "measured": r3, "unit": f"TJ/MTJ {what}", "holds": r3 is not None and r3 >= 2.0,
                "criterion": "ratio ≥ 2"})
    out.append({"id": "fig4", "statement": "Fig. 4, ω = 1 rad/s: MTJ errors about five times smaller than TJ's",
                "measured": r4, "unit": f"TJ/MTJ {what}", "holds": r4 is not None and 3.0 <= r4 <= 8.0,
                "criterion": "3 ≤ ratio ≤ 8"})
    mtj, mb2 = steady("fig4", "mtj"), steady("fig4", "mb2")
    out.append({"id": "fig4_mb2", "statement": "Fig. 4: MTJ better than MB case 2 (10 % mass error)",
                "measured": None if not mtj or not mb2 else mb2 / mtj, "unit": f"MB2/MTJ {what}",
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
    peaks = {law: max(s["peak_tau"]) for law, s in results["fig4"].items() if completed(s) and s.get("peak_tau")}
    spread = max(peaks.values()) / min(peaks.values()) if len(peaks) == len(results["fig4"]) and min(
        peaks.values()) > 0 else None
    out.append({"id": "fig4_peaks", "statement": "Fig. 4: the peaks of the joint torques of all four algorithms "
                "are about the same", "measured": spread, "unit": "largest/smallest peak |τ|",
                "holds": spread is not None and spread <= 1.5, "criterion": "≤ 1.5"})
    reason = incomplete(*(("fig4", law) for law in results["fig4"]))
    if reason:
        out[-1].update(measured=None, holds=None, incomplete=reason)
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
    results["claims"] = claims(results, metric=TRACKING)
    results["track_from_s"] = rd.TRACK_FROM_S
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
    _readings(out, opts, results)
    plots = _figures(out, results)
    plots += _reading_figures(out, results)
    (out / "example1.json").write_text(json.dumps(_jsonable(results), indent=2, default=float) + "\n")
    _report(out, results, plots)
    return results


# -- evidence ---------------------------------------------------------------------------------------


def _evidence(out: Path, opts: Options) -> dict:
    ev: dict = {"dt_1ms": {}, "thresholds": {}, "linear": {}}
    jobs = [rd.Job(str(out / "evidence" / "dt1ms" / fig / law), ("engine=inproc", *sets, "timing.dt=0.001"),
                   opts.duration) for fig, laws in CASES.items() for law, sets in laws.items()]
    limits = (10.0, 1.0)
    jobs += [rd.Job(str(out / "evidence" / f"thresholds{limit:g}"),
                    ("engine=inproc", *CASES["fig4"]["mtj"], f"controller.e_max={limit}",
                     f"controller.edot_max={limit}"), opts.duration) for limit in limits]
    done = iter(rd.pool_map(rd.run_job, jobs, opts.workers))  # in-process runs, independent: in parallel
    for fig, laws in CASES.items():
        ev["dt_1ms"][fig] = {law: _short(next(done)) for law in laws}
    for limit in limits:
        ev["thresholds"][f"e_max={limit:g}"] = _short(next(done))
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
    if any(c.get("readings") for c in claims_list):
        return reading_claims_table(claims_list)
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
    lines += _reading_report(r)
    lines += ["", "## Figures", ""] + [f"![{alt}]({name})" for name, alt in plots]
    md = "\n".join(lines) + "\n"
    (out / "example1.md").write_text(md)
    (out / "example1.html").write_text(markdown_to_html(md, out, "Example 1"))


# -- the readings: continuous, identified, and the 10 ms controller -------------------------------------


def _readings(out: Path, opts: Options, r: dict) -> None:
    """The continuous column (each case on its ladder of substeps), the delayed loop's analysis, the
    identification and the column at its parameters, the 10 ms controller study, and every claim under
    each reading (``claims[i]["readings"]``)."""
    columns = {"sampled": {fig: r[fig] for fig in CASES}}
    if opts.readings:
        steps = rd.steps_until(opts.finest_step)
        by_fig = rd.steps_by_figure(opts.finest_step)
        r["continuous_steps"] = {fig: list(v) for fig, v in by_fig.items()}
        columns["continuous"] = rd.continuous_cases(out / "continuous", opts.duration, steps, opts.workers,
                                                    steps_by_fig=by_fig)
        r["continuous"] = columns["continuous"]
        r["delayed_loop"] = rd.delayed_loop()
        if opts.identify:
            fig4 = columns["continuous"]["fig4"]
            extra = []
            if all(not s.get("partial") for s in fig4.values()) and opts.duration >= ident.T_MIN:
                extra.append({"reading": "continuous", "e_max": 1000.0, "edot_max": 1000.0,
                              "series": {law: s["series"] for law, s in fig4.items()},
                              "note": "the scenario's thresholds, from the continuous column"
                                      + ("" if all(s.get("converged") for s in fig4.values()) else
                                         " (not every case converged)")})
            r["identification"] = ident.identify(out / "identify", workers=opts.workers, steps=steps,
                                                 extra_points=extra)
            best = r["identification"].get("best")
            if best:
                columns["identified"] = _identified_cases(out / "identified", r, opts, steps)
                r["identified"] = columns["identified"]
    if opts.design and opts.duration < 2 * rd.TRACK_FROM_S:
        r["design_skipped"] = f"runs of {opts.duration:g} s are too short for the 10 ms study"
    elif opts.design:
        r["design"] = design.study(out / "design", duration=opts.duration, workers=opts.workers)
        r["design"]["headline"] = design.headline(r["design"])
        r["design"]["recommended"] = design.recommended(r["design"])
    if len(columns) == 1:  # the sampled reading alone: the claims as they are
        return
    by_reading = {name: {c["id"]: c for c in claims(res, metric=TRACKING)} for name, res in columns.items()}
    for c in r["claims"]:
        c["readings"] = {}
        for name, table in by_reading.items():
            m = table[c["id"]]
            entry = {k: m.get(k) for k in ("measured", "holds", "incomplete")}
            entry["why"] = c.get("why", "") if name == "sampled" else _why_reading(m, columns[name], r, name)
            c["readings"][name] = entry


def _identified_cases(out: Path, r: dict, opts: Options, steps: tuple[float, ...]) -> dict:
    """Every case at the identified thresholds and duration, under the identified reading: Fig. 4's are
    the fit's own runs read at the identified duration; Figs. 2 and 3 run at it."""
    idn = r["identification"]
    best = idn["best"]
    extra = (f"controller.e_max={best['e_max']:g}", f"controller.edot_max={best['edot_max']:g}")
    duration = round(best["T"], 2)
    runs = idn.get("_summaries", {})
    key = (best["reading"], "mtj", best["e_max"], best["edot_max"])
    if key in runs:
        fig4 = {law: runs[(best["reading"], law, None, None)] for law in ident.FIXED}
        fig4["mtj"] = runs[key]
    else:  # the scenario's own thresholds: the continuous column's runs
        fig4 = dict(r["continuous"]["fig4"])
    fig4 = {law: rd.truncate(fig4[law], duration) if not fig4[law].get("partial") else fig4[law]
            for law in CASES["fig4"]}
    others = tuple(fig for fig in CASES if fig != "fig4")
    if best["reading"] == "continuous":
        rest = rd.continuous_cases(out, duration, steps, opts.workers, extra, figs=others,
                                   steps_by_fig=rd.steps_by_figure(steps[-1]))
    else:
        jobs = [rd.Job(str(out / fig / law), (*ident.SAMPLED, *CASES[fig][law], *extra), duration)
                for fig in others for law in CASES[fig]]
        done = iter(rd.pool_map(rd.run_job, jobs, opts.workers))
        rest = {fig: {law: next(done) for law in CASES[fig]} for fig in others}
    return {**rest, "fig4": fig4}


CLAIM_CASES = {"fig2": (("fig2", "tj"), ("fig2", "mtj")), "fig3": (("fig3", "tj"), ("fig3", "mtj")),
               "fig4": (("fig4", "tj"), ("fig4", "mtj")), "fig4_mb2": (("fig4", "mtj"), ("fig4", "mb2")),
               "fig4_peaks": tuple(("fig4", law) for law in ("tj", "mtj", "mb1", "mb2"))}


def _claim_cases(cid: str) -> tuple[tuple[str, str], ...]:
    if cid.startswith("energy_"):
        return (("fig4", cid.split("_", 1)[1]),)
    return CLAIM_CASES.get(cid, ())


def _why_reading(claim: dict, res: dict, r: dict, reading: str) -> str:
    """Why a claim holds or not under the continuous or identified reading: from that column's runs."""
    parts = []
    cases = _claim_cases(claim["id"])
    for fig, law in cases:
        s = res[fig][law]
        if s.get("partial"):
            parts.append(f"{LABELS[law]} of {fig}: {did_not_complete(s)}")
        elif s.get("converged") is False:
            ch = s.get("change") or {}
            detail = ", ".join(f"{k.replace('rms_error_', '').replace('_m', '')} {v * 100:.1f} %"
                               for k, v in ch.items() if v is not None)
            parts.append(f"{LABELS[law]} of {fig} did not converge by a substep of {s['substep'] * 1e3:g} ms"
                         + (f" (last halving: {detail})" if detail else ""))
    cid = claim["id"]
    if cid in ("fig2", "fig3", "fig4"):
        a, b = res[cid]["tj"].get("rms_error_steady_m"), res[cid]["mtj"].get("rms_error_steady_m")
        if a and b:
            parts.append(f"over t ≥ 2 s the ratio is {a / b:.2f} (MTJ's initial error decays with Kd/Kp = 2 s)")
        k = res[cid]["mtj"].get("k_mean")
        if k is not None:
            parts.append(f"MTJ's mean k {k:.4f}")
    elif cid == "fig4_mb2":
        parts.append("MB case 2's error is set by its slow pole −Kp/Kd = −0.5 s⁻¹")
    elif cid.startswith("energy_"):
        law = cid.split("_", 1)[1]
        s = res["fig4"][law]
        if s.get("energy_J") and s.get("sim_s"):
            rate = s["energy_J"] / s["sim_s"]
            parts.append(f"{s['energy_J']:.1f} J over {s['sim_s']:g} s ({rate:.2f} J/s: {PAPER_ENERGY_J[law]:g} J "
                         f"at {PAPER_ENERGY_J[law] / rate:.1f} s)")
    elif cid == "fig4_peaks":
        peaks = [f"{LABELS[law]} {max(res['fig4'][law]['peak_tau']):.1f}" for law in res["fig4"]
                 if res["fig4"][law].get("peak_tau")]
        parts.append("peaks " + ", ".join(peaks) + " N·m")
    if reading == "identified" and r.get("identification", {}).get("best"):
        b = r["identification"]["best"]
        parts.append(f"at e_max = {b['e_max']:g} m, ė_max = {b['edot_max']:g} m/s, T = {b['T']:.2f} s")
    return "; ".join(parts)


def _cell(entry: dict | None) -> str:
    if entry is None:
        return "not run"
    if entry.get("incomplete"):
        return f"not measured ({entry['incomplete']})"
    if entry.get("measured") is None:
        return "not measured"
    verdict = "yes" if entry["holds"] else "**no**"
    return f"{_fmt(entry['measured'])} ({verdict})"


def reading_claims_table(claims_list: list[dict]) -> list[str]:
    """The claims with a column per reading: the figure and whether it holds."""
    present = [name for name in READINGS if any(name in c.get("readings", {}) for c in claims_list)]
    lines = ["| paper | measure (criterion) | " + " | ".join(READING_LABELS[n] for n in present) + " |",
             "|---|---|" + "---|" * len(present)]
    for c in claims_list:
        cells = [_cell(c["readings"].get(n)) for n in present]
        lines.append(md_row([c["statement"], f"{c['unit']} ({c['criterion']})", *cells]))
    return lines


def _jsonable(r: dict) -> dict:
    """The results without the per-row series (they are in the runs' ticks.csv)."""

    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k != "series" and not str(k).startswith("_")}
        if isinstance(v, list):
            return [strip(x) for x in v]
        if isinstance(v, complex):
            return [v.real, v.imag]
        return v

    return strip(r)


def _reading_figures(out: Path, r: dict) -> list[tuple[str, str]]:
    plots: list[tuple[str, str]] = []
    for name in ("continuous", "identified"):
        res = r.get(name)
        if not res:
            continue
        for fig, laws in res.items():
            cols = list(laws)
            f, axes = plt.subplots(2, len(cols), sharex=True, figsize=(3.2 * len(cols), 4.4), squeeze=False)
            for j, law in enumerate(cols):
                path = Path(laws[law]["out"]) / "ticks.csv"
                if not path.exists():
                    continue
                t = read_ticks(path)
                shown = t["t"] < laws[law].get("sim_s", np.inf) - 1e-9  # a run read at a shorter duration
                for i, axis in enumerate("xy"):
                    ax = axes[i][j]
                    ax.plot(t["t"][shown], t[f"e[{i + 1}]"][shown], lw=1)
                    ax.axhline(0, color="0.7", lw=0.6)
                    ax.grid(alpha=0.3)
                    if j == 0:
                        ax.set_ylabel(f"e({axis}) / m")
                    if i == 0:
                        sub = laws[law].get("substep")
                        ax.set_title(f"({'abcd'[j]}) {LABELS[law]}" + (f", h = {sub * 1e3:g} ms" if sub else ""),
                                     fontsize=9)
                    else:
                        ax.set_xlabel("t / s")
            f.suptitle(f"{fig.replace('fig', 'Fig. ')}, {READING_LABELS[name]}")
            plots.append((save_figure(f, out / f"{fig}_errors_{name}.png", dpi=100), f"{fig} errors, {name}"))
        laws = res["fig4"]
        f, axes = plt.subplots(1, len(laws), sharey=True, figsize=(3.2 * len(laws), 3), squeeze=False)
        for j, law in enumerate(laws):
            path = Path(laws[law]["out"]) / "ticks.csv"
            if path.exists():
                t = read_ticks(path)
                shown = t["t"] < laws[law].get("sim_s", np.inf) - 1e-9
                for i in (1, 2):
                    axes[0][j].plot(t["t"][shown], t[f"tau[{i}]"][shown], lw=0.8, label=f"τ{i}")
            axes[0][j].set_title(LABELS[law])
            axes[0][j].set_xlabel("t / s")
            axes[0][j].grid(alpha=0.3)
        axes[0][0].set_ylabel("τ / N·m")
        axes[0][0].legend(fontsize=8)
        plots.append((save_figure(f, out / f"fig4_torques_{name}.png", dpi=100), f"Fig. 4 torques, {name}"))
    if r.get("continuous"):
        f, axes = plt.subplots(1, 2, figsize=(10, 3.4))
        for law, s in r["continuous"]["fig4"].items():
            rungs = [g for g in s.get("ladder", []) if g["completed"]]
            h = [g["substep"] * 1e3 for g in rungs]
            axes[0].loglog(h, [g["energy_J"] for g in rungs], "o-", label=LABELS[law])
            axes[1].loglog(h, [(g["rms_error_tracking_m"] or np.nan) * 1e3 for g in rungs], "o-", label=LABELS[law])
        for paper in PAPER_ENERGY_J.values():
            axes[0].axhline(paper, color="0.6", lw=0.5, ls=":")
        axes[0].set_ylabel("energy / J")
        axes[1].set_ylabel(f"tracking RMS (t ≥ {rd.TRACK_FROM_S:g} s) / mm")
        for ax in axes:
            ax.set_xlabel("substep h / ms")
            ax.invert_xaxis()
            ax.grid(alpha=0.3, which="both")
        axes[0].legend(fontsize=8)
        f.suptitle("Continuous reading, Fig. 4: the figures as the substep shrinks")
        plots.append((save_figure(f, out / "continuous_convergence.png", dpi=100),
                      "convergence of the continuous reading"))
    idn = r.get("identification")
    if idn and idn.get("table"):
        grid = idn["grid"]
        f, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        finite = [row["cost"] for row in idn["table"] if np.isfinite(row["cost"])]
        top = np.log10(1 + max(finite)) if finite else 1.0
        for ax, reading in zip(axes, ident.READINGS, strict=True):
            cost = np.full((len(grid["e_max"]), len(grid["edot_max"])), np.nan)
            for row in idn["table"]:
                if row["reading"] == reading and row["e_max"] in grid["e_max"] and row["edot_max"] in grid["edot_max"]:
                    cost[grid["e_max"].index(row["e_max"]), grid["edot_max"].index(row["edot_max"])] = row["cost"]
            im = ax.imshow(np.log10(np.where(np.isfinite(cost), cost, np.nan) + 1), origin="lower", cmap="viridis",
                           vmin=0.0, vmax=top)
            ax.set_xticks(range(len(grid["edot_max"])), [f"{v:g}" for v in grid["edot_max"]])
            ax.set_yticks(range(len(grid["e_max"])), [f"{v:g}" for v in grid["e_max"]])
            ax.set_xlabel("ė_max / (m/s)")
            ax.set_ylabel("e_max / m")
            ax.set_title(f"{reading}: log10(1 + cost)")
            f.colorbar(im, ax=ax)
        plots.append((save_figure(f, out / "identification_cost.png", dpi=100), "identification cost"))
    d = r.get("design")
    if d:
        f, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        lin = d["linear"]
        axes[0].plot([x["ratio"] for x in lin], [x["k_boundary"] for x in lin], "o-", label="k boundary (linear)")
        for ratio in design.RATIOS:
            good = [x["k"] for x in d["runs"].values() if x.get("variant") == "leaky" and x["ratio"] == ratio
                    and x["beats_tj_same_gains"] and x["beats_tj_at_peak"]]
            axes[0].plot([ratio] * len(good), good, "g.", ms=8)
            bad = [x["k"] for x in d["runs"].values() if x.get("variant") == "leaky" and x["ratio"] == ratio
                   and not x["stable"]]
            axes[0].plot([ratio] * len(bad), bad, "rx", ms=6)
        axes[0].set_xscale("log")
        axes[0].set_xlabel("Δt·Kp/Kd")
        axes[0].set_ylabel("constant k")
        axes[0].set_title("sampled MTJ: green beats TJ, red unstable", fontsize=10)
        axes[0].grid(alpha=0.3)
        front = d["tj_frontier"]
        axes[1].plot([x["peak"] for x in front], [x["rms_error_tracking_m"] * 1e3 for x in front], "k^-",
                     label="TJ (stable at 10 ms)")
        for variant, marker in (("leaky", "o"), ("accel", "s"), ("thresholds", "d")):
            pts = [(x["peak"], x["rms_error_tracking_m"] * 1e3) for x in d["runs"].values()
                   if x.get("variant") == variant and x["stable"]]
            if pts:
                axes[1].plot(*zip(*pts, strict=True), marker, ls="none", label=f"MTJ {variant}")
        axes[1].set_xscale("log")
        axes[1].set_yscale("log")
        axes[1].set_xlabel("peak |τ| / N·m")
        axes[1].set_ylabel("tracking RMS / mm")
        axes[1].legend(fontsize=8)
        axes[1].grid(alpha=0.3, which="both")
        axes[1].set_title("sampled at 10 ms, Fig. 4 trajectory")
        plots.append((save_figure(f, out / "sampled_design.png", dpi=100), "what to do on a 10 ms controller"))
    return plots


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


def _reading_report(r: dict) -> list[str]:
    lines: list[str] = []
    if any(c.get("readings") for c in r["claims"]):
        lines += ["", "## The claims under each reading", "",
                  f"Errors are the tracking RMS |e| over t ≥ {rd.TRACK_FROM_S:g} s (after 2.5 time constants Kd/Kp of "
                  "MTJ's eq. (17) transient; the runs table keeps t ≥ 2 s). Sampled: the runs over the bus above. "
                  "Continuous: in-process, the laws evaluated every substep h with MTJ's memory F(t − 10 ms), "
                  "h halved until the figures agree (energy and peak within 1 %, errors within 2 % or 0.1 mm). "
                  "Identified: the same at the fitted thresholds and duration.", ""]
        lines += conclusion(r)
        lines += [""]
        for c in r["claims"]:
            lines.append(f"- **{c['statement']}**")
            for name, entry in c["readings"].items():
                why = entry.get("why") or ""
                verdict = ("not measured" if entry.get("incomplete") or entry.get("measured") is None else
                           "holds" if entry["holds"] else "does not hold")
                lines.append(f"  - {READING_LABELS[name]}: {verdict}" + (f" — {why}" if why else ""))
    if r.get("continuous"):
        lines += ["", "## Continuous reading: convergence of each case", "",
                  "| case | law | substep / ms | energy / J | tracking RMS / mm | peak τ / N·m | converged |",
                  "|---|---|---|---|---|---|---|"]
        for fig, laws in r["continuous"].items():
            for law, s in laws.items():
                for g in s.get("ladder", []):
                    peak = "/".join(f"{p:.1f}" for p in g.get("peak_tau") or [])
                    final = g["substep"] == s["substep"]
                    lines.append(f"| {fig} | {LABELS[law]} | {g['substep'] * 1e3:g} | {_fmt(g['energy_J'])} | "
                                 f"{mm(g['rms_error_tracking_m'])} | {peak} | "
                                 f"{('yes' if s['converged'] else 'no') if final else ''} |")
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
            pade = "; ".join(f"{p['order']}: {_fmt(p['max_relative_gap'])} ({p['roots_compared']} roots)"
                             for p in v["pade"])
            lines.append(f"| {k} | {low} | {chain} | {v['chain_asymptote']:.3g} | {v['abscissa']:.3g} | {pade} |")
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
                lines.append(f"| {k} | {g['substep'] * 1e3:g} | {g['growth_per_s']:.3f} | "
                             f"{g['chain_rate_predicted']:.3f} |")
            lines.append(f"| {k} | 10 (sampled) | {v['sampled_10ms']['growth_per_s']:.3f} | |")
    idn = r.get("identification")
    if idn and idn.get("best"):
        b = idn["best"]
        lines += ["", "## The unstated parameters, identified", "",
                  f"Grid: reading × e_max {idn['grid']['e_max']} × ė_max {idn['grid']['edot_max']}, each MTJ run "
                  f"{idn['duration_max_s']:g} s (continuous: on its ladder), every duration T from "
                  f"{ident.T_MIN:g} s to the run's length from the same runs. Residuals in units of the paper's "
                  "precision (energies σ = 1 %, ratio and peaks σ = 0.25 in log).", "",
                  "Best fit: " + ", ".join(f"{k} = {_fmt(b[k])}"
                                           for k in ("reading", "e_max", "edot_max", "T", "cost")),
                  "", "| residual | value |", "|---|---|"]
        lines += [f"| {k} | {v:+.3f} |" for k, v in b["residuals"].items()]
        lines += ["", "| reading | e_max | ė_max | best T / s | cost | note |", "|---|---|---|---|---|---|"]
        for row in sorted(idn["table"], key=lambda x: (x["reading"], x["e_max"], x["edot_max"])):
            lines.append(f"| {row['reading']} | {row['e_max']:g} | {row['edot_max']:g} | {_fmt(row['T'])} | "
                         f"{_fmt(row['cost'])} | {row.get('note', '')} |")
        lines += ["", "Sharpness (profile: the lowest cost at each value):", ""]
        for name, prof in idn["profiles"].items():
            lines.append(f"- {name}: " + ", ".join(f"{k}: {_fmt(v)}" for k, v in prof.items()))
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
            lines.append(f"| {name} | {'yes' if x['stable'] else 'no'} | {'' if rho is None else f'{rho:.5f}'} | "
                         f"{mm(x['rms_error_tracking_m'])} | "
                         f"{_fmt(x['peak'])} | {_fmt(x['energy_J'])} | {_yn(x.get('beats_tj_same_gains'))} | "
                         f"{_yn(x.get('beats_tj_at_peak'))} |")
    return lines


def _yn(v) -> str:
    return "" if v is None else ("yes" if v else "no")
