"""The plant node: the rig process. Steps the FMU, publishes sensor frames, applies commands.

Each tick n, with the true state at t_n = n·dt:

1. sensor readings = state + seeded noise, clamped to what the frames carry; SYNC(n) and the sensor
   frames of tick n go out (their protection's counter: n mod its counter's range);
2. the command for tick n:

   - ``lockstep`` (strict): the plant steps tick n only with tick n's complete, valid command set, or
     with the controller's word that there is none for tick n (heartbeat fault NO_COMMAND: it dropped
     a non-finite command, or the modelled bus lost one of its frames — ``faults.*``), in which case
     the hold policy applies. Frames the transport loses are recovered: when the answer is overdue
     (``timing.resend_after``, doubling up to RESEND_MAX_S) the plant sends tick n's frames again,
     unchanged, and the controller answers a repeated SYNC(n) again. If the answer has not come after
     ``timing.cmd_timeout`` wall seconds, or the controller reports it has ended, the run fails (never
     a step on a stale command). When the modelled bus loses one of the plant's own frames of tick n
     (``faults.sensor_*``), the sensor set of tick n never reaches the controller: the plant applies
     the hold policy for that tick without waiting. A lossy transport costs time; the results are
     those of the same seed on any transport and under any load.
   - ``realtime``: the node waits until ``rt_wait``·dt after its deadline for the answer to tick n and
     otherwise takes the newest complete valid set (with ``rt_wait = 0``: always the newest, one tick
     late); no fresh command → the hold policy.

3. the hold policy (:class:`bridge.hold.CommandHold`, the in-process loop's too): the last valid
   command is held and after ``watchdog_ticks`` ticks without one the plant applies zero torque
   (fault WATCHDOG) until a valid command comes again;
4. the command is saturated at ``tau_max`` (what is applied is logged as ``tau``), turned into the
   FMU's generalised forces (:mod:`bridge.actuation`: body-frame thrusts rotated by the true attitude;
   nothing for joints) and the FMU steps from t_n to t_n+1.

Invalid frames (E2E: CRC, repeated or wrong-sequence counter) are rejected and counted by reason.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.actuation import IDENTITY, Actuation
from bridge.clock import WallClock
from bridge.codec import Codec, Decoded
from bridge.dbc import NodeFault, NodeState
from bridge.errors import RunFailed
from bridge.hold import CommandHold
from bridge.impairments import Saturation, SensorNoise
from bridge.link import Link
from bridge.node import HEARTBEAT_TICKS, NodeShell
from bridge.nodelog import ColumnLog, percentiles_us
from bridge.wiretime import TIMELINE, Wire, WireModel
from plant_fmu.stepper import FmuStepper, PlantError

RESEND_MAX_S = 0.5


@dataclass
class PlantNodeConfig:
    fmu: Path
    dt: float
    ticks: int
    start_values: dict
    q_std: np.ndarray
    qd_std: np.ndarray
    seed: int
    tau_max: np.ndarray
    mode: str = "lockstep"
    rt_wait: float = 0.5  # realtime: fraction of dt to wait for the answer to this tick's sensors
    watchdog_ticks: int = 5
    cmd_timeout: float = 20.0  # lockstep: wall seconds to wait for one tick's answer before the run fails
    resend_after: float = 0.05  # lockstep: wall seconds before tick n's frames are sent again
    startup_timeout: float = 60.0
    kill_at: int = -1  # fault injection: the node crashes (SIGKILL) at this tick
    stuck_sensor: tuple[int, int, int] | None = None  # fault: (coordinate, from tick, for ticks; 0: to the end)
    controller_bus_off: tuple[int, int] | None = None  # fault, lockstep: ticks [a, b) no controller frame crosses
    out: Path | None = None
    quaternions: tuple[int, ...] = ()  # where a unit quaternion starts in q: its noise is a small rotation
    actuation: Actuation = IDENTITY  # the command signals → the FMU's generalised forces (bridge.actuation)
    wire: Wire | None = None  # bus.timing = wire: the frames' bit timing (None: the ideal bus, commands act at t_n)
    compute: float = 0.0  # bus.timing = wire: the controller's modelled compute time (timing.compute), s


class LivenessError(RunFailed):
    """Lockstep cannot go on: the controller does not answer (or has ended)."""


class Rig:
    """What the plant node does each tick between the FMU and the frames, without the bus: the readings it sends
    (the seeded sensor noise, a stuck sensor of ``faults.stuck_*``, clamped to what the frames carry) and what it
    applies (the hold policy over tick n's fresh command or its absence, the saturation, the actuation map into
    the FMU's generalised forces, one FMU step). The plant node runs every tick through it, and so does an
    open-loop replay of a recorded run (:mod:`mtjsim.engine.replay`): the same commands give the same frames."""

    def __init__(self, cfg: PlantNodeConfig, codec: Codec):
        self.cfg, self.codec = cfg, codec
        self.noise = SensorNoise(cfg.q_std, cfg.qd_std, cfg.seed, cfg.quaternions)
        self.hold = CommandHold(codec.layout.nv, cfg.watchdog_ticks)
        self.saturate = Saturation(cfg.tau_max)
        self._stuck_value: tuple[float, float] | None = None
        # bus.timing = wire (lockstep): each tick's frames timed on the modelled wire, its command acting from then
        self.wire = WireModel(codec, cfg.wire, cfg.compute, cfg.dt) if cfg.wire is not None else None
        self.applied = np.zeros(codec.layout.nv)  # the torque on the plant at the end of the tick before
        self._landed = 0.0  # when tick n's command acts, s after t_n (wire; 0: from t_n)

    def open_fmu(self) -> FmuStepper:
        """The plant's FMU, instantiated as the plant node instantiates it (PlantError if it cannot be)."""
        return FmuStepper(self.cfg.fmu, self.cfg.dt, start_values=self.cfg.start_values, instance_name="plant")

    def readings(self, n: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """What tick n's sensor frames carry of the true state (q, q̇), and whether a reading had to be clipped."""
        qn, qdn = self.noise.apply(q, qd)
        qn, qdn = self.stuck(n, qn, qdn)
        return self.codec.clamp_sensors(qn, qdn)

    def stuck(self, n: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """faults.stuck_*: from tick `at` on (for `ticks`, 0: to the end) coordinate i reads the value it had."""
        if self.cfg.stuck_sensor is None:
            return q, qd
        i, at, ticks = self.cfg.stuck_sensor
        if n < at or (ticks > 0 and n >= at + ticks):
            return q, qd
        if self._stuck_value is None:
            self._stuck_value = (float(q[i]), float(qd[i]) if i < len(qd) else 0.0)
        q, qd = q.copy(), qd.copy()
        q[i] = self._stuck_value[0]
        if i < len(qd):
            qd[i] = self._stuck_value[1]
        return q, qd

    def command(self, n: int, fresh: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, int]:
        """(the command held over tick n, the torque applied after saturation, the command's age in ticks), given
        tick n's fresh command (None: there is none)."""
        tau_cmd, age = self.hold.update(n, fresh)
        return tau_cmd, self.saturate(tau_cmd), age

    def timeline(self, n: int, q_meas: np.ndarray, qd_meas: np.ndarray, fresh: np.ndarray | None) -> dict:
        """``bus.timing = "wire"``: tick n on the modelled wire (:class:`bridge.wiretime.WireModel`) from the readings
        its set carried and its fresh command (None: none), the row's timeline columns; when the command lands is
        kept for :meth:`step`. {} on the ideal bus."""
        if self.wire is None:
            return {}
        sensors_at, command_at, self._landed = self.wire.land(n, q_meas, qd_meas, fresh)
        return {"sensors_at": sensors_at, "command_at": command_at}

    def step(self, plant: FmuStepper, n: int, q: np.ndarray, tau: np.ndarray) -> dict:
        """Applies `tau` (the command signals, saturated) at the true configuration `q` and steps the FMU from t_n
        to t_n+1 — on the wire from when tick n's command landed (:meth:`timeline`), the tick before's torque until
        then; its outputs."""
        to_generalised = self.cfg.actuation.to_generalised
        if self._landed <= 0.0:
            plant.set_inputs(tau=to_generalised(q, tau))
            plant.do_step(n)
        else:
            plant.do_step_switched(n, self._landed, {"tau": to_generalised(q, self.applied)},
                                   {"tau": to_generalised(q, tau)})
        self.applied, self._landed = tau, 0.0
        return plant.outputs()


class PlantNode(NodeShell):
    role, peer_name = "plant", "controller"

    def __init__(self, cfg: PlantNodeConfig, codec: Codec, link: Link):
        nq, nv = codec.layout.nq, codec.layout.nv
        columns = {"t": 0, "q": nq, "qd": nv, "q_meas": nq, "qd_meas": nv, "tau_cmd": nv, "tau": nv, "cmd_age": 0,
                   "cmd_tick": 0}
        if cfg.wire is not None:
            columns.update(TIMELINE)
        log = ColumnLog(cfg.ticks, columns, ints=("cmd_age", "cmd_tick"))
        super().__init__(codec, link, log, cfg.out, "plant")
        self.cfg = cfg
        self.counter = codec.protection  # the counter arithmetic of the protection in use
        self.final_qd: np.ndarray | None = None
        self.rig = Rig(cfg, codec)
        self.pending: dict[int, dict[int, Decoded]] = {}  # command counter -> frames by index
        self.newest_cmd = np.zeros(nv)
        self.newest_cmd_tick = -1  # the sensor tick the newest complete command set answers
        self.no_command_tick = -1  # the newest tick the controller said it sends no command for
        self.tick = 0
        self.latency: list[float] = []
        self.lateness: list[float] = []
        self.deadline_misses = 0
        self.sensor_clipped = 0
        self.late_commands = 0
        self.no_command_ticks = 0
        self.sensor_sets_lost = 0
        self.resends = 0
        self._sync_sent: dict[int, float] = {}
        self.loop_wall = 0.0
        self.controller_bus_off_ticks = 0
        self.longest_gap = 0

    # -- frames -----------------------------------------------------------------------------------

    def on_status(self, frame: Decoded) -> None:
        if frame.fault == NodeFault.NO_COMMAND:
            self.no_command_tick = max(self.no_command_tick, frame.tick)

    def handle(self, frame: Decoded) -> None:
        if frame.kind != "command" or frame.repeat:
            return
        group = self.pending.setdefault(frame.counter, {})
        group[frame.index] = frame
        if len(group) == len(self.codec.command_msgs):
            self.complete_command(frame.counter, group)

    def complete_command(self, counter: int, frames: dict[int, Decoded]) -> None:
        """A full command set arrived; it answers the most recent sensor tick with this counter."""
        del self.pending[counter]
        based_on = self.counter.tick_of(counter, self.tick)
        if based_on <= self.newest_cmd_tick:
            self.link.monitor.reject("repeated")  # an older set completing late: never go back in time
            return
        tau = self.codec.command_values(list(frames.values()))
        if not np.isfinite(tau).all():
            self.link.monitor.reject("invalid")
            return
        self.newest_cmd, self.newest_cmd_tick = tau, based_on
        sent = self._sync_sent.pop(based_on, None)
        if sent is not None:
            self.latency.append(time.perf_counter() - sent)
        recent = self.counter.counter_recent
        self.pending = {c: g for c, g in self.pending.items() if recent(c, counter)}  # drop stale halves

    # -- the run ----------------------------------------------------------------------------------

    def publish(self, n: int, q: np.ndarray, qd: np.ndarray) -> tuple[list, bool, tuple[np.ndarray, np.ndarray]]:
        """Sends tick n's frames; returns them (clean, for a resend), whether the modelled bus damaged
        them, and what the controller receives: the quantised readings, decoded from these frames."""
        qn, qdn, clipped = self.rig.readings(n, q, qd)
        self.sensor_clipped += clipped
        frames = [self.codec.sync(n), *self.codec.sensors(n, qn, qdn)]
        self._sync_sent[n] = time.perf_counter()
        if len(self._sync_sent) > 64:
            self._sync_sent.pop(min(self._sync_sent))
        damaged = self.link.send(frames)
        # a resend sends the frames exactly as they first went out (secured: authenticators included)
        decoded = [d for f in frames[1:] if (d := self.codec.decode(f)) is not None]  # (ours: each one decodes)
        return self.link.last_sent, damaged, self.codec.sensor_values(decoded)

    def answer_lockstep(self, n: int, frames: list, damaged: bool) -> np.ndarray | None:
        """Tick n's command (None: the controller sends none, or the bus lost the sensor set)."""
        tau = self._answer_lockstep(n, frames, damaged)
        if tau is None:  # tick n's command slot has passed: the next set continues from it
            counter = self.counter.counter_for(n)
            self.pending.pop(counter, None)
            self.link.monitor.advance([m.frame_id for m in self.codec.command_msgs], counter)
        return tau

    def _answer_lockstep(self, n: int, frames: list, damaged: bool) -> np.ndarray | None:
        if damaged:
            self.sensor_sets_lost += 1
            return None
        off = self.cfg.controller_bus_off
        if off is not None and off[0] <= n < off[1]:
            # the modelled bus lets nothing of the controller through (bus-off), not even its word that it
            # has no command: the plant takes that from the bus model, as it applies the hold policy
            self.controller_bus_off_ticks += 1
            return None
        start = time.perf_counter()
        resend_at, backoff = start + self.cfg.resend_after, self.cfg.resend_after
        while True:
            if self.newest_cmd_tick == n:
                return self.newest_cmd
            if self.no_command_tick == n:
                self.no_command_ticks += 1
                return None
            if self.peer_over():
                raise LivenessError(f"the controller ended ({self.peer_state.name}) before answering tick {n}")
            now = time.perf_counter()
            if now - start > self.cfg.cmd_timeout:
                raise LivenessError(f"no answer to tick {n} from the controller within {self.cfg.cmd_timeout:g} s "
                                    f"({self.resends} resends in the run)")
            if now >= resend_at:
                self.link.send(frames, inject=False, retransmission=True)
                self.resends += 1
                backoff = min(2 * backoff, RESEND_MAX_S)
                resend_at = now + backoff
            self.drain(min(resend_at, start + self.cfg.cmd_timeout) - now)

    def answer_realtime(self, n: int, deadline: float) -> np.ndarray | None:
        """The newest command set if one arrived since the last tick (waiting for tick n's until `deadline`)."""
        before = self.newest_cmd_tick
        late = False
        if self.cfg.rt_wait > 0:
            while self.newest_cmd_tick < n:
                remaining = deadline - time.perf_counter()
                if remaining <= 0 or self.peer_over():
                    late = True
                    break
                self.drain(remaining)
        self.drain()
        # late: not here by the wait limit, nor in what was queued just after it (then it is applied, on time)
        self.late_commands += late and self.newest_cmd_tick < n
        return self.newest_cmd if self.newest_cmd_tick > before else None

    def main(self) -> str:
        """Runs all ticks; returns how it ended: done | plant_error: … | liveness: …"""
        try:
            fmu = self.rig.open_fmu()
        except PlantError as exc:
            self.fault, self.state = NodeFault.PLANT_ERROR, NodeState.FAULT
            return f"plant_error: {exc}"
        with fmu:
            return self._loop(fmu)

    def _loop(self, plant: FmuStepper) -> str:
        cfg = self.cfg
        self.state = NodeState.READY
        self.await_peer(lambda: self.peer_state in (NodeState.READY, NodeState.RUNNING), cfg.startup_timeout,
                        "controller heartbeat")
        self.state = NodeState.RUNNING
        clock = WallClock(cfg.dt) if cfg.mode == "realtime" else None
        out = plant.outputs()
        ending = "done"
        loop_start = time.perf_counter()
        try:
            for n in range(cfg.ticks):
                self.tick = n
                self.link.faults.tick = n  # bus-off spans are in ticks
                if n == cfg.kill_at:
                    os.kill(os.getpid(), signal.SIGKILL)  # a crash: no log, no goodbye
                if clock is not None:
                    late = clock.wait(n)
                    self.lateness.append(late)
                    self.deadline_misses += late > cfg.dt
                q, qd = out["q"], out["qd"]
                if self.link.security is not None:  # tick n's command set verifies with freshness n only
                    self.link.security.verifier.expect(n, lockstep=clock is None)
                frames, damaged, (q_meas, qd_meas) = self.publish(n, q, qd)
                if clock is None:
                    fresh = self.answer_lockstep(n, frames, damaged)
                else:
                    fresh = self.answer_realtime(n, clock.deadline(n) + cfg.rt_wait * cfg.dt)
                tau_cmd, tau, age = self.rig.command(n, fresh)
                self.longest_gap = max(self.longest_gap, age)
                self.fault = NodeFault.WATCHDOG if self.rig.hold.tripped else NodeFault.NONE
                timeline = self.rig.timeline(n, q_meas, qd_meas, fresh)
                self.record(n, t=n * cfg.dt, q=q, qd=qd, q_meas=q_meas, qd_meas=qd_meas, tau_cmd=tau_cmd, tau=tau,
                            cmd_age=age, cmd_tick=self.newest_cmd_tick, **timeline)
                if n % HEARTBEAT_TICKS == 0:
                    self.heartbeat(n)
                t = time.perf_counter()
                out = self.rig.step(plant, n, q, tau)
                self.link.costs.add("fmu", t)
            self.final_qd = out["qd"]
        except PlantError as exc:
            self.fault = NodeFault.PLANT_ERROR
            ending = f"plant_error: {exc}"
        except LivenessError as exc:
            self.fault = NodeFault.INTERNAL
            ending = f"liveness: {exc}"
        self.loop_wall = time.perf_counter() - loop_start
        if ending != "done":
            self.state = NodeState.FAULT
        return ending

    def _wire_figures(self) -> dict:
        if self.rig.wire is None:
            return {}
        rows = self.log.rows
        return {"wire": self.rig.wire.figures(self.log.data["sensors_at"][:rows], self.log.data["command_at"][:rows])}

    def figures(self) -> dict:
        return {
            **super().figures(),
            "loop_wall_s": self.loop_wall,
            "deadline_misses": self.deadline_misses,
            "sensor_clipped_ticks": self.sensor_clipped,
            "watchdog_trips": self.rig.hold.trips,
            "late_commands": self.late_commands,
            "no_command_ticks": self.no_command_ticks,
            "sensor_sets_lost": self.sensor_sets_lost,
            "resends": self.resends,
            "controller_bus_off_ticks": self.controller_bus_off_ticks,
            "longest_command_gap_ticks": self.longest_gap,
            **self._wire_figures(),
            "latency_us": percentiles_us(self.latency),
            "tick_lateness_us": percentiles_us(self.lateness),
            "final_qd": None if self.final_qd is None else self.final_qd.tolist(),
        }


def run_plant_node(cfg: PlantNodeConfig, codec: Codec, link: Link) -> tuple[str, dict]:
    """Runs the node to the end (or until stopped) and writes its logs; returns (ending, figures)."""
    return PlantNode(cfg, codec, link).run()
