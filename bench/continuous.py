"""The continuous reading's cost: µs per law evaluation (one FMU substep each) and the real-time factor of
the in-process engine at each substep, for the Fig. 4 cases; and what each halving of the substep does
to the figures (energy, tracking RMS) over the run.

    python bench/continuous.py [--duration S] [--steps 1e-3 5e-4 ...] [--thresholds 1000]

A run that diverges is reported as such. Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from mtjsim.studies.paper_example1 import readings as rd
from mtjsim.studies.paper_example1.cases import CASES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--steps", type=float, nargs="+", default=[1e-3, 5e-4, 2.5e-4, 1.25e-4])
    ap.add_argument("--thresholds", type=float, default=1000.0, help="MTJ's e_max = ė_max")
    args = ap.parse_args()
    print(f"duration {args.duration} s, continuous reading, memory F(t − 10 ms); MTJ e_max = ė_max = "
          f"{args.thresholds:g}")
    print(f"{'law':4} {'h/ms':>7} {'µs/eval':>8} {'RTF':>6} {'energy/J':>12} {'track/mm':>9} {'peak τ':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for law in CASES["fig4"]:
            extra = (f"controller.e_max={args.thresholds:g}", f"controller.edot_max={args.thresholds:g}")
            for h in args.steps:
                job = rd.Job(str(Path(tmp) / f"{law}-{h}"),
                             (*rd.case_sets("fig4", law, extra), f"timing.substep={h}", rd.NO_CHECK), args.duration)
                s = rd.run_job(job)
                evals = s["ticks"] * round(0.01 / h)
                us = s["wall_s"] / evals * 1e6 if evals else float("nan")
                track = s.get("rms_error_tracking_m")
                tail = "" if not s.get("partial") else f"  DIVERGED at t = {s['sim_s']:.2f} s"
                print(f"{law:4} {h * 1e3:7.4g} {us:8.1f} {s['real_time_factor'] or 0:6.1f} {s['energy_J']:12.5g} "
                      f"{'-' if track is None else f'{track * 1e3:9.3f}':>9} {max(s['peak_tau']):9.4g}{tail}")


if __name__ == "__main__":
    main()
