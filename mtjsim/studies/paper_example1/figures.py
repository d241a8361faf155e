"""Example 1's figures: the runs' errors, torques and regulating factor (the kit's figure helpers), the
error norms on one scale, each reading's columns, the continuous ladders' convergence, the identification's
cost and the 10 ms controller study."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mtjsim.engine.report import save_figure
from mtjsim.engine.results import read_ticks
from mtjsim.studies.kit import completed
from mtjsim.studies.kit.figures import Panel, error_grid, regulating_factor, torques
from mtjsim.studies.paper_example1 import cases as cs
from mtjsim.studies.paper_example1 import identify as ident
from mtjsim.studies.paper_example1 import readings as rd
from mtjsim.studies.paper_example1 import sampled_design as design
from mtjsim.studies.paper_example1.cases import LABELS, OMEGA, PAPER_ENERGY_J, READING_LABELS

XY = (("e[1]", "e(x) / m"), ("e[2]", "e(y) / m"))
TAU = (("tau[1]", "τ1"), ("tau[2]", "τ2"))


def figures(out: Path, r: dict) -> list[tuple[str, str]]:
    """The figures of the runs over the bus: (file name, caption) each."""
    plots = []
    for fig, laws in cs.CASES.items():
        panels = [Panel(f"({'abcd'[j]}) {LABELS[law]}", out / "runs" / fig / law / "ticks.csv")
                  for j, law in enumerate(laws)]
        name = error_grid(out / f"{fig}_errors.png", panels, XY,
                          f"{fig.replace('fig', 'Fig. ')}: tracking errors, ω = {OMEGA[fig]:g} rad/s")
        plots.append((name, f"{fig} errors"))
    plots.append((_error_norms(out, r), "Fig. 4 error norms, one scale"))
    # each law on its own scale; a clipped command is said in its title
    panels = []
    for law in cs.CASES["fig4"]:
        clipped = r["fig4"][law].get("cmd_clipped_ticks", 0)
        panels.append(Panel(LABELS[law] + (f"\n(command clipped in {clipped} ticks)" if clipped else ""),
                            out / "runs" / "fig4" / law / "ticks.csv"))
    plots.append((torques(out / "fig4_torques.png", panels, TAU, title_size=9), "Fig. 4 torques"))
    curves = [(f"{fig} k11", out / "runs" / fig / "mtj" / "ticks.csv", ("k[1]",)) for fig in cs.CASES]
    plots.append((regulating_factor(out / "mtj_k.png", curves, "MTJ regulating factor"), "MTJ regulating factor"))
    return plots


def _error_norms(out: Path, r: dict) -> str:
    """|e| of every Fig. 4 law on one log scale: the comparison the per-law panels cannot show."""
    f, ax = plt.subplots(figsize=(7, 3.2))
    for law in cs.CASES["fig4"]:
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


def reading_figures(out: Path, r: dict) -> list[tuple[str, str]]:
    """The continuous and identified columns' errors and torques, the ladders' convergence, the
    identification's cost and the 10 ms controller study."""
    plots: list[tuple[str, str]] = []
    for name in ("continuous", "identified"):
        res = r.get(name)
        if not res:
            continue
        for fig, laws in res.items():
            panels = []
            for j, law in enumerate(laws):
                sub = laws[law].get("substep")
                panels.append(Panel(f"({'abcd'[j]}) {LABELS[law]}" + (f", h = {sub * 1e3:g} ms" if sub else ""),
                                    Path(laws[law]["out"]) / "ticks.csv", laws[law].get("sim_s", np.inf)))
            plots.append((error_grid(out / f"{fig}_errors_{name}.png", panels, XY,
                                     f"{fig.replace('fig', 'Fig. ')}, {READING_LABELS[name]}", title_size=9),
                          f"{fig} errors, {name}"))
        laws = res["fig4"]
        panels = [Panel(LABELS[law], Path(laws[law]["out"]) / "ticks.csv", laws[law].get("sim_s", np.inf))
                  for law in laws]
        plots.append((torques(out / f"fig4_torques_{name}.png", panels, TAU), f"Fig. 4 torques, {name}"))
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
