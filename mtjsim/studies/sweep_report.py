"""What a sweep writes beside its points: the results table (``results.parquet`` with ``results.csv``
beside it), the linear analysis of every point, heatmaps, scatter and distribution plots, and
``report.md`` / ``report.html``.

The results table has one row per point, in the order of sweep.json's ``points``. Its columns:

- ``point``, ``block``, ``case``, ``draw``, ``status`` (ok | failed | interrupted | pending), ``error``,
  ``folder``, ``hash``, ``host``, ``run_s`` (the point's wall time on its worker), ``resumed``;
- ``set.KEY`` for every swept key (a vector as ``set.KEY[1]``, ``set.KEY[2]``, …);
- ``dt_kp_kd``: Δt·Kp/Kd of the first task axis (the paper's ratio);
- every key of the point's summary.json (nested tables as ``a.b``, number lists as ``a[1]``, other
  lists as JSON text);
- from the run's task error (:func:`mtjsim.studies.sweep_point.point_metrics`): ``err_early_m``,
  ``err_late_m``, ``growth_per_tick``, ``growth_rate_per_s``, ``span_ticks``, and ``stable_sim``
  (growth per tick below 1);
- from the linear analysis of the point's scenario (``mtjsim analyze``'s model: the plant linearised at
  the initial configuration at rest, sampled at dt, closed with the law): ``rho_analysis``,
  ``stable_analysis``; in a block with ``compare_analysis``: ``verdict`` — ``agree``, ``disagree``, or
  ``marginal`` when the analysis or the run puts the envelope's change over the run below a factor
  :data:`MARGINAL_FACTOR` (too close to ρ = 1 for the run to tell).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm, TwoSlopeNorm

from controller import analysis as an
from mtjsim.engine import plan as assembly
from mtjsim.engine.report import markdown_to_html, mm, save_figure
from mtjsim.engine.scenario import Scenario
from mtjsim.studies.sweep_spec import Sweep

MARGINAL_FACTOR = 2.0
FIXED = ("point", "block", "case", "draw", "status", "error", "folder", "hash", "host", "run_s", "resumed")
METRICS = ("err_early_m", "err_late_m", "growth_per_tick", "growth_rate_per_s", "span_ticks")
DEFAULT_DISTRIBUTIONS = ("rms_error_steady_m", "energy_J")


# -- the table ---------------------------------------------------------------------------------------------


def _flatten(prefix: str, value, row: dict) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, row)
    elif isinstance(value, list) and value and all(isinstance(v, int | float) and not isinstance(v, bool)
                                                   for v in value):
        for i, v in enumerate(value):
            row[f"{prefix}[{i + 1}]"] = v
    elif isinstance(value, list):
        row[prefix] = json.dumps(value) if value else ""
    else:
        row[prefix] = value


def _ratio(s: Scenario | None) -> float | None:
    if s is None:
        return None
    kp, kd = s.controller.kp, s.controller.kd
    return s.timing.dt * kp[0] / kd[0] if kp and kd and kd[0] > 0 else None


class Linearisation:
    """The linear analysis of points (cached by what the linearisation depends on)."""

    def __init__(self) -> None:
        self._cache: dict = {}

    def parts(self, s: Scenario):
        from mtjsim.studies.analyze import linearise, operating_point

        key = (s.plant.fmu, s.plant.model, tuple(s.plant.q0), s.controller.model, s.controller.model_error,
               s.controller.site, tuple(s.controller.task_axes))
        if key not in self._cache:
            spec = assembly.plant_spec(s, build=False)
            minv, m_hat, _, _ = linearise(s, spec, operating_point(s, spec))
            self._cache[key] = (minv, m_hat)
        return self._cache[key]

    def form(self, s: Scenario):
        from mtjsim.studies.analyze import linear_law

        minv, m_hat = self.parts(s)
        return minv, linear_law(s, m_hat)

    @staticmethod
    def delay(s: Scenario) -> bool:
        return s.timing.mode == "realtime" and s.timing.rt_wait == 0

    def rho(self, s: Scenario) -> float | None:
        try:
            minv, law = self.form(s)
        except Exception:  # a law without a linear form, a plant the analysis cannot read
            return None
        return an.loop_spectral_radius(minv, law, s.timing.dt, self.delay(s))


def verdict(rho: float | None, growth: float | None, span: int | None) -> str | None:
    """agree | disagree | marginal, for a run perturbed from rest against the analysis' ρ."""
    if rho is None or growth is None or not span:
        return None
    limit = math.log(MARGINAL_FACTOR)
    if rho > 0 and abs(math.log(rho)) * span < limit:
        return "marginal"
    if math.isfinite(growth) and growth > 0 and abs(math.log(growth)) * span < limit:
        return "marginal"
    return "agree" if (rho < 1) == (growth < 1) else "disagree"


def build_rows(sweep: Sweep, out: Path, records: list[dict | None], lin: Linearisation | None = None) -> list[dict]:
    lin = lin or Linearisation()
    swept = []
    for b in sweep.blocks:
        swept += [k for k in b.swept_keys if k not in swept]
    rows = []
    for p, rec in zip(sweep.points, records, strict=True):
        row: dict = {"point": p.index, "block": p.block, "case": p.case, "draw": p.draw,
                     "status": rec["status"] if rec else "pending", "error": rec["error"] if rec else None,
                     "folder": p.folder, "hash": p.hash, "host": rec.get("host") if rec else None,
                     "run_s": (rec["ended"] - rec["started"]) if rec and rec.get("ended") and rec.get("started")
                     else None, "resumed": bool(rec.get("resumed")) if rec else False}
        for key in swept:
            if key in p.values:
                _flatten(f"set.{key}", p.values[key], row)
            else:
                row[f"set.{key}"] = None
        row["dt_kp_kd"] = _ratio(p.scenario)
        summary_path = out / p.folder / "summary.json"
        if rec is not None and summary_path.is_file():
            with contextlib.suppress(ValueError):
                _flatten("", json.loads(summary_path.read_text()), row)
        metrics = (rec or {}).get("metrics") or {}
        for m in METRICS:
            row[m] = metrics.get(m)
        g = row["growth_per_tick"]
        row["stable_sim"] = None if g is None else bool(g < 1)
        rho = lin.rho(p.scenario) if p.scenario is not None else None
        row["rho_analysis"] = rho
        row["stable_analysis"] = None if rho is None else bool(rho < 1)
        if sweep.block(p.block).options.get("compare_analysis"):
            row["verdict"] = verdict(rho, g, row["span_ticks"])
        rows.append(row)
    return rows


def columns(rows: list[dict]) -> list[str]:
    cols: list[str] = list(FIXED)
    seen = set(cols)
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def _column_type(values: list):
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if not present:
        return pa.string(), [None] * len(values)
    if all(isinstance(v, bool) for v in present):
        return pa.bool_(), values
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64(), values
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64(), [None if v is None else float(v) for v in values]
    return pa.string(), [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in values]


def write_table(rows: list[dict], out: Path) -> list[str]:
    """results.parquet (pyarrow) and results.csv, one row per point, the same columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(rows)
    arrays, fields = [], []
    for c in cols:
        typ, values = _column_type([r.get(c) for r in rows])
        arrays.append(pa.array(values, type=typ))
        fields.append(pa.field(c, typ))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    tmp = out / ".results.parquet.tmp"
    pq.write_table(table, tmp)
    tmp.replace(out / "results.parquet")
    with (out / ".results.csv.tmp").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c]) for c in cols])
    (out / ".results.csv.tmp").replace(out / "results.csv")
    return cols


def read_table(path: Path) -> list[dict]:
    """results.parquet back as a list of rows (for studies and tests)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


# -- plots -----------------------------------------------------------------------------------------------


def _num(v) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else float("nan")


def _edges(values: np.ndarray, log: bool) -> np.ndarray:
    v = np.log10(values) if log else values
    if len(v) == 1:
        e = np.array([v[0] - 0.5, v[0] + 0.5]) if not log else np.array([v[0] - 0.25, v[0] + 0.25])
    else:
        mid = (v[1:] + v[:-1]) / 2
        e = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    return 10**e if log else e


def _grid(rows: list[dict], x: str, y: str, value: str):
    xs = sorted({_num(r.get(x)) for r in rows if math.isfinite(_num(r.get(x)))})
    ys = sorted({_num(r.get(y)) for r in rows if math.isfinite(_num(r.get(y)))})
    z = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        xv, yv, zv = _num(r.get(x)), _num(r.get(y)), r.get(value)
        if not (math.isfinite(xv) and math.isfinite(yv)):
            continue
        if isinstance(zv, bool):
            zv = float(zv)
        z[ys.index(yv), xs.index(xv)] = _num(zv)
    return np.array(xs), np.array(ys), z


def _is_log(values: np.ndarray, requested: bool | None) -> bool:
    if requested is not None:
        return requested
    v = values[np.isfinite(values)]
    return bool(v.size > 2 and v.min() > 0 and v.max() / v.min() > 30)


def _base_form(sweep: Sweep, block: str, lin: Linearisation):
    p = next(p for p in sweep.points if p.block == block and p.scenario is not None)
    minv, law = lin.form(p.scenario)
    return p.scenario, minv, law


def overlay_k_ratio(ax, sweep: Sweep, block: str, lin: Linearisation, xlim) -> dict:
    """The analysis' k boundary over Δt·Kp/Kd (at the block's Kd) and the paper's k·Δt·Kp/Kd = 2."""
    s, minv, law = _base_form(sweep, block, lin)
    dt, kd = s.timing.dt, np.array(s.controller.kd, dtype=float)
    ratios = np.geomspace(max(xlim[0], 1e-6), xlim[1], 60)
    delay = lin.delay(s)
    kb = np.array([an.k_boundary_fast(minv, law.replace(kp=r * kd / dt, kd=kd, k=1.0), dt, delay) for r in ratios])
    ax.plot(ratios, kb, "k-", lw=2, label="analysis: largest stable constant k")
    ax.plot(ratios, 2 / ratios, "g--", lw=1.5, label="paper: k·Δt·Kp/Kd = 2")
    return {"ratios": ratios.tolist(), "k_boundary": kb.tolist()}


def overlay_kp_kd(ax, sweep: Sweep, block: str, lin: Linearisation, xlim, ylim) -> dict:
    """The analysis' ρ = 1 contour over (Kd, Kp) at the block's law (its k for MTJ)."""
    s, minv, law = _base_form(sweep, block, lin)
    n = len(s.controller.kp)
    kds = np.geomspace(xlim[0], xlim[1], 45)
    kps = np.geomspace(ylim[0], ylim[1], 45)
    rho = np.array([[an.loop_spectral_radius(minv, law.replace(kp=np.full(n, kp), kd=np.full(n, kd)), s.timing.dt,
                                             lin.delay(s)) for kd in kds] for kp in kps])
    ax.contour(kds, kps, rho, levels=[1.0], colors="k", linewidths=2)
    ax.plot([], [], "k-", lw=2, label=f"analysis: ρ = 1 (k = {law.k:g})" if law.k is not None else "analysis: ρ = 1")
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
    names = []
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
            ax.plot([_num(r.get(x)) for r in bad], [_num(r.get(y)) for r in bad], "kx", ms=9, mew=2,
                    label="simulation disagrees with the analysis")
        failed = [r for r in done if r["status"] != "ok"]
        if failed:
            ax.plot([_num(r.get(x)) for r in failed], [_num(r.get(y)) for r in failed], "o", mfc="none", mec="m",
                    ms=8, label="run failed (value from its partial log)")
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(f"{sweep.name} / {block}: {value}", fontsize=10)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
        names.append(save_figure(fig, out / f"{block}_heatmap_{_safe(value)}.png"))
    return names


def scatter(sweep: Sweep, block: str, rows: list[dict], out: Path, lin: Linearisation) -> list[str]:
    opts = sweep.block(block).options
    spec = opts["scatter"]
    x, y, color = spec["x"], spec["y"], spec.get("color", "rms_error_steady_m")
    done = [r for r in rows if r["status"] in ("ok", "failed") and math.isfinite(_num(r.get(x)))
            and math.isfinite(_num(r.get(y)))]
    if not done:
        return []
    xs = np.array([_num(r.get(x)) for r in done])
    ys = np.array([_num(r.get(y)) for r in done])
    fig, ax = plt.subplots(figsize=(7.2, 5.0))
    if all(isinstance(r.get(color), int | float) and not isinstance(r.get(color), bool) for r in done):
        cs = np.array([_num(r.get(color)) for r in done])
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
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"{sweep.name} / {block}: {y} against {x}, colour {color}", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")
    return [save_figure(fig, out / f"{block}_scatter_{_safe(y)}.png")]


def distribution_stats(rows: list[dict], value: str, group: str) -> list[dict]:
    groups: dict[str, list[float]] = {}
    for r in rows:
        if r["status"] != "ok":
            continue
        v = _num(r.get(value))
        if math.isfinite(v):
            groups.setdefault(str(r.get(group) or "all"), []).append(v)
    stats = []
    for g, vals in groups.items():
        a = np.array(vals)
        stats.append({"group": g, "n": len(a), "mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1
                      else 0.0, "p5": float(np.percentile(a, 5)), "median": float(np.median(a)),
                      "p95": float(np.percentile(a, 95)), "min": float(a.min()), "max": float(a.max())})
    return stats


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
        all_vals = np.array([_num(r.get(value)) for r in ok])
        all_vals = all_vals[np.isfinite(all_vals)]
        if not all_vals.size:
            continue
        log = bool(all_vals.min() > 0 and all_vals.max() / all_vals.min() > 30)
        bins = np.geomspace(all_vals.min(), all_vals.max(), 30) if log else np.linspace(all_vals.min(),
                                                                                         all_vals.max(), 30)
        if all_vals.min() == all_vals.max():
            bins = 10
        for st in stats:
            vals = [_num(r.get(value)) for r in ok if str(r.get(group) or "all") == st["group"]]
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


# -- the report ------------------------------------------------------------------------------------------


def _cell(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "/").replace("\n", " ")


def _table(header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table and the blank line after it."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(_cell(c) for c in r) + " |" for r in rows), ""]


def _axes_text(sweep: Sweep, name: str) -> str:
    b = sweep.block(name)
    parts = []
    if b.n > 1 or b.random:
        drawn = ", ".join(f"{k} ~ {kind}{args}" for k, kind, args in b.random)
        parts.append(f"{b.n} draws (seed {b.seed}) of {drawn}")
    if b.cases:
        parts.append("cases " + ", ".join(b.cases))
    for k, v in b.grid:
        shown = ", ".join(_cell(x) for x in v) if len(v) <= 8 else f"{_cell(v[0])} … {_cell(v[-1])} ({len(v)} values)"
        parts.append(f"{k} ∈ {{{shown}}}")
    return "; ".join(parts)


def write_outputs(sweep: Sweep, out: Path, records: list[dict | None], meta: dict) -> dict:
    """The table, the plots and report.md/.html; returns what the report says in numbers."""
    lin = Linearisation()
    rows = build_rows(sweep, out, records, lin)
    write_table(rows, out)
    counts = meta.get("counts", {})
    lines = [f"# Sweep {sweep.name}", ""]
    if sweep.description:
        lines += [sweep.description, ""]
    wall = meta.get("wall_s")
    ran = sum(1 for r in records if r is not None and not r.get("resumed"))
    rate = f"{ran / wall * 60:.1f} points per minute" if wall and ran else "–"
    lines += [f"Sweep file `{sweep.path}` on the base scenario `{sweep.scenario}`"
              + (f" with `--set {' --set '.join(sweep.cli_sets)}`" if sweep.cli_sets else "") + ".", "",
              f"**{counts.get('points', len(rows))} points**: {counts.get('ok', 0)} ok, {counts.get('failed', 0)} "
              f"failed, {counts.get('pending', 0)} not run; {counts.get('skipped_done_before', 0)} finished by an "
              f"earlier run of this sweep into this folder and skipped. Ran on {meta.get('executor', '?')} in "
              f"{wall or 0:.1f} s ({rate}). State: {meta.get('state', '?')}.", ""]
    if meta.get("state") == "interrupted":
        lines += ["**Interrupted**: the figures below cover the points that finished; run the same command "
                  "again to complete the sweep (finished points are skipped).", ""]
    if sweep.points:
        p0 = sweep.points[0]
        lines += ["Every point is reproduced by `mtjsim run` on the base scenario with its `set` list "
                  "(sweep.json); point 0:", "",
                  "    mtjsim run " + str(sweep.scenario) + "".join(f" --set '{s}'" for s in p0.sets), ""]
    numbers: dict = {"blocks": {}}
    for b in sweep.blocks:
        brows = [r for r in rows if r["block"] == b.name]
        lines += [f"## Block {b.name}", ""]
        if b.description:
            lines += [b.description, ""]
        lines += [f"{b.size} points: {_axes_text(sweep, b.name)}.", ""]
        if b.sets:
            lines += ["Block overrides: " + ", ".join(f"`{s}`" for s in b.sets) + ".", ""]
        figures: list[str] = []
        if "heatmap" in b.options:
            figures += heatmap(sweep, b.name, brows, out, lin)
        if "scatter" in b.options:
            figures += scatter(sweep, b.name, brows, out, lin)
        bnum: dict = {}
        if b.options.get("compare_analysis"):
            lines += _comparison(brows, b, bnum)
        if b.n > 1 or "distributions" in b.options:
            figs, tables = distributions(sweep, b.name, brows, out)
            figures += figs
            bnum["distributions"] = tables
            for value, stats in tables.items():
                scale = 1e3 if value.endswith("_m") else 1.0
                unit = " (in mm)" if scale != 1 else ""
                lines += [f"**{value}**{unit} by {b.options.get('distributions', {}).get('group', 'case')}:", ""]
                lines += _table(["group", "n", "mean", "std", "p5", "median", "p95", "min", "max"],
                                [[st["group"], st["n"], *(st[k] * scale for k in ("mean", "std", "p5", "median",
                                                                                   "p95", "min", "max"))]
                                 for st in stats])
        if not b.options and b.n == 1:
            lines += _summary_table(brows)
        for f in figures:
            lines += [f"![{f}]({f})", ""]
        numbers["blocks"][b.name] = bnum
    failed = [r for r in rows if r["status"] not in ("ok", "pending")]
    lines += ["## Failed points", ""]
    if failed:
        lines += _table(["point", "block", "case", "status", "error"],
                        [[r["point"], r["block"], r["case"], r["status"], (r["error"] or "")[:300]] for r in failed])
        lines += ["Each one's partial run (if it got that far) is in its folder; the others completed.", ""]
    else:
        lines += ["None.", ""]
    lines += ["## Files", "", "`sweep.json` (the points and their overrides), `results.parquet` and `results.csv` "
              "(one row per point: every swept value, every summary key, the run's error growth and the linear "
              "analysis' ρ), `points/NNNN/` (each point's run: summary.json, ticks.csv, scenario.json, point.json"
              " and, over CAN, the bus log and the nodes' logs).", ""]
    md = "\n".join(lines) + "\n"
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(markdown_to_html(md, out, f"mtjsim sweep {sweep.name}"))
    (out / "report.json").write_text(json.dumps(numbers, indent=2, default=str) + "\n")
    return numbers


def _summary_table(rows: list[dict]) -> list[str]:
    keys = [k for k in rows[0] if k.startswith("set.")] if rows else []
    return _table(["point", *keys, "status", "rms (mm)", "steady rms (mm)", "max (mm)", "energy (J)"],
                  [[r["point"], *(r.get(k) for k in keys), r["status"], mm(r.get("rms_error_m")),
                    mm(r.get("rms_error_steady_m")), mm(r.get("max_error_m")), r.get("energy_J")] for r in rows])


def _comparison(rows: list[dict], b, bnum: dict) -> list[str]:
    verdicts = [r.get("verdict") for r in rows]
    n = {v: verdicts.count(v) for v in ("agree", "disagree", "marginal")}
    n["undecided"] = sum(v is None for v in verdicts)
    bnum["verdicts"] = n
    bad = [r for r in rows if r.get("verdict") == "disagree"]
    bnum["disagreements"] = [r["point"] for r in bad]
    lines = ["**Stability from simulation against the linear analysis.** Each run starts from rest with a small "
             "perturbation; its error envelope over the last fifth of the run against the first gives a growth "
             "per tick (below 1: it decays), compared with the analysis' spectral radius ρ of the same "
             f"scenario. Marginal: one of them changes the envelope by less than ×{MARGINAL_FACTOR:g} over the "
             "run (too close to ρ = 1 to tell).", "",
             f"{n['agree']} agree, **{n['disagree']} disagree**, {n['marginal']} marginal"
             + (f", {n['undecided']} without a verdict (no run or no analysis)" if n["undecided"] else "") + ".", ""]
    if bad:
        keys = [k for k in rows[0] if k.startswith("set.") and any(r.get(k) is not None for r in rows)]
        lines += ["Disagreements:", ""]
        lines += _table(["point", *keys, "dt_kp_kd", "ρ analysis", "growth/tick sim", "status"],
                        [[r["point"], *(r.get(k) for k in keys), r.get("dt_kp_kd"), r.get("rho_analysis"),
                          r.get("growth_per_tick"), r["status"]] for r in bad])
    return lines
