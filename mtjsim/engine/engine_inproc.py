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

The law's timing (:class:`mtjsim.engine.plan.LawTiming`): ``timing.control = "sampled"`` (the rig's) evaluates it
once per tick as above; ``"continuous"`` evaluates it every ``timing.substep`` (the FMU stepped at that
step, the command held over it, the same channel at every evaluation), so that the loop converges to the
continuous-time law as the substep shrinks. The law reads the memory it returned ``memory_steps``
evaluations ago (:class:`controller.delay_line.MemoryDelayLine`: MTJ's F(t − Δt_n)); sampled with the
default ``memory_delay = dt`` that is the last tick's, as in the controller node. ``ticks.csv`` keeps one
row per tick (the state at t_n and the command computed from it); with several evaluations a tick the
energy and the peak torques are taken at the law's step (``TickLog.fine``).

``bus.timing = "wire"`` (sampled, lockstep): tick n's frames are timed on the modelled wire
(:class:`bridge.wiretime.WireModel`, built from the values they carry, as the plant node times the frames it
exchanges) and the command acts from its set's arrival, the tick before's command until then (the FMU's step split
there, :meth:`plant_fmu.stepper.FmuStepper.do_step_switched`); ticks.csv gains the timeline columns.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import numpy as np

from bridge.hold import CommandHold
from bridge.impairments import Saturation, SensorNoise
from bridge.wiretime import WireModel
from controller.delay_line import MemoryDelayLine
from mtjsim.engine.plan import RunPlan
from mtjsim.engine.results import TickLog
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
    law, trajectory = plan.law, plan.reference
    codec = None if (s.bus.ideal if ideal is None else ideal) else plan.codec
    rig = plan.plant_node  # what the plant node would do, modelled here: its noise, its actuation
    noise = SensorNoise(rig.q_std, rig.qd_std, rig.seed, rig.quaternions)
    actuation = rig.actuation
    saturate = Saturation(np.array(s.actuators.tau_max))
    dt = s.timing.dt
    timing = plan.law_timing
    per_tick, step = timing.per_tick, timing.step
    # (an ideal channel's frames take time too: the wire builds them from the plan's codec)
    wire = WireModel(plan.codec, rig.wire, rig.compute, dt) if rig.wire is not None else None
    log = TickLog(ticks=s.ticks, nq=spec.nq, nv=spec.nv, ntask=law.model.ntask, dt=dt, timeline=wire is not None)
    applied = np.zeros(spec.nv)  # the torque on the plant at the end of the tick before (wire: until one lands)
    figures: dict = {"ct_ill_conditioned_ticks": 0, "cmd_clipped_ticks": 0, "sensor_clipped_ticks": 0,
                     "nonfinite_commands": 0, "nonfinite_first_tick": None, "nonfinite_since_tick": None}
    hold = CommandHold(spec.nv, s.timing.watchdog_ticks * per_tick)  # the same watchdog time at any step
    in_transit: deque = deque()  # timing.delay_ticks: commands on their way to the plant
    delay_steps = s.timing.delay_ticks * per_tick
    memory = MemoryDelayLine(law.initial_memory(), timing.memory_steps)
    fine = _FineFigures(spec.nv, s.ticks, step) if per_tick > 1 else None
    setup = time.perf_counter()
    with FmuStepper(spec.fmu, step, start_values=rig.start_values) as plant:
        out = plant.outputs()
        wall = time.perf_counter()
        figures["setup_s"] = wall - setup
        try:
            for n in range(s.ticks):
                for j in range(per_tick):
                    i = n * per_tick + j  # the law's evaluation count, the FMU's step count
                    t = n * dt + j * step
                    q, qd = out["q"], out["qd"]
                    q_meas, qd_meas = noise.apply(q, qd)
                    if codec is not None:
                        q_meas, qd_meas, clipped = codec.clamp_sensors(q_meas, qd_meas)
                        figures["sensor_clipped_ticks"] += clipped
                        q_meas, qd_meas = codec.quantise_sensors(q_meas, qd_meas)
                    cmd, new_memory = law.compute(t, q_meas, qd_meas, trajectory.sample(t), memory.read())
                    memory.write(new_memory)
                    computed = actuation.to_actuators(q_meas, cmd.tau)
                    fresh: np.ndarray | None = computed
                    if not np.isfinite(computed).all():  # dropped, as the controller node drops it
                        figures["nonfinite_commands"] += 1
                        for key in ("nonfinite_first_tick", "nonfinite_since_tick"):  # the first; this streak's
                            figures[key] = n if figures[key] is None else figures[key]
                        fresh = None
                    else:
                        figures["nonfinite_since_tick"] = None
                    if fresh is not None and codec is not None:
                        computed, clipped = codec.clamp_commands(computed)
                        figures["cmd_clipped_ticks"] += clipped
                        fresh = codec.quantise_commands(computed)
                    in_transit.append(fresh)
                    fresh = in_transit.popleft() if len(in_transit) > delay_steps else None
                    tau_cmd, age = hold.update(i, fresh)
                    tau = saturate(tau_cmd)
                    if j == 0:
                        log.record(n, t=t, q=q, qd=qd, q_meas=q_meas, qd_meas=qd_meas, tau_cmd=tau_cmd, tau=tau,
                                   k=cmd.k, cmd_age=age // per_tick)
                        figures["ct_ill_conditioned_ticks"] += cmd.ill_conditioned
                    if wire is None:
                        plant.set_inputs(tau=actuation.to_generalised(q, tau))
                        plant.do_step(i)
                    else:
                        sensors_at, command_at, landed = wire.land(n, q_meas, qd_meas, fresh)
                        log.data["sensors_at"][n], log.data["command_at"][n] = sensors_at, command_at
                        plant.do_step_switched(i, landed, {"tau": actuation.to_generalised(q, applied)},
                                               {"tau": actuation.to_generalised(q, tau)})
                        applied = tau
                    out = plant.outputs()
                    if fine is not None:
                        fine.add(n, tau_cmd, tau, qd, out["qd"])
                if progress is not None:
                    progress(n + 1)
            log.final_qd = out["qd"]
        except PlantError as exc:
            figures["failure"] = f"the plant failed at tick {log.rows}: {exc}"
        except KeyboardInterrupt:
            figures["failure"] = f"interrupted at tick {log.rows}"
            figures["interrupted"] = True
        figures["wall_s"] = time.perf_counter() - wall
    if fine is not None:
        fine.finish(log)
        figures["law_evaluations_per_tick"] = per_tick
    figures["watchdog_trips"] = hold.trips
    if wire is not None:
        figures["wire"] = wire.figures(log.data["sensors_at"][:log.rows], log.data["command_at"][:log.rows])
    return log, figures


class _FineFigures:
    """Energy ∫Σ|τᵢ q̇ᵢ| dt (the trapezoid rule at the law's step, τ held over it) and peak torques, taken at
    every evaluation of the law rather than at the rows."""

    def __init__(self, nv: int, ticks: int, step: float):
        self.half_step = 0.5 * step
        self.energy = 0.0
        self.at_rows = np.zeros(ticks + 1)  # the energy at t_n; [rows] the whole run's
        self.peak_rows = np.zeros((ticks, nv))  # the largest |τ| applied over each tick
        self.peak_tau = np.zeros(nv)
        self.peak_tau_cmd = np.zeros(nv)

    def add(self, n: int, tau_cmd: np.ndarray, tau: np.ndarray, qd: np.ndarray, qd_next: np.ndarray) -> None:
        size = np.abs(tau)
        self.energy += self.half_step * float(size @ (np.abs(qd) + np.abs(qd_next)))  # |τ q̇| = |τ| |q̇|
        self.at_rows[n + 1] = self.energy
        np.maximum(self.peak_rows[n], size, out=self.peak_rows[n])
        np.maximum(self.peak_tau, size, out=self.peak_tau)
        np.maximum(self.peak_tau_cmd, np.abs(tau_cmd), out=self.peak_tau_cmd)

    def finish(self, log: TickLog) -> None:
        """Hands the figures to the log (for a partial run: up to its last complete row)."""
        rows = log.rows
        log.fine = {"energy_J": float(self.at_rows[rows]), "peak_tau": self.peak_tau.tolist(),
                    "peak_tau_cmd": self.peak_tau_cmd.tolist(), "energy_at_rows": self.at_rows[: rows + 1].copy(),
                    "peak_tau_rows": self.peak_rows[:rows].copy()}
