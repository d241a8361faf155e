"""``mtjsim demo``: a short table of the paper's Example 1, Fig. 4 / Table II cases over the bus.

Runs the four laws of Fig. 4 (TJ 150/300, MTJ 30/60, MB case 1 with the exact model, MB case 2 with
10 % mass error) on the shipped ``example1`` scenario as two processes over a real bus
(``bus.interface = auto``: SocketCAN vcan0 if it is up, else udp_multicast on an interface-local IPv6
group), lockstep, and prints the figures side by side. Each run's ticks.csv, summary.json, report.md,
plots, CAN log and DBC go to ``out/demo/<law>/``. (The full reproduction is ``mtjsim paper example1``.)
"""

from __future__ import annotations

from pathlib import Path

from mtjsim.engine.outdir import make_folder
from mtjsim.engine.plan import DEFAULT_TAU_RANGE, load_scenario, make_plan
from mtjsim.engine.report import mm
from mtjsim.studies.kit import CaseRunner, Outcome, md_table, write_report
from mtjsim.studies.paper_example1.cases import CASES, SCENARIO

COLUMNS = ("law", "rms/mm", "steady/mm", "max/mm", "energy/J", "peak τ/N·m", "frames", "rejected")


def run_demo(out: Path = Path("out/demo"), duration: float = 10.0, interface: str = "auto",
             runner: CaseRunner | None = None) -> list[list]:
    """Runs the four cases into ``out/<law>/``, prints their figures side by side as they complete, and
    writes the same table to ``out/demo.md`` (.html, .json); returns its rows."""
    runner = runner or CaseRunner("mtjsim demo")
    print(f"Example 1, Fig. 4 cases (ω = 1 rad/s, dt = 10 ms, {duration:g} s), plant and controller as two "
          f"processes over CAN -> {out}/ (each case's folder there as it completes)")
    print(f"{'law':4} {'rms/mm':>8} {'steady/mm':>9} {'max/mm':>8} {'energy/J':>9} {'peak τ/N·m':>14} "
          f"{'frames':>7} {'rejected':>8}", flush=True)
    bus, rows = "", []
    runner.phase("Fig. 4 cases", len(CASES["fig4"]))
    for law, sets in CASES["fig4"].items():
        s = load_scenario(SCENARIO, [f"bus.interface={interface}", f"timing.duration={duration}", *sets])
        result = runner.run(law, make_plan(s), out / law, plots=True)
        r = result.summary
        if not result.ok:
            print(f"{law:4} did not complete (at t = {result.completed_s:.2f} s): {result.failure}", flush=True)
            rows.append([law, f"did not complete (at t = {result.completed_s:.2f} s): {result.failure}",
                         *[""] * (len(COLUMNS) - 2)])
            continue
        peak = "/".join(f"{p:.0f}" for p in r["peak_tau"])
        note = ""
        if r.get("cmd_clipped_ticks"):
            note = (f"  unstable: the command hit the frames' ±{DEFAULT_TAU_RANGE:g} N·m range in "
                    f"{r['cmd_clipped_ticks']} ticks")
        print(f"{law:4} {mm(r['rms_error_m']):>8} {mm(r['rms_error_steady_m']):>9} {mm(r['max_error_m']):>8} "
              f"{r['energy_J']:9.1f} {peak:>14} {r['frames_logged']:7d} {r['e2e_rejected']:8d}{note}", flush=True)
        rows.append([law + note.replace("  ", " (") + (")" if note else ""), mm(r["rms_error_m"]),
                     mm(r["rms_error_steady_m"]), mm(r["max_error_m"]), f"{r['energy_J']:.1f}", peak,
                     r["frames_logged"], r["e2e_rejected"]])
        bus = r.get("interface", "")
    print(f"bus: {bus}; each run's CAN log and DBC are beside its report")
    lines = ["# Example 1, Fig. 4 cases over the bus", "",
             f"ω = 1 rad/s, dt = 10 ms, {duration:g} s; bus: {bus or '–'}. Each case's run folder: `<law>/`.", "",
             *md_table(COLUMNS, rows)]
    write_report(out, "demo", "mtjsim demo", lines, {"duration_s": duration, "bus": bus, "columns": COLUMNS,
                                                       "rows": rows, "incomplete": runner.incomplete})
    return rows


def main(args) -> Outcome:
    """``mtjsim demo``."""
    out = make_folder(Path(args.out))
    runner = CaseRunner("mtjsim demo")
    rows = run_demo(out, duration=args.duration, runner=runner)
    incomplete = [f"{case}: {why}" for case, why in runner.incomplete.items()]
    return Outcome(report=f"{out / 'demo.md'} (and demo.html, demo.json)", incomplete=incomplete,
                   failed="no case completed: the demo can say nothing" if len(incomplete) == len(rows) else None)
