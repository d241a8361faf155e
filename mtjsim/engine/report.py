"""report.md and its plots for one run: task-space errors like the paper's Figs. 2–4, torques, k."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mtjsim.engine.results import TickLog

AXES = "xyz"


def save_figure(fig, path: Path, dpi: int = 110) -> str:
    """Lays out, writes and closes a figure; returns its file name (for the report)."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path.name


def fmt_value(v, digits: int = 4) -> str:
    """A figure for a reader: numbers to `digits` significant digits, lists and tables of them, ∞, a dash
    for none; never a Python repr."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return f"{v:.{digits}g}"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(fmt_value(x, digits) for x in v) + "]" if v else "–"
    if isinstance(v, dict):
        return "; ".join(f"{k} {fmt_value(x, digits)}" for k, x in v.items()) if v else "–"
    return str(v)


def md_row(cells) -> str:
    """A Markdown table row; a | inside a cell is escaped, so every row has its header's cells."""
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def split_row(line: str) -> list[str]:
    """The cells of a Markdown table row (``\\|`` is a | inside a cell)."""
    cells, cur, i, body = [], [], 0, line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    while i < len(body):
        if body[i] == "\\" and i + 1 < len(body) and body[i + 1] == "|":
            cur.append("|")
            i += 2
            continue
        if body[i] == "|":
            cells.append("".join(cur).strip())
            cur = []
        else:
            cur.append(body[i])
        i += 1
    cells.append("".join(cur).strip())
    return cells


def mm(metres: float | None) -> str:
    """A length in metres shown in millimetres, or a dash when there is none."""
    return "–" if metres is None else f"{metres * 1e3:.3g}"


def plot_errors(log: TickLog, path: Path, title: str) -> None:
    n, d = log.rows, log.data
    fig, axes = plt.subplots(log.ntask, 1, sharex=True, figsize=(7, 1.6 + 1.6 * log.ntask))
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(d["t"][:n], d["e"][:n, j], lw=1.2)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"e({AXES[j] if j < 3 else j + 1}) / m")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("t / s")
    fig.suptitle(title)
    save_figure(fig, path)


def plot_torques(log: TickLog, path: Path, title: str) -> None:
    n, d = log.rows, log.data
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for i in range(log.nv):
        (line,) = ax.plot(d["t"][:n], d["tau"][:n, i], lw=1.2, label=f"τ{i + 1} applied")
        if not np.array_equal(d["tau"][:n, i], d["tau_cmd"][:n, i]):
            ax.plot(d["t"][:n], d["tau_cmd"][:n, i], lw=0.8, ls="--", color=line.get_color(),
                    label=f"τ{i + 1} commanded")
    ax.set_xlabel("t / s")
    ax.set_ylabel("τ / N·m")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    ax.set_title(title)
    save_figure(fig, path)


def plot_k(log: TickLog, path: Path, title: str) -> None:
    n, d = log.rows, log.data
    fig, ax = plt.subplots(figsize=(7, 2.6))
    for j in range(log.ntask):
        ax.plot(d["t"][:n], d["k"][:n, j], lw=1.2, label=f"k{j + 1}{j + 1}")
    ax.set_xlabel("t / s")
    ax.set_ylabel("regulating factor k")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    save_figure(fig, path)


def write_report(out: Path, log: TickLog, summary: dict, scenario: dict, title: str, has_k: bool = False) -> None:
    plot_errors(log, out / "errors.png", f"{title}: task-space error")
    plot_torques(log, out / "torques.png", f"{title}: joint torques")
    images = ["errors.png", "torques.png"]
    if has_k:
        plot_k(log, out / "k.png", f"{title}: MTJ regulating factor")
        images.append("k.png")

    def fmt(v) -> str:
        return fmt_value(v, 6)

    lines = [f"# {title}", ""]
    if summary.get("partial"):
        lines += [f"**Partial run**: stopped after {summary['ticks']} ticks: {summary.get('failure', '')}", ""]
    if summary.get("degraded"):
        lines += ["**Degraded run**: " + "; ".join(summary.get("degraded_reasons", [])), ""]
    lines += ["| key | value |", "|---|---|"] + [md_row([k, fmt(v)]) for k, v in summary.items()]
    lines += ["", "## Plots", ""] + [f"![{name}]({name})" for name in images]
    lines += ["", "## Scenario (resolved)", "", "| key | value |", "|---|---|"]
    for section, values in scenario.items():
        if isinstance(values, dict):
            lines += [md_row([f"{section}.{k}", fmt(v)]) for k, v in values.items()]
        else:
            lines.append(md_row([section, fmt(values)]))
    (out / "report.md").write_text("\n".join(lines) + "\n")


def markdown_to_html(md: str, out: Path, title: str) -> str:
    """A self-contained page from the Markdown these reports write (headings, tables, paragraphs,
    images): the figures in `out` inlined as data URIs."""
    body, table = [], False
    for line in md.splitlines():
        if line.startswith("|"):
            if line.startswith("|---"):
                continue
            if not table:
                body.append("<table border=1 cellpadding=4>")
                table = True
            cells = [html.escape(x).replace("**", "") for x in split_row(line)]
            body.append("<tr>" + "".join(f"<td>{x}</td>" for x in cells) + "</tr>")
            continue
        if table:
            body.append("</table>")
            table = False
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
        elif line.startswith("!["):
            name = line[line.index("(") + 1:-1]
            data = base64.b64encode((out / name).read_bytes()).decode()
            body.append(f'<p><img alt="{html.escape(name)}" src="data:image/png;base64,{data}"></p>')
        elif line:
            body.append(f"<p>{html.escape(line).replace('**', '')}</p>")
    if table:
        body.append("</table>")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head><body>"
            + "\n".join(body) + "</body></html>\n")
