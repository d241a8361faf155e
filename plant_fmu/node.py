"""The plant node: the rig process. Steps the FMU, publishes sensor frames, applies commands.

Each tick n, with the true state at t_n = n·dt:

1. sensor readings = state + seeded noise, clamped to what the frames carry; SYNC(n) and the sensor
   frames of tick n go out (their E2E counter is n mod 16);
2. the command: in ``lockstep`` the node waits (up to ``cmd_timeout`` s) for the complete, valid set of
   command frames answering tick n; in ``realtime`` it waits until ``rt_wait``·dt after its deadline
   for that answer and otherwise takes the newest complete valid set (with ``rt_wait = 0``: always the
   newest, computed from an earlier tick: one tick of transport delay);
3. no valid command: the last one is held, and after ``watchdog_ticks`` ticks without one the plant
   applies zero torque with fault WATCHDOG (``cmd_age`` counts the ticks since the last valid command);
   in lockstep, where nothing can go on without the controller, the run then ends; in realtime the rig
   keeps running in that safe state;
4. the command is saturated at ``tau_max`` (what is applied is logged as ``tau``) and the FMU steps
   from t_n to t_n+1.

Invalid frames (E2E: CRC, repeated or wrong-sequence counter) are rejected and counted by reason.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.clock import WallClock
from bridge.codec import Codec, Decoded
from bridge.dbc import STATES
from bridge.impairments import SensorNoise, saturate
from bridge.link import Link, NodeStop, await_peer
from bridge.nodelog import FLUSH_EVERY, ColumnLog, percentiles_us, write_figures
from plant_fmu.stepper import FmuStepper, PlantError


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
    cmd_timeout: float = 0.2  # lockstep: wall seconds to wait for the command of one tick
    startup_timeout: float = 60.0
    status_every: int = 10  # ticks between heartbeats
    kill_at: int = -1  # fault injection: the node crashes (SIGKILL) at this tick
    out: Path | None = None
    figures: dict = field(default_factory=dict)


class PlantNode:
    def __init__(self, cfg: PlantNodeConfig, codec: Codec, link: Link):
        self.cfg, self.codec, self.link = cfg, codec, link
        nq, nv = codec.layout.nq, codec.layout.nv
        self.log = ColumnLog(cfg.ticks, {"t": 0, "q": nq, "qd": nv, "q_meas": nq, "qd_meas": nv, "tau_cmd": nv,
                                         "tau": nv, "cmd_age": 0, "cmd_tick": 0}, ints=("cmd_age", "cmd_tick"))
        self.final_qd: np.ndarray | None = None
        self.noise = SensorNoise(cfg.q_std, cfg.qd_std, cfg.seed)
        self.state, self.fault = "INIT", "NONE"
        self.status_count = 0
        self.controller_state = "INIT"
        self.pending: dict[int, dict[int, Decoded]] = {}  # command counter -> frames by index
        self.last_cmd = np.zeros(nv)
        self.last_cmd_tick = -1
        self.last_cmd_at = -1  # plant tick at which the last valid command arrived
        self.latency: list[float] = []
        self.lateness: list[float] = []
        self.deadline_misses = 0
        self.sensor_clipped = 0
        self.watchdog_trips = 0
        self.late_commands = 0
        self._sync_sent: dict[int, float] = {}
        self.loop_start = time.perf_counter()
        self.loop_wall = 0.0

    # -- frames -----------------------------------------------------------------------------------

    def heartbeat(self, tick: int) -> None:
        self.link.send([self.codec.status("plant", self.state, self.fault, tick, self.status_count)], inject=False)
        self.status_count += 1

    def handle(self, frame: Decoded, tick: int) -> None:
        if frame.kind == "ctrl_status":
            self.controller_state = STATES.get(int(frame.values["State"]), "INIT")
        elif frame.kind == "command":
            group = self.pending.setdefault(frame.counter, {})
            group[frame.index] = frame
            if len(group) == len(self.codec.command_msgs):
                self.complete_command(frame.counter, group, tick)

    def complete_command(self, counter: int, frames: dict[int, Decoded], tick: int) -> None:
        """A full command set arrived; it answers the most recent sensor tick with this counter."""
        del self.pending[counter]
        based_on = tick - ((tick - counter) % 16)
        if based_on <= self.last_cmd_tick:
            self.link.monitor.reject("repeated")  # an older set completing late: never go back in time
            return
        tau = self.codec.command_values(list(frames.values()))
        if not np.all(np.isfinite(tau)):
            self.link.monitor.reject("invalid")
            return
        self.last_cmd, self.last_cmd_tick, self.last_cmd_at = tau, based_on, tick
        sent = self._sync_sent.pop(based_on, None)
        if sent is not None:
            self.latency.append(time.perf_counter() - sent)
        self.pending = {c: g for c, g in self.pending.items() if (counter - c) % 16 < 8}  # drop stale halves

    def drain(self, tick: int, timeout: float = 0.0) -> None:
        frame = self.link.receive(timeout)
        while frame is not None:
            self.handle(frame, tick)
            frame = self.link.receive(0.0)

    # -- the run ----------------------------------------------------------------------------------

    def wait_for_controller(self) -> None:
        self.state = "READY"
        await_peer(lambda: self.controller_state in ("READY", "RUNNING"), lambda: self.heartbeat(0),
                   lambda wait: self.drain(0, timeout=wait), self.cfg.startup_timeout, "controller heartbeat")
        self.state = "RUNNING"

    def publish(self, n: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qn, qdn = self.noise.apply(q, qd)
        qn, qdn, clipped = self.codec.clamp_sensors(qn, qdn)
        self.sensor_clipped += clipped
        frames = [self.codec.sync(n), *self.codec.sensors(n, qn, qdn)]
        self._sync_sent[n] = time.perf_counter()
        if len(self._sync_sent) > 64:
            self._sync_sent.pop(min(self._sync_sent))
        self.link.send(frames)
        # what the controller receives: the quantised readings, decoded from these very frames
        return self.codec.sensor_values([self.codec.decode(f) for f in frames[1:]])

    def command_for(self, n: int, deadline: float) -> tuple[np.ndarray, int]:
        """The command to apply over tick n and its age (ticks since the last valid command arrived).

        Waits for the answer to tick n until `deadline` (perf_counter seconds)."""
        if self.cfg.mode == "lockstep" or self.cfg.rt_wait > 0:
            while self.last_cmd_tick < n:
                remaining = deadline - time.perf_counter()
                if remaining <= 0 or self.controller_state in ("STOPPED", "FAULT", "DONE"):
                    if self.cfg.mode == "lockstep":
                        self.link.monitor.reject("timeout")
                    else:
                        self.late_commands += 1
                    break
                self.drain(n, timeout=remaining)
        self.drain(n)
        age = n - self.last_cmd_at if self.last_cmd_at >= 0 else n + 1
        if self.last_cmd_tick == n:
            age = 0
        if age >= self.cfg.watchdog_ticks:
            if self.fault != "WATCHDOG":
                self.watchdog_trips += 1
            self.fault = "WATCHDOG"
            return np.zeros_like(self.last_cmd), age
        return self.last_cmd, age

    def run(self, plant: FmuStepper) -> str:
        """Runs all ticks; returns how it ended: done | watchdog | plant_error: … | stopped."""
        cfg = self.cfg
        self.wait_for_controller()
        clock = WallClock(cfg.dt) if cfg.mode == "realtime" else None
        out = plant.outputs()
        ending = "done"
        self.loop_start = time.perf_counter()
        try:
            for n in range(cfg.ticks):
                if n == cfg.kill_at:
                    os.kill(os.getpid(), signal.SIGKILL)  # a crash: no log, no goodbye
                if clock is not None:
                    late = clock.wait(n)
                    self.lateness.append(late)
                    self.deadline_misses += late > cfg.dt
                q, qd = out["q"], out["qd"]
                q_meas, qd_meas = self.publish(n, q, qd)
                if clock is None:
                    wait_until = time.perf_counter() + cfg.cmd_timeout
                else:
                    wait_until = clock.deadline(n) + cfg.rt_wait * cfg.dt
                tau_cmd, age = self.command_for(n, wait_until)
                tau = saturate(tau_cmd, cfg.tau_max)
                self.record(n, q, qd, q_meas, qd_meas, tau_cmd, tau, age)
                if n % cfg.status_every == 0:
                    self.heartbeat(n)
                plant.set_inputs(tau=tau)
                plant.do_step(n)
                out = plant.outputs()
                if self.fault == "WATCHDOG" and cfg.mode == "lockstep":
                    # no controller to step with: the safe state is applied for this tick and the run ends
                    ending = f"watchdog: no valid command for {age} ticks at tick {n}; zero torque applied"
                    break
            else:
                self.final_qd = out["qd"]
        except PlantError as exc:
            self.fault = "PLANT_ERROR"
            ending = f"plant_error: {exc}"
        self.loop_wall = time.perf_counter() - self.loop_start
        self.state = "FAULT" if self.fault != "NONE" else "DONE"
        for _ in range(3):  # the end of the run, said more than once: frames can be lost
            self.heartbeat(self.rows)
            time.sleep(0.002)
        return ending

    @property
    def rows(self) -> int:
        return self.log.rows

    def record(self, n, q, qd, q_meas, qd_meas, tau_cmd, tau, age) -> None:
        self.log.record(n, t=n * self.cfg.dt, q=q, qd=qd, q_meas=q_meas, qd_meas=qd_meas, tau_cmd=tau_cmd, tau=tau,
                        cmd_age=age, cmd_tick=self.last_cmd_tick)
        if n % FLUSH_EVERY == FLUSH_EVERY - 1:
            self.log.flush()

    def figures(self) -> dict:
        return {
            **self.link.figures(),
            "rows": self.rows,
            "loop_wall_s": self.loop_wall,
            "deadline_misses": self.deadline_misses,
            "sensor_clipped_ticks": self.sensor_clipped,
            "watchdog_trips": self.watchdog_trips,
            "late_commands": self.late_commands,
            "latency_us": percentiles_us(self.latency),
            "tick_lateness_us": percentiles_us(self.lateness),
            "final_qd": None if self.final_qd is None else self.final_qd.tolist(),
        }



def run_plant_node(cfg: PlantNodeConfig, codec: Codec, link: Link) -> tuple[str, dict]:
    """Runs the node to the end (or until stopped) and writes its log; returns (ending, figures)."""
    node = PlantNode(cfg, codec, link)
    if cfg.out is not None:
        cfg.out.mkdir(parents=True, exist_ok=True)
        node.log.stream(cfg.out / "plant_ticks.csv")
    ending = "stopped"
    try:
        with FmuStepper(cfg.fmu, cfg.dt, start_values=cfg.start_values, instance_name="plant") as plant:
            ending = node.run(plant)
    except (NodeStop, KeyboardInterrupt):
        ending = f"stopped at tick {node.rows}"
        node.state = "STOPPED"
        with contextlib.suppress(Exception):  # the bus may be gone already: the log matters more
            node.heartbeat(node.rows)
    except TimeoutError as exc:
        ending = f"startup: {exc}"
    node.log.close()
    figures = {**node.figures(), "ending": ending}
    if cfg.out is not None:
        write_figures(cfg.out / "plant.json", figures)
    return ending, figures
