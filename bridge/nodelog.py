"""What each node writes for the runner: per-tick columns (CSV, full float precision) and its figures
(JSON). The runner joins the plant's and the controller's logs by tick into ``ticks.csv``."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import TextIO

import numpy as np

FLUSH_EVERY = 50  # rows between writes of a node's streamed log: a crashed node leaves what it had


class ColumnLog:
    """Per-tick columns in preallocated arrays: ``{name: width}``, width 0 for a scalar, ints where
    the dtype says so. Written as CSV (``name[1]``, ``name[2]``, … for vectors; floats with repr, so
    exactly), all at once or streamed: :meth:`stream` then :meth:`flush` appends the rows recorded so
    far, so that a node that is killed still leaves what it had flushed."""

    def __init__(self, ticks: int, widths: dict[str, int], ints: tuple[str, ...] = ()):
        self.data: dict[str, np.ndarray] = {}
        for name, width in widths.items():
            shape = (ticks,) if width == 0 else (ticks, width)
            self.data[name] = np.zeros(shape, dtype=np.int64 if name in ints else float)
        self.rows = 0
        self._stream: TextIO | None = None
        self._written = 0

    def record(self, n: int, **values) -> None:
        for name, value in values.items():
            self.data[name][n] = value
        self.rows = max(self.rows, n + 1)

    def columns(self) -> list[str]:
        names = []
        for name, arr in self.data.items():
            names += [name] if arr.ndim == 1 else [f"{name}[{i + 1}]" for i in range(arr.shape[1])]
        return names

    def _rows(self, start: int, stop: int):
        """Rows start … stop − 1 as Python ints and floats, which csv writes with str: a float's shortest repr,
        so exactly (the columns converted by numpy at once, a 60 s run's ticks.csv has some 150 000 values)."""
        columns: list[list] = []
        for arr in self.data.values():
            block = arr[start:stop]
            columns += [block.tolist()] if block.ndim == 1 else block.T.tolist()
        return zip(*columns, strict=True)

    def write(self, path: Path) -> None:
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns())
            w.writerows(self._rows(0, self.rows))

    def stream(self, path: Path) -> None:
        self._stream = stream = path.open("w", newline="")
        csv.writer(stream).writerow(self.columns())
        stream.flush()
        self._written = 0

    def flush(self) -> None:
        if self._stream is None or self._written >= self.rows:
            return
        csv.writer(self._stream).writerows(self._rows(self._written, self.rows))
        self._stream.flush()
        self._written = self.rows

    def close(self) -> None:
        if self._stream is not None:
            self.flush()
            self._stream.close()
            self._stream = None


def read_columns(path: Path) -> dict[str, np.ndarray]:
    """The columns of a node's CSV log; a node that died mid-write leaves a last row cut short: skipped."""
    with path.open() as f:
        reader = csv.reader(f)
        header = next(reader, [])
        rows = []
        for row in reader:
            try:
                values = [float(v) for v in row]
            except ValueError:
                break
            if len(values) != len(header):
                break
            rows.append(values)
    table = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return {name: table[:, i] for i, name in enumerate(header)}


def stack(columns: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    """name[1..n] from read_columns back into an (rows, n) array."""
    return np.column_stack([columns[f"{name}[{i + 1}]"] for i in range(n)])


def write_figures(path: Path, figures: dict) -> None:
    """Written whole or not at all (a file beside it, renamed over it): a node killed while it writes leaves no
    half a file for the runner to read."""
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(figures, indent=2, default=float) + "\n")
    os.replace(part, path)


def read_figures(path: Path) -> dict | None:
    """A node's figures; None if there are none to read (no file, or one that is not a whole JSON object)."""
    try:
        figures = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return figures if isinstance(figures, dict) else None


def percentiles_us(seconds: list[float]) -> dict:
    """p50, p99 and max of durations in µs (empty dict for none)."""
    if not seconds:
        return {}
    us = np.asarray(seconds) * 1e6
    p50, p99 = np.percentile(us, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(us.max()), "n": int(us.size)}
