"""The embedded default job (until the co-simulation runner lands): the paper's Example 1 arm as an FMU.

Builds (or takes from the cache) ``two_link.fmu``, steps it through FMPy at 10 ms from the paper's
initial state with zero torque, and prints the state once a second with the kinetic energy, which a
torque-free arm must conserve: its drift is the integrator's error.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from plant_fmu.build import fmu_path, model_xml
from plant_fmu.stepper import FmuStepper

DT = 0.01


def kinetic_energy(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, qd: np.ndarray) -> float:
    data.qpos[:], data.qvel[:] = q, qd
    mujoco.mj_forward(model, data)
    mujoco.mj_energyVel(model, data)
    return float(data.energy[1])


def run_demo(duration: float = 10.0) -> None:
    path = fmu_path("two_link")
    print(f"plant FMU: {path}")
    model = mujoco.MjModel.from_xml_path(str(model_xml("two_link")))
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    data = mujoco.MjData(model)
    ticks = round(duration / DT)
    wall = time.perf_counter()
    with FmuStepper(path, DT) as plant:
        out = plant.outputs()
        e0 = kinetic_energy(model, data, out["q"], out["qd"])
        print("    t/s      q1/rad    q2/rad  qd1/(rad/s) qd2/(rad/s)   T/J      drift")
        for k in range(ticks + 1):
            if k % 100 == 0:
                q, qd = out["q"], out["qd"]
                e = kinetic_energy(model, data, q, qd)
                drift = (e - e0) / e0
                print(f"{k * DT:7.2f} {q[0]:10.5f} {q[1]:9.5f} {qd[0]:11.5f} {qd[1]:11.5f} {e:8.5f} {drift:9.1e}")
            if k < ticks:
                plant.set_inputs(tau=np.zeros(2))
                plant.do_step(k)
                out = plant.outputs()
    wall = time.perf_counter() - wall
    print(f"{ticks} steps of {DT * 1e3:.0f} ms in {wall:.3f} s wall ({ticks * DT / wall:.0f}x real time)")
