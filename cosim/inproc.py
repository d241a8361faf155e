"""The in-process reference loop: the FMU stepped through FMPy and the law run every dt, no bus.

The command computed from the sample at t_n is held over [t_n, t_n + dt). This loop is the oracle
for the CAN path (same impairments, same law, same order of operations) and the monolithic baseline
for performance, so it does nothing else.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from bridge.impairments import saturate
from controller.law import ControlLaw
from controller.trajectory import Trajectory
from cosim import assembly
from cosim.results import TickLog
from cosim.scenario import Scenario
from plant_fmu.stepper import FmuStepper, PlantError


def run_inproc(s: Scenario, spec: assembly.PlantSpec, law: ControlLaw, trajectory: Trajectory,
               progress: Callable[[int], None] | None = None) -> tuple[TickLog, dict]:
    """Runs the scenario; returns the log and figures for the summary: wall_s (the ticks' wall time),
    setup_s (unpacking and initialising the FMU), ct_ill_conditioned_ticks.

    A failure of the plant (a diverging simulation) or Ctrl-C ends the loop early: the log holds the
    ticks done so far and the figures say why (``failure``), so that the caller can flush and mark
    partial results.
    """
    truth = assembly.truth_model(s, spec)
    noise = assembly.sensor_noise(s)
    tau_max = np.array(s.actuators.tau_max)
    dt = s.timing.dt
    log = TickLog(ticks=s.ticks, nq=spec.nq, nv=spec.nv, ntask=law.model.ntask, dt=dt)
    figures: dict = {"ct_ill_conditioned_ticks": 0}
    memory = law.initial_memory()
    setup = time.perf_counter()
    with FmuStepper(spec.fmu, dt, start_values=assembly.start_values(s)) as plant:
        out = plant.outputs()
        wall = time.perf_counter()
        figures["setup_s"] = wall - setup
        try:
            for n in range(s.ticks):
                t = n * dt
                q, qd = out["q"], out["qd"]
                q_meas, qd_meas = noise.apply(q, qd)
                ref = trajectory.sample(t)
                cmd, memory = law.compute(t, q_meas, qd_meas, ref, memory)
                tau = saturate(cmd.tau, tau_max)
                x = truth.evaluate(q, qd).x
                log.record(n, t=t, q=q, qd=qd, q_meas=q_meas, qd_meas=qd_meas, x=x, x_des=ref.x, e=ref.x - x,
                           tau_cmd=cmd.tau, tau=tau, k=cmd.k, cmd_age=0)
                figures["ct_ill_conditioned_ticks"] += cmd.ill_conditioned
                plant.set_inputs(tau=tau)
                plant.do_step(n)
                out = plant.outputs()
                if progress is not None:
                    progress(n + 1)
            log.final_qd = out["qd"]
        except PlantError as exc:
            figures["failure"] = f"the plant failed at tick {log.rows}: {exc}"
        except KeyboardInterrupt:
            figures["failure"] = f"interrupted at tick {log.rows}"
        figures["wall_s"] = time.perf_counter() - wall
    return log, figures
