"""A sweep's results table: one row per point, in the order of sweep.json's ``points``, written as
``results.parquet`` with ``results.csv`` beside it (the same columns); and statistics over its rows.

The columns:

- ``point``, ``block``, ``case``, ``draw``, ``status`` (ok | failed | interrupted | pending), ``error``,
  ``folder``, ``hash``, ``host``, ``run_s`` (the point's wall time on its worker), ``resumed``;
- ``set.KEY`` for every swept key (a vector as ``set.KEY[1]``, ``set.KEY[2]``, …);
- ``dt_kp_kd``: Δt·Kp/Kd of the first task axis (the paper's ratio);
- every key of the point's summary.json (nested tables as ``a.b``, number lists as ``a[1]``, other
  lists as JSON text);
- from the run's task error (:func:`mtjsim.studies.sweep_point.point_metrics`): ``err_early_m``,
  ``err_late_m``, ``growth_per_tick``, ``growth_rate_per_s``, ``span_ticks``, and ``stable_sim``
  (growth per tick below 1);
- from the linear analysis of the point's scenario (:mod:`mtjsim.studies.sweep_analysis`):
  ``rho_analysis``, ``stable_analysis``; in a block with ``compare_analysis``: ``verdict`` (``agree``,
  ``disagree`` or ``marginal``).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
from pathlib import Path

import numpy as np

from mtjsim.engine.scenario import Scenario
from mtjsim.studies.sweep_analysis import Linearisation, verdict
from mtjsim.studies.sweep_spec import Sweep

FIXED = ("point", "block", "case", "draw", "status", "error", "folder", "hash", "host", "run_s", "resumed")
METRICS = ("err_early_m", "err_late_m", "growth_per_tick", "growth_rate_per_s", "span_ticks")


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

def build_rows(sweep: Sweep, out: Path, records: list[dict | None], lin: Linearisation | None = None) -> list[dict]:
    """The table's rows from the points, their records (None: not run) and their run folders."""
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


def number(v) -> float:
    """A cell as a float for plots and statistics: NaN for anything but a number (a bool is no number)."""
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else float("nan")


def distribution_stats(rows: list[dict], value: str, group: str) -> list[dict]:
    """The completed points' `value` by `group` (a column; ``all`` where it is empty): n, mean, std, p5,
    median, p95, min, max."""
    groups: dict[str, list[float]] = {}
    for r in rows:
        if r["status"] != "ok":
            continue
        v = number(r.get(value))
        if math.isfinite(v):
            groups.setdefault(str(r.get(group) or "all"), []).append(v)
    stats = []
    for g, vals in groups.items():
        a = np.array(vals)
        stats.append({"group": g, "n": len(a), "mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1
                      else 0.0, "p5": float(np.percentile(a, 5)), "median": float(np.median(a)),
                      "p95": float(np.percentile(a, 95)), "min": float(a.min()), "max": float(a.max())})
    return stats

