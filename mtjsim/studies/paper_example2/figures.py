"""Example 2's figures: Fig. 6 (the first end effector's errors: the kit's error grid), Fig. 7 (thrusters
and base torques, saturation marked) for each reading, and MTJ's regulating factor (the kit's)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from controller.capture import EE1
from mtjsim.engine.report import save_figure
from mtjsim.engine.results import read_ticks
from mtjsim.studies.kit.figures import Panel, error_grid, regulating_factor
from mtjsim.studies.paper_example2.cases import CASES, PANELS, THRUSTERS, TORQUES


def along_figure(out: Path, r: dict) -> tuple[str, str] | None:
    """Each law's sampled spectral radius along the manoeuvre (:mod:`.along`), a panel per dt."""
    along = r.get("along") or {}
    if not along:
        return None
    f, axes = plt.subplots(1, len(along), figsize=(5.2 * len(along), 3.2), squeeze=False)
    for ax, (key, laws) in zip(axes[0], along.items(), strict=True):
        for law, rows in laws.items():
            ax.semilogy([x["t"] for x in rows], [x["spectral_radius"] for x in rows], lw=1, label=PANELS[law][4:])
        ax.axhline(1.0, color="r", lw=0.7, ls=":")
        ax.axvline(r["t_switch"], color="0.6", lw=0.6, ls="--")
        ax.set_title(f"sampled at {key}")
        ax.set_xlabel("t / s")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("spectral radius (red: 1)")
    f.suptitle("Each law's sampled loop linearised along the manoeuvre (dashed: the switch)")
    return save_figure(f, out / "along.png", dpi=100), "Spectral radius along the manoeuvre"


def figures(out: Path, r: dict) -> list[tuple[str, str]]:
    """Figs. 6 and 7 of each reading, MTJ's regulating factor and the spectral radius along the manoeuvre:
    (file name, caption) each."""
    plots = []
    limits = np.array(r["limits"])
    for reading, block in r["readings"].items():
        laws = [law for law in CASES if law in block["metrics"]]
        if not laws:
            continue
        panels = [Panel(PANELS[law], Path(block["ticks"][law])) for law in laws]
        components = [(f"e[{EE1.start + 1 + i}]", f"e₁({axis}) / mm") for i, axis in enumerate("xyz")]
        name = error_grid(out / f"fig6_{reading}.png", panels, components,
                          f"Fig. 6: first end effector's errors, {block['label']} (dashed: the switch)", scale=1e3,
                          vline=r["t_switch"], zero_line=False, width=3.4, height=6)
        plots.append((name, f"Fig. 6, {block['label']}"))

        f, axes = plt.subplots(len(laws), 2, sharex=True, figsize=(10, 2.6 * len(laws)), squeeze=False)
        for j, law in enumerate(laws):
            t = read_ticks(Path(block["ticks"][law]))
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
    curves = [(f"base position, {block['label']}", Path(block["ticks"]["mtj"]), ("k[1]", "k[2]", "k[3]"))
              for block in r["readings"].values() if "mtj" in block["metrics"]]
    if curves:
        plots.append((regulating_factor(out / "mtj_k.png", curves, "MTJ regulating factor of the base position",
                                        ylabel="k (mean of 3)"), "MTJ regulating factor"))
    along = along_figure(out, r)
    if along:
        plots.append(along)
    return plots
