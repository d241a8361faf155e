"""Figures for the plant FMU: build time, and µs per 10 ms communication step of two_link.

    python bench/fmu_step.py [--steps N]

Prints, side by side from one run: the time to build the FMU from scratch; µs per tick through
FmuStepper (set tau, doStep, get q and qd: what the plant node does each tick) against the bare
fmi2DoStep through FMPy's ctypes function (the physics: 10 RK4 substeps of h = 1 ms) and against
FMPy's own high-level FMU2Slave.setReal/doStep/getReal calls. Figures, not assertions.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from plant_fmu.build import build_fmu
from plant_fmu.stepper import FmuStepper

DT = 0.01


def per_step_us(step, n: int, repeats: int = 5) -> tuple[float, float]:
    """Median and best µs per call of step(k) over `repeats` runs of n steps."""
    runs = []
    for r in range(repeats):
        t0 = time.perf_counter()
        for k in range(r * n, (r + 1) * n):
            step(k)
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(runs), min(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = build_fmu("two_link", Path(tmp))
        build_s = time.perf_counter() - t0
        size_mb = path.stat().st_size / 1e6
        tau = np.array([1.0, 0.5])

        plant = FmuStepper(path, DT)

        def stepper_tick(k: int) -> None:
            plant.set_inputs(tau=tau)
            plant.do_step(k)
            plant.outputs()

        tick = per_step_us(stepper_tick, args.steps)
        plant.reset()
        raw = plant._fmu._functions["fmi2DoStep"]
        c = plant._fmu.component
        bare = per_step_us(lambda k: raw(c, k * DT, DT, 1), args.steps)
        plant.close()

        md = read_model_description(str(path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        unzipped = extract(str(path), tempfile.mkdtemp(dir=tmp))
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="two_link")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        vr_tau = [vr["tau[1]"], vr["tau[2]"]]
        vr_out = [vr["q[1]"], vr["q[2]"], vr["qd[1]"], vr["qd[2]"]]

        def fmpy_tick(k: int) -> None:
            fmu.setReal(vr_tau, [1.0, 0.5])
            fmu.doStep(k * DT, DT)
            fmu.getReal(vr_out)

        high = per_step_us(fmpy_tick, args.steps)
        fmu.terminate()
        fmu.freeInstance()

    print(f"FMU build (compile + pack, from scratch): {build_s:.2f} s, {size_mb:.1f} MB")
    print(f"µs per 10 ms step, {args.steps} steps x 5, median (best):")
    print(f"  FmuStepper set+doStep+get (plant tick) : {tick[0]:6.2f} ({tick[1]:.2f})   target <= 20")
    print(f"  bare fmi2DoStep (10 RK4 substeps)      : {bare[0]:6.2f} ({bare[1]:.2f})")
    print(f"  FMPy FMU2Slave setReal+doStep+getReal  : {high[0]:6.2f} ({high[1]:.2f})")
    print(f"  wrapper overhead over bare doStep      : {tick[0] - bare[0]:6.2f}")
    print(f"  real-time factor of the plant tick     : {DT * 1e6 / tick[0]:.0f}x")


if __name__ == "__main__":
    main()
