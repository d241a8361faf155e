"""The bus-timing study's report: bus-timing.md / .html / .json (the kit's writer) and its figures — ρ against the
bitrate per law (the scan, the measured layouts, ρ = 1, the ideal bus dashed), the tracking RMS and the latency
against the bitrate. Only runs that completed are drawn; a layout that does not fit, or a run that did not complete,
is a row of the table saying so."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import NullFormatter

from mtjsim.engine.report import fmt_value, mm, save_figure
from mtjsim.studies.kit import ClaimsMatrix, figure_lines, matrix_lines, md_table, write_report

MARK = {False: "o", True: "s"}  # classical CAN, CAN FD


def _completed(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r.get("completed")]


def figures(results: dict, out: Path) -> list[tuple[str, str]]:
    """Draws the figures into `out`; (file name, caption) each. Each law's ``plotted`` lists the layouts whose run
    figures are drawn (the runs that completed)."""
    laws = list(results["laws"])
    plots = []
    f, axes = plt.subplots(1, len(laws), figsize=(5 * len(laws), 4), squeeze=False)
    for ax, law in zip(axes[0], laws, strict=True):
        d = results["laws"][law]
        e = d["stability"]
        scan = [p for p in e["scan"] if p["fits"]]
        ax.semilogx([p["bitrate"] for p in scan], [p["rho"] for p in scan], lw=1, color="tab:blue",
                    label="classical CAN (analysis)")
        for fd in (False, True):
            rows = [r for r in d["rows"] if r["fd"] is fd and r["rho"] is not None]
            ax.plot([r["x"] for r in rows], [r["rho"] for r in rows], MARK[fd], color="tab:blue" if not fd else
                    "tab:purple", label="CAN FD layouts (at the data bitrate)" if fd else "measured layouts")
        ax.axhline(1.0, color="k", lw=0.8, label="ρ = 1")
        ax.axhline(d["rho_ideal"], color="tab:green", ls="--", lw=1, label=f"ideal bus (ρ = {d['rho_ideal']:.4g})")
        if e["low"] < e["fit_limit_bitrate"]:
            ax.axvspan(e["low"], min(e["fit_limit_bitrate"], e["high"]), color="0.9",
                       label="tick's frames do not fit")
        if e.get("bitrate"):
            ax.axvline(e["bitrate"], color="tab:red", ls=":", lw=1)
        ax.set_xlim(e["low"], e["high"])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("bitrate / (bit/s)")
        ax.set_ylabel("spectral radius ρ")
        ax.set_title(f"{d['label']}: {_short(e)}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    plots.append((save_figure(f, out / "rho.png"), "spectral radius of the sampled loop against the bitrate"))
    for name, key, ylabel, scale, caption in (
            ("tracking.png", "rms_error_m", "tracking RMS |e| / mm", 1e3,
             "tracking RMS against the bitrate (runs that completed)"),
            ("latency.png", "latency_mean_s", "command latency / ms", 1e3,
             "command latency (mean, bar to max) against the bitrate (runs that completed)")):
        f, ax = plt.subplots(figsize=(7, 4))
        for i, law in enumerate(laws):
            d = results["laws"][law]
            done = _completed(d["rows"])
            d.setdefault("plotted", [r["layout"] for r in done])
            colour = f"C{i}"
            for fd in (False, True):
                rows = [r for r in done if r["fd"] is fd and r.get(key) is not None]
                xs, ys = [r["x"] for r in rows], [r[key] * scale for r in rows]
                if key == "latency_mean_s":
                    up = [max(0.0, r["latency_max_s"] - r["latency_mean_s"]) * scale for r in rows]
                    ax.errorbar(xs, ys, yerr=[[0] * len(up), up], fmt=MARK[fd] + ("-" if not fd else ""),
                                color=colour, capsize=2, label=f"{d['label']}{' (CAN FD)' if fd else ''}")
                else:
                    ax.plot(xs, ys, MARK[fd] + ("-" if not fd else ""), color=colour,
                            label=f"{d['label']}{' (CAN FD)' if fd else ''}")
        ax.set_xscale("log")
        _layout_ticks(ax, results["laws"][laws[0]]["rows"])
        if key == "rms_error_m":
            ax.set_yscale("log")
        ax.set_xlabel("bitrate / (bit/s) (CAN FD at its data bitrate)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        plots.append((save_figure(f, out / name), caption))
    f, ax = plt.subplots(figsize=(7, 4))
    first = results["laws"][laws[0]]["rows"]  # (a layout's frames are the plant's, whatever the law)
    for fd in (False, True):
        rows = [r for r in first if r["fd"] is fd]
        ax.plot([r["x"] for r in rows], [100 * r["bus_load_bound"] for r in rows], MARK[fd] + ("--" if not fd
                else ""), mfc="none", ms=9, color="0.4", label=f"bound{' (CAN FD)' if fd else ''}")
    for i, law in enumerate(laws):
        d = results["laws"][law]
        for fd in (False, True):
            done = [r for r in _completed(d["rows"]) if r["fd"] is fd and r.get("wire_load_measured") is not None]
            ax.plot([r["x"] for r in done], [100 * r["wire_load_measured"] for r in done], MARK[fd], ms=4,
                    color=f"C{i}", label=f"{d['label']}: measured{' (CAN FD)' if fd else ''}")
    ax.axhline(100, color="k", lw=0.8, label="the whole tick")
    ax.set_xscale("log")
    _layout_ticks(ax, first)
    ax.set_xlabel("bitrate / (bit/s) (CAN FD at its data bitrate)")
    ax.set_ylabel("bus load / % of dt")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, ncol=2)
    plots.append((save_figure(f, out / "bus_load.png"), "bus load: a tick's frames at their bound (open) and the "
                  "measured mean command arrival less timing.compute (filled), over dt"))
    return plots


def _layout_ticks(ax, rows: list[dict]) -> None:
    """The bitrate axis ticked at the layouts' bitrates (125 k, 1 M, …), no other labels."""
    xs = sorted({r["x"] for r in rows})
    ax.set_xticks(xs, [f"{x / 1e6:g} M" if x >= 1e6 else f"{x / 1e3:g} k" for x in xs])
    ax.xaxis.set_minor_formatter(NullFormatter())


def _short(e: dict) -> str:
    if e["kind"] == "loses":
        return f"loses stability below {e['bitrate'] / 1e3:.4g} kbit/s"
    if e["kind"] == "stable_everywhere":
        return "stable wherever the tick fits" if e["bitrate"] else "stable over the range"
    islands = "".join(f"; stable at {a / 1e6:.3g}–{b / 1e6:.3g} Mbit/s" for a, b in e["stable_intervals"])
    return f"unstable even at {e['high'] / 1e6:g} Mbit/s{islands}"


def _ms(x) -> str:
    return "–" if x is None else f"{x * 1e3:.3f}"


def _pct(x) -> str:
    return "–" if x is None else f"{x:.1%}"


def _rho(x) -> str:
    return "– (does not fit)" if x is None else f"{x:.5f}"


def lines(results: dict, matrix: ClaimsMatrix, plots: list[tuple[str, str]]) -> list[str]:
    out = ["# Bus timing", "",
           f"Scenario `{results['scenario']}`" + (f" with `{' '.join(results['overrides'])}`" if results["overrides"]
                                                  else "")
           + f"; {results['cases_from']}. Each layout in process on the modelled wire (`engine = inproc`, "
             f"`bus.timing = wire`), {results['duration_s']:g} s a run"
           + (" (--quick)" if results["quick"] else "") + ". ρ: the spectral radius of the sampled loop linearised at "
             "the initial configuration, with the command landing at its frames' arrival at rest (τ, the model's); "
             "bus load: a tick's frames at their bound (worst-case stuffing) over dt; measured wire load: the mean "
             "command arrival less timing.compute, over dt.", ""]
    if matrix.ids():
        out += ["## Checks against the co-simulation", "", *matrix_lines(matrix), ""]
    for d in results["laws"].values():
        e = d["stability"]
        out += [f"## {d['label']}", "", f"Case: `{' '.join(d['case'])}`.", "",
                f"**Stability over the classical bitrate ({e['low'] / 1e3:g} kbit/s – {e['high'] / 1e6:g} Mbit/s): "
                f"{e['text']}.** The ideal bus: ρ = {d['rho_ideal']:.5f}; a tick's frames fit the tick above "
                f"{e['fit_limit_bitrate'] / 1e3:.4g} kbit/s.", ""]
        out += md_table(["layout", "bus load", "τ / ms", "ρ (wire)", "outcome", "RMS / mm", "steady / mm",
                         "latency mean / ms", "max / ms", "sensors / ms", "wire load (measured)", "late sets"],
                        ([r["layout"], _pct(r["bus_load_bound"]), _ms(r["tau_model_s"]), _rho(r["rho"]),
                          r["outcome"], mm(r.get("rms_error_m")), mm(r.get("rms_error_steady_m")),
                          _ms(r.get("latency_mean_s")), _ms(r.get("latency_max_s")), _ms(r.get("sensors_mean_s")),
                          _pct(r.get("wire_load_measured")), fmt_value(r.get("late_commands"))]
                         for r in d["rows"]))
        for c in d["checks"]:
            if "checked" in c:
                out += ["", f"The edge at {c['edge_bitrate'] / 1e3:.4g} kbit/s: {c['checked']} (not measurable)."]
                continue
            for side in ("above", "below"):
                v = c[side]
                verdict = "stable" if v["cosim_stable"] else "unstable"
                measured = (f"not measurable (did not complete: {v['failure']})" if not v["completed"]
                            else f"{v['measured_rate_per_s']:.4g} 1/s ({verdict})")
                out += ["", f"- edge {c['edge_bitrate'] / 1e3:.4g} kbit/s, {side}: {v['layout']}: analysis ρ = "
                            f"{v['rho']:.5f}, dominant rate {v['predicted_rate_per_s']:.4g} 1/s; perturbation run "
                            f"on the wire ({v['duration_s']:.3g} s): {measured}"]
        out += [""]
    if results.get("incomplete"):
        out += ["## Runs that did not complete", "", "None of their figures is in the tables' figures or plots.", ""]
        out += [f"- `{k}`: {v}" for k, v in results["incomplete"].items()]
    out += figure_lines(plots)
    return out


def write(out: Path, results: dict, matrix: ClaimsMatrix, plots: list[tuple[str, str]]) -> Path:
    return write_report(out, "bus-timing", "mtjsim bus-timing", lines(results, matrix, plots), results)
