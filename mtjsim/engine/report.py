"""report.md and its plots for one run: task-space errors like the paper's Figs. 2–4, torques, k."""

from __future__ import annotations

import base64
import html
import math
import mimetypes
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from bridge.wiretime import WireModel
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
    """A Markdown table row; a | inside a cell is escaped and a line break is a space, so every row has its
    header's cells."""
    return "| " + " | ".join(" ".join(str(c).splitlines()).replace("|", "\\|") for c in cells) + " |"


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


def plot_wire(log: TickLog, model: WireModel, path: Path, title: str) -> None:
    """bus.timing = wire: the tick whose command landed latest, frame by frame on the wire (IDs over the tick),
    and when each tick's sets arrived over the run."""
    n, d = log.rows, log.data
    at = np.nan_to_num(d["command_at"][:n], nan=-1.0)
    worst = int(np.argmax(at))
    timing = model.timeline(worst, d["q_meas"][worst], d["qd_meas"][worst],
                            None if at[worst] < 0 else d["tau_cmd"][worst])
    fig, (gantt, over) = plt.subplots(2, 1, figsize=(7, 5.4), gridspec_kw={"height_ratios": [3, 2]})
    ids = sorted({o.frame.arbitration_id for o in timing.frames})
    row = {fid: i for i, fid in enumerate(ids)}
    for o in timing.frames:
        colour = "tab:blue" if o.end <= timing.sensors + 1e-12 else "tab:orange"  # the plant's set, then the answer
        gantt.barh(row[o.frame.arbitration_id], (o.end - o.start) * 1e3, left=o.start * 1e3, height=0.7,
                   color=colour, edgecolor="black", lw=0.4)
    gantt.set_yticks(range(len(ids)), [f"{fid:#05x}" for fid in ids], fontsize=7)
    gantt.invert_yaxis()
    for x, label, style in ((timing.sensors, "set arrived", ":"), (timing.commands, "command lands", "--"),
                            (log.dt, "tick ends", "-")):
        gantt.axvline(x * 1e3, color="black", ls=style, lw=0.9, label=f"{label} ({x * 1e3:.3g} ms)")
    gantt.legend(fontsize=7, loc="lower right")
    gantt.set_xlabel(f"time after t_n / ms (tick {worst}: plant's frames blue, controller's orange)")
    gantt.set_title(title)
    t = d["t"][:n]
    over.plot(t, d["sensors_at"][:n] * 1e3, lw=1.0, label="sensor set arrived")
    over.plot(t, d["command_at"][:n] * 1e3, lw=1.0, label="command landed (latency)")
    over.axhline(log.dt * 1e3, color="black", lw=0.8, ls="-")
    over.set_xlabel("t / s")
    over.set_ylabel("after t_n / ms")
    over.grid(alpha=0.3)
    over.legend(fontsize=8)
    save_figure(fig, path)


def write_report(out: Path, log: TickLog, summary: dict, scenario: dict, title: str, has_k: bool = False,
                 wire: WireModel | None = None) -> None:
    plot_errors(log, out / "errors.png", f"{title}: task-space error")
    plot_torques(log, out / "torques.png", f"{title}: joint torques")
    images = ["errors.png", "torques.png"]
    if has_k:
        plot_k(log, out / "k.png", f"{title}: MTJ regulating factor")
        images.append("k.png")
    if wire is not None and log.rows and "command_at" in log.data:
        plot_wire(log, wire, out / "wire.png", f"{title}: frames on the wire")
        images.append("wire.png")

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


STYLE = """
body { font: 16px/1.5 system-ui, -apple-system, "Segoe UI", "DejaVu Sans", sans-serif; color: #1f2328;
       max-width: 72rem; margin: 2rem auto; padding: 0 1.5rem; }
h1, h2, h3 { line-height: 1.25; margin: 1.6em 0 0.6em; }
h1 { font-size: 1.8rem; border-bottom: 2px solid #d0d7de; padding-bottom: 0.3em; }
h2 { font-size: 1.35rem; border-bottom: 1px solid #d0d7de; padding-bottom: 0.2em; }
table { border-collapse: collapse; margin: 1em 0; display: block; overflow-x: auto; max-width: 100%;
        font-variant-numeric: tabular-nums; font-size: 0.92rem; }
th, td { border: 1px solid #d0d7de; padding: 0.3em 0.7em; vertical-align: top; }
th { background: #f0f3f6; text-align: left; font-weight: 600; }
tbody tr:nth-child(even) { background: #f8f9fb; }
code { font: 0.88em ui-monospace, "DejaVu Sans Mono", monospace; background: #eff1f3; padding: 0.1em 0.3em;
       border-radius: 4px; }
pre { background: #f6f8fa; padding: 0.8em 1em; overflow-x: auto; border-radius: 6px; }
pre code { background: none; padding: 0; }
ul, ol { padding-left: 1.6em; }
li { margin: 0.2em 0; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; height: auto; display: block; }
figcaption { color: #57606a; font-size: 0.92rem; margin-top: 0.4em; }
figcaption .missing { color: #cf222e; }
"""


def _markdown():
    """CommonMark with GitHub's tables; raw HTML in the Markdown is shown as text, never passed through."""
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark", {"html": False, "typographer": False}).enable("table")


def _image_src(src: str, out: Path) -> tuple[str, bool]:
    """A figure's file in `out` as a data URI (the page stays self-contained); (src, False) if there is no
    such file there (a URL, or a missing figure, which the caption then says)."""
    if ":" in src.split("/", 1)[0]:  # a URL (http:, data:, …): not ours to inline
        return src, False
    root = out.resolve()
    path = (root / src).resolve()
    if not path.is_relative_to(root) or not path.is_file():
        return src, False
    mime = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode()}", True


def _figures(md, children: list, out: Path, options, env) -> str | None:
    """A paragraph that starts with an image as figures: each image with the text after it (up to the next
    image) as its caption, or its alt text when that says more than the file name. None: not such a
    paragraph."""
    def blank(t) -> bool:
        return t.type in ("softbreak", "hardbreak") or (t.type == "text" and not t.content.strip())

    first = next((t for t in children if not blank(t)), None)
    if first is None or first.type != "image":
        return None
    groups: list[tuple] = []
    for t in children:
        if t.type == "image":
            groups.append((t, []))
        elif groups:
            groups[-1][1].append(t)
    parts = []
    for img, caption in groups:
        while caption and blank(caption[0]):
            caption.pop(0)
        while caption and blank(caption[-1]):
            caption.pop()
        src = img.attrGet("src") or ""
        alt = md.renderer.renderInlineAsText(img.children or [], options, env)
        data, found = _image_src(src, out)
        text = md.renderer.renderInline(caption, options, env) if caption else (
            html.escape(alt) if alt and alt != Path(src).name else "")
        if not found and not src.startswith(("http:", "https:", "data:")):
            text += f' <span class="missing">(figure file missing: {html.escape(src)})</span>'
        img_html = f'<img src="{html.escape(data, quote=True)}" alt="{html.escape(alt, quote=True)}">'
        parts.append(f"<figure>{img_html}" + (f"<figcaption>{text.strip()}</figcaption>" if text.strip() else "")
                     + "</figure>")
    return "\n".join(parts) + "\n"


def markdown_to_html(md: str, out: Path, title: str) -> str:
    """A self-contained page from a report's Markdown, rendered by markdown-it-py (CommonMark and GitHub
    tables): header cells, lists, emphasis, code; an image at the start of a paragraph becomes a figure
    with the text after it as its caption; the figures in `out` are inlined as data URIs, so the page
    needs nothing beside it and fetches nothing."""
    from markdown_it.token import Token

    parser = _markdown()
    env: dict = {}
    tokens = parser.parse(md, env)
    for i in range(len(tokens) - 2, 0, -1):  # from the end: replacing shortens the list behind i only
        if (tokens[i].type == "inline" and tokens[i - 1].type == "paragraph_open"
                and tokens[i + 1].type == "paragraph_close"):
            figure = _figures(parser, tokens[i].children or [], out, parser.options, env)
            if figure is not None:
                block = Token("html_block", "", 0, content=figure, block=True)  # already rendered
                tokens[i - 1:i + 2] = [block]
    body = parser.renderer.render(tokens, parser.options, env)
    return ("<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head>\n<body>\n"
            + body + "</body></html>\n")
