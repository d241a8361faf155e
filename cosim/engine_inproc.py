"""The in-process reference loop: the FMU stepped through FMPy and the law run every dt, no bus.

The command computed from the sample at t_n is held over [t_n, t_n + dt). The channel is the one the
CAN path has, without the bus: the same seeded sensor noise, the same codec (readings clamped to the
frames' range and quantised by their scaling; commands limited to the command frames' range and
quantised), the same saturation and actuation map (body-frame base forces: the controller's rotation
with the measured attitude, the plant's with the true one), and a non-finite command dropped as the
nodes drop it (the last one
held, zero torque after ``timing.watchdog_ticks``). So with the same seed a lockstep run over CAN gives the same
``ticks.csv``. With ``codec=None`` (``bus.ideal``) there is no quantisation nor range limit. This loop
is the oracle for the CAN path and the monolithic baseline for performance, so it does nothing else.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from bridge.hold import CommandHold
from bridge.impairments import saturate
from cosim.plan import RunPlan
from cosim.results import TickLog
from plant_fmu.stepper import FmuStepper, PlantError


def run_inproc(plan: RunPlan, progress: Callable[[int], None] | None = None, *, ideal: bool | None = None,
               ) -> tuple[TickLog, dict]:
    """Runs the plan; returns the log and figures for the summary: wall_s (the ticks' wall time),
    setup_s (unpacking and initialising the FMU), ct_ill_conditioned_ticks.

    A failure of the plant (a diverging simulation) or Ctrl-C ends the loop early: the log holds the
    ticks done so far and the figures say why (``failure``), so that the caller can flush and mark
    partial results. The task columns (x, x_des, e) are filled by the caller.
    """
    s, spec = plan.scenario, plan.spec
    law, trajectory = plan.controller()
    codec = None if (s.bus.ideal if ideal is None else ideal) else plan.codec()
    noise = plan.sensor_noise()
    actuation = plan.actuation()
    tau_max = np.array(s.actuators.tau_max)
    dt = s.timing.dt
    log = TickLog(ticks=s.ticks, nq=spec.nq, nv=spec.nv, ntask=law.model.ntask, dt=dt)
    figures: dict = {"ct_ill_conditioned_ticks": 0, "cmd_clipped_ticks": 0, "sensor_clipped_ticks": 0,
                     "nonfinite_commands": 0}
    hold = CommandHold(spec.nv, s.timing.watchdog_ticks)
    memory = law.initial_memory()
    setup = time.perf_counter()
    with FmuStepper(spec.fmu, dt, start_values=plan.start_values()) as plant:
        out = plant.outputs()
        wall = time.perf_counter()
        figures["setup_s"] = wall - setup
        try:
            for n in range(s.ticks):
                t = n * dt
                q, qd = out["q"], out["qd"]
                q_meas, qd_meas = noise.apply(q, qd)
                if codec is not None:
                    q_meas, qd_meas, clipped = codec.clamp_sensors(q_meas, qd_meas)
                    figures["sensor_clipped_ticks"] += clipped
                    q_meas, qd_meas = codec.quantise_sensors(q_meas, qd_meas)
                cmd, memory = law.compute(t, q_meas, qd_meas, trajectory.sample(t), memory)
                fresh = actuation.to_actuators(q_meas, cmd.tau)
                if not np.all(np.isfinite(fresh)):  # dropped, as the controller node drops it
                    figures["nonfinite_commands"] += 1
                    fresh = None
                elif codec is not None:
                    fresh, clipped = codec.clamp_commands(fresh)
                    figures["cmd_clipped_ticks"] += clipped
                    fresh = codec.quantise_commands(fresh)
                tau_cmd, age = hold.update(n, fresh)
                tau = saturate(tau_cmd, tau_max)
                log.record(n, t=t, q=q, qd=qd, q_meas=q_meas, qd_meas=qd_meas, tau_cmd=tau_cmd, tau=tau, k=cmd.k,
                           cmd_age=age)
                figures["ct_ill_conditioned_ticks"] += cmd.ill_conditioned
                plant.set_inputs(tau=actuation.to_generalised(q, tau))
                plant.do_step(n)
                out = plant.outputs()
                if progress is not None:
                    progress(n + 1)
            log.final_qd = out["qd"]
        except PlantError as exc:
            figures["failure"] = f"the plant failed at tick {log.rows}: {exc}"
        except KeyboardInterrupt:
            figures["failure"] = f"interrupted at tick {log.rows}"
            figures["interrupted"] = True
        figures["wall_s"] = time.perf_counter() - wall
    figures["watchdog_trips"] = hold.trips
    return log, figures
