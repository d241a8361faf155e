"""Figures both paper studies draw: error grids (a column per law, a row per task axis), torques side by
side, and the regulating factor over time. Each takes what to draw and returns the saved file's name."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mtjsim.engine.report import save_figure
from mtjsim.engine.results import read_ticks


@dataclass(frozen=True)
class Panel:
    """One column of a grid: its title and its run's ticks.csv (missing: left empty), drawn up to `until`
    (a run read at a shorter duration than it ran)."""

    title: str
    ticks: Path
    until: float = np.inf

    def read(self) -> dict | None:
        if not self.ticks.exists():
            return None
        t = read_ticks(self.ticks)
        shown = t["t"] < self.until - 1e-9
        return {k: np.asarray(v)[shown] for k, v in t.items()}


def error_grid(path: Path, panels: Sequence[Panel], components: Sequence[tuple[str, str]], suptitle: str, *,
               scale: float = 1.0, vline: float | None = None, zero_line: bool = True, title_size: float | None = None,
               height: float = 4.4, width: float = 3.2, dpi: int = 100) -> str:
    """A row per (column of ticks.csv, y label) in `components`, a column per panel."""
    f, axes = plt.subplots(len(components), len(panels), sharex=True, figsize=(width * len(panels), height),
                           squeeze=False)
    for j, panel in enumerate(panels):
        t = panel.read()
        for i, (column, ylabel) in enumerate(components):
            ax = axes[i][j]
            if t is not None:
                ax.plot(t["t"], t[column] * scale, lw=1 if zero_line else 0.8)
            if zero_line:
                ax.axhline(0, color="0.7", lw=0.6)
            if vline is not None:
                ax.axvline(vline, color="0.6", lw=0.6, ls="--")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(ylabel)
        axes[0][j].set_title(panel.title, fontsize=title_size)
        axes[-1][j].set_xlabel("t / s")
    f.suptitle(suptitle)
    return save_figure(f, path, dpi=dpi)


def torques(path: Path, panels: Sequence[Panel], columns: Sequence[tuple[str, str]], *, ylabel: str = "τ / N·m",
            title_size: float | None = None, dpi: int = 100) -> str:
    """Each panel's torques (column, legend label) on its own scale (one unstable law would flatten the
    others), one row."""
    f, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3), squeeze=False)
    for j, panel in enumerate(panels):
        t = panel.read()
        if t is not None:
            for column, label in columns:
                axes[0][j].plot(t["t"], t[column], lw=0.8, label=label)
        axes[0][j].set_title(panel.title, fontsize=title_size)
        axes[0][j].set_xlabel("t / s")
        axes[0][j].grid(alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    axes[0][0].legend(fontsize=8)
    return save_figure(f, path, dpi=dpi)


def regulating_factor(path: Path, curves: Sequence[tuple[str, Path, Sequence[str]]], title: str, *,
                      ylabel: str = "k", dpi: int = 100) -> str:
    """MTJ's regulating factor over time: per curve (legend label, ticks.csv, its k columns: averaged)."""
    f, ax = plt.subplots(figsize=(7, 2.8))
    for label, ticks, columns in curves:
        t = read_ticks(ticks)
        k = np.column_stack([t[c] for c in columns]).mean(axis=1)
        ax.plot(t["t"], k, lw=1 if len(columns) == 1 else 0.8, label=label)
    ax.set_xlabel("t / s")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return save_figure(f, path, dpi=dpi)
