"""What a sweep writes beside its points: the results table (:mod:`mtjsim.studies.sweep_table`), the
figures of each block (:mod:`mtjsim.studies.sweep_figures`), the comparison with the linear analysis
(:mod:`mtjsim.studies.sweep_analysis`), and ``report.md`` / ``report.html`` / ``report.json`` (here).
"""

from __future__ import annotations

from pathlib import Path

from mtjsim.engine.report import fmt_value, mm
from mtjsim.studies.kit.report import md_table, write_report
from mtjsim.studies.sweep_analysis import MARGINAL_FACTOR, Linearisation, agreement
from mtjsim.studies.sweep_figures import distributions, heatmap, scatter
from mtjsim.studies.sweep_spec import Sweep
from mtjsim.studies.sweep_table import build_rows, write_table


def _table(header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table (the kit's: cells through fmt_value, | escaped) and the blank line after it."""
    return [*md_table(header, ([fmt_value(c) for c in r] for r in rows)), ""]


def _axes_text(sweep: Sweep, name: str) -> str:
    b = sweep.block(name)
    parts = []
    if b.n > 1 or b.random:
        drawn = ", ".join(f"{k} ~ {kind}{fmt_value(list(args))}" for k, kind, args in b.random)
        parts.append(f"{b.n} draws (seed {b.seed}) of {drawn}")
    if b.cases:
        parts.append("cases " + ", ".join(b.cases))
    for k, v in b.grid:
        shown = (", ".join(fmt_value(x) for x in v) if len(v) <= 8
                 else f"{fmt_value(v[0])} … {fmt_value(v[-1])} ({len(v)} values)")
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
            lines += _comparison(brows, bnum)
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
    write_report(out, "report", f"mtjsim sweep {sweep.name}", lines, numbers)
    return numbers


def _summary_table(rows: list[dict]) -> list[str]:
    keys = [k for k in rows[0] if k.startswith("set.")] if rows else []
    return _table(["point", *keys, "status", "rms (mm)", "steady rms (mm)", "max (mm)", "energy (J)"],
                  [[r["point"], *(r.get(k) for k in keys), r["status"], mm(r.get("rms_error_m")),
                    mm(r.get("rms_error_steady_m")), mm(r.get("max_error_m")), r.get("energy_J")] for r in rows])


def _comparison(rows: list[dict], bnum: dict) -> list[str]:
    found = agreement(rows)
    bnum.update(found)
    n = found["verdicts"]
    bad = [r for r in rows if r.get("verdict") == "disagree"]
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
