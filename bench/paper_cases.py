"""The paper's Example 1 cases in the in-process loop: a table of RMS, steady-state RMS (t ≥ 2 s) and
max task error, energy and peak torque per law, at the paper's dt = 10 ms and, for comparison, 1 ms.

    python bench/paper_cases.py [--duration S] [--dt 0.01 0.001]

A run that diverges is reported as such (with the tick it failed at), not hidden.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.studies.paper_example1.cases import CASES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--dt", type=float, nargs="+", default=[0.01, 0.001])
    args = ap.parse_args()
    print(f"duration {args.duration} s; errors in mm; energy ∫Σ|τ q̇| dt in J; peak |τ| in N·m")
    print(f"{'case':5} {'law':4} {'dt/ms':>5} {'rms':>8} {'steady':>8} {'max':>8} {'final':>8} {'energy':>8} "
          f"{'peak τ1':>8} {'peak τ2':>8} {'k_min':>6} {'RTF':>5}")
    with tempfile.TemporaryDirectory() as tmp:
        for fig, laws in CASES.items():
            for law, sets in laws.items():
                for dt in args.dt:
                    s = load_scenario("example1",
                                      ["engine=inproc", f"timing.duration={args.duration}", f"timing.dt={dt}",
                                       *sets])
                    out = Path(tmp) / f"{fig}-{law}-{dt}"
                    result = run(make_plan(s), out, plots=False)
                    r = result.summary
                    if not result.ok:
                        print(f"{fig:5} {law:4} {dt * 1e3:5.0f}  DIVERGED at t = {r['ticks'] * dt:.2f} s "
                              f"(peak τ {max(r['peak_tau']):.0f} N·m before)")
                        continue
                    k = f"{r['k_min']:6.4f}" if r["k_min"] is not None else "     -"
                    print(f"{fig:5} {law:4} {dt * 1e3:5.0f} {r['rms_error_m'] * 1e3:8.3f} "
                          f"{r['rms_error_steady_m'] * 1e3:8.3f} {r['max_error_m'] * 1e3:8.3f} "
                          f"{r['final_error_m'] * 1e3:8.3f} {r['energy_J']:8.1f} {r['peak_tau'][0]:8.1f} "
                          f"{r['peak_tau'][1]:8.1f} {k} {r['real_time_factor']:5.0f}")


if __name__ == "__main__":
    main()
