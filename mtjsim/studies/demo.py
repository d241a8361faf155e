"""``mtjsim demo``: a short table of the paper's Example 1, Fig. 4 / Table II cases over the bus.

Runs the four laws of Fig. 4 (TJ 150/300, MTJ 30/60, MB case 1 with the exact model, MB case 2 with
10 % mass error) on the shipped ``example1`` scenario as two processes over a real bus
(``bus.interface = auto``: SocketCAN vcan0 if it is up, else udp_multicast on an interface-local IPv6
group), lockstep, and prints the figures side by side. Each run's ticks.csv, summary.json, report.md,
plots, CAN log and DBC go to ``out/demo/<law>/``. (The full reproduction is ``mtjsim paper example1``.)
"""

from __future__ import annotations

from pathlib import Path

from mtjsim import scenarios
from mtjsim.engine.execute import run
from mtjsim.engine.plan import DEFAULT_TAU_RANGE, load_scenario, make_plan
from mtjsim.engine.report import mm
from mtjsim.studies.paper_cases import CASES


def run_demo(out: Path = Path("out/demo"), duration: float = 10.0, interface: str = "auto") -> None:
    print(f"Example 1, Fig. 4 cases (ω = 1 rad/s, dt = 10 ms, {duration:g} s), plant and controller as two "
          f"processes over CAN -> {out}/")
    print(f"{'law':4} {'rms/mm':>8} {'steady/mm':>9} {'max/mm':>8} {'energy/J':>9} {'peak τ/N·m':>14} "
          f"{'frames':>7} {'rejected':>8}")
    bus = ""
    for law, sets in CASES["fig4"].items():
        s = load_scenario(scenarios.path("example1"), [f"bus.interface={interface}", f"timing.duration={duration}",
                                                       *sets])
        result = run(make_plan(s), out / law)
        r = result.summary
        if result.interrupted:
            raise KeyboardInterrupt(f"interrupted during {law}: partial results in {out / law}")
        if not result.ok:
            print(f"{law:4} did not complete (at t = {result.completed_s:.2f} s): {result.failure}")
            continue
        peak = "/".join(f"{p:.0f}" for p in r["peak_tau"])
        note = ""
        if r.get("cmd_clipped_ticks"):
            note = (f"  unstable: the command hit the frames' ±{DEFAULT_TAU_RANGE:g} N·m range in "
                    f"{r['cmd_clipped_ticks']} ticks")
        print(f"{law:4} {mm(r['rms_error_m']):>8} {mm(r['rms_error_steady_m']):>9} {mm(r['max_error_m']):>8} "
              f"{r['energy_J']:9.1f} {peak:>14} {r['frames_logged']:7d} {r['e2e_rejected']:8d}{note}")
        bus = r.get("interface", "")
    print(f"bus: {bus}; each run's CAN log and DBC are beside its report")
