"""What each node writes for the runner: per-tick columns (CSV, full float precision) and its figures
(JSON). The runner joins the plant's and the controller's logs by tick into ``ticks.csv``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np


def write_columns(path: Path, columns: dict[str, np.ndarray], rows: int) -> None:
    """Writes the first `rows` rows; 2-D arrays become name[1], name[2], …; ints stay ints."""
    names, parts = [], []
    for name, arr in columns.items():
        arr = np.asarray(arr)[:rows]
        if arr.ndim == 1:
            names.append(name)
            parts.append(arr.reshape(rows, 1))
        else:
            names += [f"{name}[{i + 1}]" for i in range(arr.shape[1])]
            parts.append(arr)
    kinds = [np.issubdtype(p.dtype, np.integer) for p in parts for _ in range(p.shape[1])]
    table = np.hstack(parts).astype(object) if parts else np.zeros((rows, 0))
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in table:
            w.writerow([str(int(v)) if k else repr(float(v)) for v, k in zip(row, kinds, strict=True)])


def read_columns(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader]
    table = np.array(rows).reshape(len(rows), len(header))
    return {name: table[:, i] for i, name in enumerate(header)}


def stack(columns: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    """name[1..n] from read_columns back into an (rows, n) array."""
    return np.column_stack([columns[f"{name}[{i + 1}]"] for i in range(n)])


def write_figures(path: Path, figures: dict) -> None:
    path.write_text(json.dumps(figures, indent=2, default=float) + "\n")


def read_figures(path: Path) -> dict:
    return json.loads(path.read_text())


def percentiles_us(seconds: list[float]) -> dict:
    """p50, p99 and max of durations in µs (empty dict for none)."""
    if not seconds:
        return {}
    us = np.asarray(seconds) * 1e6
    p50, p99 = np.percentile(us, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(us.max()), "n": int(us.size)}
