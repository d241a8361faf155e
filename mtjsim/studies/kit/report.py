"""The one report writer of a study: ``NAME.md`` (tables with escaped cells), ``NAME.html`` (self-contained,
rendered by :func:`mtjsim.engine.report.markdown_to_html`) and ``NAME.json``."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mtjsim.engine.report import markdown_to_html, md_row
from mtjsim.studies.kit.claims import Claim, ClaimsMatrix


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """A Markdown table: the header, its rule, one escaped row per item (each as many cells as the header)."""
    lines = [md_row(header), "|" + "---|" * len(header)]
    for row in rows:
        row = list(row)
        if len(row) != len(header):
            raise ValueError(f"a table row has {len(row)} cells, its header {len(header)}: {row}")
        lines.append(md_row(row))
    return lines


def figure_lines(plots: Iterable[tuple[str, str]], heading: str = "## Figures") -> list[str]:
    """The report's figures section: (file name, caption) each as an image with its caption."""
    return ["", heading, ""] + [f"![{alt}]({name})" for name, alt in plots]


def jsonable(v: Any) -> Any:
    """A study's results for JSON: claims and matrices as dicts, numpy as Python, complex as [re, im];
    per-row ``series`` and keys starting with ``_`` (in-memory only: the rows live in each run's ticks.csv)
    left out."""
    if isinstance(v, Claim | ClaimsMatrix):
        return jsonable(v.as_dict())
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items() if k != "series" and not str(k).startswith("_")}
    if isinstance(v, list | tuple):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, complex):
        return [v.real, v.imag]
    if isinstance(v, Path):
        return str(v)
    return v


def write_report(out: Path, name: str, title: str, lines: Sequence[str], data: Any) -> Path:
    """Writes ``out/NAME.md``, ``NAME.html`` and ``NAME.json``; returns the Markdown's path."""
    md = "\n".join(lines) + "\n"
    (out / f"{name}.json").write_text(json.dumps(jsonable(data), indent=2, default=str) + "\n")
    (out / f"{name}.md").write_text(md)
    (out / f"{name}.html").write_text(markdown_to_html(md, out, title))
    return out / f"{name}.md"
