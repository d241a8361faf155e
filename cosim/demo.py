"""The embedded default job (``mtjsim`` with no arguments): the paper's Example 1, Fig. 4 / Table II.

Runs the four laws of Fig. 4 (TJ 150/300, MTJ 30/60, MB case 1 with the exact model, MB case 2 with
10 % mass error) on ``scenarios/example1.toml`` and prints the figures side by side. Until the CAN
runner lands this uses the in-process loop (``bus.interface=inproc``); each run's ticks.csv,
summary.json, report.md and plots go to ``out/demo/<law>/``.
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim.assembly import DEFAULT_TAU_RANGE, load_scenario
from cosim.errors import RunFailed
from cosim.paper_cases import CASES
from cosim.run import run

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "example1.toml"


def run_demo(out: Path = Path("out/demo"), duration: float = 10.0) -> None:
    print(f"Example 1, Fig. 4 cases (ω = 1 rad/s, dt = 10 ms, {duration:g} s), in-process loop -> {out}/")
    print(f"{'law':4} {'rms/mm':>8} {'steady/mm':>9} {'max/mm':>8} {'energy/J':>9} {'peak τ/N·m':>14}")
    for law, sets in CASES["fig4"].items():
        s = load_scenario(SCENARIO, ["bus.interface=inproc", f"timing.duration={duration}", *sets])
        try:
            r = run(s, out / law)
        except RunFailed:
            r = json.loads((out / law / "summary.json").read_text())
            print(f"{law:4} diverged at t = {r['ticks'] * s.timing.dt:.2f} s (the sampled loop is unstable "
                  "at these gains; see scenarios/README.md)")
            continue
        peak = "/".join(f"{p:.0f}" for p in r["peak_tau"])
        note = ""
        if r.get("cmd_clipped_ticks"):
            note = (f"  unstable: the command hit the frames' ±{DEFAULT_TAU_RANGE:g} N·m range in "
                    f"{r['cmd_clipped_ticks']} ticks")
        print(f"{law:4} {mm(r['rms_error_m']):>8} {mm(r['rms_error_steady_m']):>9} {mm(r['max_error_m']):>8} "
              f"{r['energy_J']:9.1f} {peak:>14}{note}")


def mm(metres: float | None) -> str:
    return "-" if metres is None else f"{metres * 1e3:.2f}"
