"""A sweep's figures, per block, from its results table's rows: heatmaps over two swept columns (with the
linear analysis' boundary drawn over them), scatter plots, and distributions by group. Each returns the
file names it wrote into the sweep's folder.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm, TwoSlopeNorm

from mtjsim.engine.report import save_figure
from mtjsim.studies.sweep_analysis import Linearisation, k_boundary_curve, rho_map
from mtjsim.studies.sweep_spec import Sweep
from mtjsim.studies.sweep_table import distribution_stats, number

DEFAULT_DISTRIBUTIONS = ("rms_error_steady_m", "energy_J")


def _edges(values: np.ndarray, log: bool) -> np.ndarray:
    v = np.log10(values) if log else values
    if len(v) == 1:
        e = np.array([v[0] - 0.5, v[0] + 0.5]) if not log else np.array([v[0] - 0.25, v[0] + 0.25])
    else:
        mid = (v[1:] + v[:-1]) / 2
        e = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    return 10**e if log else e


def _grid(rows: list[dict], x: str, y: str, value: str):
    xs = sorted({number(r.get(x)) for r in rows if math.isfinite(number(r.get(x)))})
    ys = sorted({number(r.get(y)) for r in rows if math.isfinite(number(r.get(y)))})
    z = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        xv, yv, zv = number(r.get(x)), number(r.get(y)), r.get(value)
        if not (math.isfinite(xv) and math.isfinite(yv)):
            continue
        if isinstance(zv, bool):
            zv = float(zv)
        z[ys.index(yv), xs.index(xv)] = number(zv)
    return np.array(xs), np.array(ys), z


def _is_log(values: np.ndarray, requested: bool | None) -> bool:
    if requested is not None:
        return requested
    v = values[np.isfinite(values)]
    return bool(v.size > 2 and v.min() > 0 and v.max() / v.min() > 30)

def overlay_k_ratio(ax, sweep: Sweep, block: str, lin: Linearisation, xlim) -> dict:
    """The analysis' k boundary over Δt·Kp/Kd (at the block's Kd) and the paper's k·Δt·Kp/Kd = 2."""
    ratios = np.geomspace(max(xlim[0], 1e-6), xlim[1], 60)
    kb = k_boundary_curve(sweep, block, lin, ratios)
    ax.plot(ratios, kb, "k-", lw=2, label="analysis: largest stable constant k")
    ax.plot(ratios, 2 / ratios, "g--", lw=1.5, label="paper: k·Δt·Kp/Kd = 2")
    return {"ratios": ratios.tolist(), "k_boundary": kb.tolist()}


def overlay_kp_kd(ax, sweep: Sweep, block: str, lin: Linearisation, xlim, ylim) -> dict:
    """The analysis' ρ = 1 contour over (Kd, Kp) at the block's law (its k for MTJ); on linear axes that
    reach zero or below, over the positive gains (from a ten-thousandth of the largest)."""
    kds = np.geomspace(max(xlim[0], xlim[1] * 1e-4), xlim[1], 45)
    kps = np.geomspace(max(ylim[0], ylim[1] * 1e-4), ylim[1], 45)
    rho, k = rho_map(sweep, block, lin, kds, kps)
    ax.contour(kds, kps, rho, levels=[1.0], colors="k", linewidths=2)
    ax.plot([], [], "k-", lw=2, label=f"analysis: ρ = 1 (k = {k:g})" if k is not None else "analysis: ρ = 1")
    return {"kd": kds.tolist(), "kp": kps.tolist(), "stable_cells": int((rho < 1).sum())}


def _overlay(ax, kind: str | None, sweep: Sweep, block: str, lin: Linearisation, xlim, ylim) -> None:
    if kind == "k_ratio":
        overlay_k_ratio(ax, sweep, block, lin, xlim)
        ax.set_ylim(*ylim)
    elif kind == "kp_kd":
        overlay_kp_kd(ax, sweep, block, lin, xlim, ylim)

def _value_norm(value: str, z: np.ndarray):
    finite = z[np.isfinite(z)]
    if value in ("growth_rate_per_s",) and finite.size:
        lim = max(float(np.nanmax(np.abs(finite))), 1e-9)
        return "RdBu_r", TwoSlopeNorm(0.0, -lim, lim)
    if value in ("growth_per_tick", "rho_analysis") and finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        return "RdBu_r", TwoSlopeNorm(1.0, min(lo, 1 - 1e-9), max(hi, 1 + 1e-9))
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 30:
        return "viridis", LogNorm(finite.min(), finite.max())
    return "viridis", None


def heatmap(sweep: Sweep, block: str, rows: list[dict], out: Path, lin: Linearisation) -> list[str]:
    opts = sweep.block(block).options
    spec = opts["heatmap"]
    x, y = spec["x"], spec["y"]
    values = spec.get("values") or ["rms_error_steady_m"]
    names: list[str] = []
    done = [r for r in rows if r["status"] in ("ok", "failed")]
    if not done:
        return names
    for value in values:
        xs, ys, z = _grid(done, x, y, value)
        if not xs.size or not ys.size:
            continue
        logx, logy = _is_log(xs, spec.get("logx")), _is_log(ys, spec.get("logy"))
        fig, ax = plt.subplots(figsize=(7.2, 5.0))
        cmap, norm = _value_norm(value, z)
        m = ax.pcolormesh(_edges(xs, logx), _edges(ys, logy), np.ma.masked_invalid(z), cmap=cmap, norm=norm,
                          shading="flat")
        fig.colorbar(m, ax=ax, label=value)
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        xlim, ylim = ax.get_xlim(), ax.get_ylim()
        _overlay(ax, spec.get("overlay"), sweep, block, lin, xlim, ylim)
        bad = [r for r in done if r.get("verdict") == "disagree"]
        if bad:
            ax.plot([number(r.get(x)) for r in bad], [number(r.get(y)) for r in bad], "kx", ms=9, mew=2,
                    label="simulation disagrees with the analysis")
        failed = [r for r in done if r["status"] != "ok"]
        if failed:
            ax.plot([number(r.get(x)) for r in failed], [number(r.get(y)) for r in failed], "o", mfc="none", mec="m",
                    ms=8, label="run failed (value from its partial log)")
        _frame(ax, xlim, ylim, x, y, f"{sweep.name} / {block}: {value}")
        names.append(save_figure(fig, out / f"{block}_heatmap_{_safe(value)}.png"))
    return names


def _frame(ax, xlim, ylim, x: str, y: str, title: str) -> None:
    """A heatmap's or scatter's axes: the limits kept (an overlay may reach beyond them), labels, title, legend."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title, fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")


def scatter(sweep: Sweep, block: str, rows: list[dict], out: Path, lin: Linearisation) -> list[str]:
    opts = sweep.block(block).options
    spec = opts["scatter"]
    x, y, color = spec["x"], spec["y"], spec.get("color", "rms_error_steady_m")
    done = [r for r in rows if r["status"] in ("ok", "failed") and math.isfinite(number(r.get(x)))
            and math.isfinite(number(r.get(y)))]
    if not done:
        return []
    xs = np.array([number(r.get(x)) for r in done])
    ys = np.array([number(r.get(y)) for r in done])
    fig, ax = plt.subplots(figsize=(7.2, 5.0))
    if all(isinstance(r.get(color), int | float) and not isinstance(r.get(color), bool) for r in done):
        cs = np.array([number(r.get(color)) for r in done])
        cmap, norm = _value_norm(color, cs)
        m = ax.scatter(xs, ys, c=cs, cmap=cmap, norm=norm, s=36, edgecolors="k", linewidths=0.4)
        fig.colorbar(m, ax=ax, label=color)
    else:  # a category (e.g. the case): one colour each
        labels = [str(r.get(color)) for r in done]
        for label in dict.fromkeys(labels):
            sel = np.array([lab == label for lab in labels])
            ax.scatter(xs[sel], ys[sel], s=22, alpha=0.8, label=f"{color} {label}")
    if _is_log(xs, spec.get("logx")):
        ax.set_xscale("log")
    if _is_log(ys, spec.get("logy")):
        ax.set_yscale("log")
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    _overlay(ax, spec.get("overlay"), sweep, block, lin, xlim, ylim)
    _frame(ax, xlim, ylim, x, y, f"{sweep.name} / {block}: {y} against {x}, colour {color}")
    return [save_figure(fig, out / f"{block}_scatter_{_safe(y)}.png")]

def distributions(sweep: Sweep, block: str, rows: list[dict], out: Path) -> tuple[list[str], dict]:
    spec = sweep.block(block).options.get("distributions", {})
    values = spec.get("values") or list(DEFAULT_DISTRIBUTIONS)
    group = spec.get("group", "case")
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return [], {}
    fig, axes = plt.subplots(1, len(values), figsize=(5.2 * len(values), 3.8), squeeze=False)
    tables = {}
    for ax, value in zip(axes[0], values, strict=True):
        stats = distribution_stats(ok, value, group)
        tables[value] = stats
        all_vals = np.array([number(r.get(value)) for r in ok])
        all_vals = all_vals[np.isfinite(all_vals)]
        if not all_vals.size:
            continue
        log = bool(all_vals.min() > 0 and all_vals.max() / all_vals.min() > 30)
        spaced = np.geomspace if log else np.linspace
        bins: np.ndarray | int = spaced(all_vals.min(), all_vals.max(), 30)
        if all_vals.min() == all_vals.max():
            bins = 10
        for st in stats:
            vals = [number(r.get(value)) for r in ok if str(r.get(group) or "all") == st["group"]]
            ax.hist(vals, bins=bins, histtype="step", lw=1.6, label=f"{st['group']} (n = {st['n']})")
        if log:
            ax.set_xscale("log")
        ax.set_xlabel(value)
        ax.set_ylabel("points")
        ax.legend(fontsize=8)
    fig.suptitle(f"{sweep.name} / {block}: distributions by {group}", fontsize=10)
    return [save_figure(fig, out / f"{block}_distributions.png")], tables


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)

