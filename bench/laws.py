"""µs per control step of each law on the 2-link arm, and the in-process loop's real-time factor.

    python bench/laws.py [--steps N]

The law figures time ``law.compute`` alone (the controller's model evaluation included) over states
along a real run; the loop figure is the whole ``mtjsim run --set bus.interface=inproc`` tick (FMU
step, law, truth kinematics, recording), measured side by side in the same process.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from controller.law import LawConfig
from controller.laws import LAWS, make_law
from controller.robot_model import RobotModel
from controller.trajectory import PaperEq31
from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan
from plant_fmu.build import model_xml


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    states = [(np.array([0.03, np.pi / 2]) + rng.normal(0, 0.3, 2), rng.normal(0, 1, 2)) for _ in range(args.steps)]
    traj = PaperEq31(1.0)
    refs = [traj.sample(0.01 * n) for n in range(args.steps)]
    config = LawConfig(kp=np.array([30.0, 30.0]), kd=np.array([60.0, 60.0]))  # each law's default options
    print(f"µs per control step (law.compute incl. its model evaluation), {args.steps} steps x 5, median (best)")
    for name in LAWS:
        law = make_law(name, RobotModel(model_xml("two_link")), config)
        runs = []
        for _ in range(5):
            memory = law.initial_memory()
            t0 = time.perf_counter()
            for n, ((q, qd), ref) in enumerate(zip(states, refs, strict=True)):
                _, memory = law.compute(0.01 * n, q, qd, ref, memory)
            runs.append((time.perf_counter() - t0) / args.steps * 1e6)
        print(f"  {name:4}: {statistics.median(runs):6.2f} ({min(runs):.2f})")
    print("in-process loop (10 s of Example 1, dt = 10 ms), median of 3:")
    with tempfile.TemporaryDirectory() as tmp:
        for name in LAWS:
            rtf, per_tick = [], []
            for i in range(3):
                s = load_scenario("example1",
                                  ["engine=inproc", f"controller.law={name}"])
                summary = run(make_plan(s), Path(tmp) / f"{name}{i}").summary
                rtf.append(summary["real_time_factor"])
                per_tick.append(summary["wall_s"] / summary["ticks"] * 1e6)
            print(f"  {name:4}: {statistics.median(rtf):5.0f}x real time, "
                  f"{statistics.median(per_tick):6.1f} µs per tick")


if __name__ == "__main__":
    main()
