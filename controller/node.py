"""The controller node: the separate process that runs the law at a fixed 10 ms tick.

``lockstep``: tick n starts when SYNC(n) and the complete, valid set of sensor frames of tick n have
arrived (matched by their E2E counter, n mod 16, so reordering does no harm); the law runs with
t = n·dt and the command frames go back tagged with n.

``realtime``: the node runs on its own wall clock with absolute deadlines, ``rt_phase``·dt after the
plant's ticks (aligned on the first SYNC it sees); at each deadline it takes the newest complete
sensor set, runs the law and sends the command. It counts deadline misses, measures its wake-up
jitter and the age of the sample it used, and skips (without commanding) a tick with no new set.

Either way it stops commanding when the sensors go stale (nothing for ``stale_timeout`` s) or the
plant reports it is done or faulted.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.clock import WallClock
from bridge.codec import Codec, Decoded
from bridge.dbc import STATES
from bridge.link import Link, NodeStop, await_peer
from bridge.nodelog import FLUSH_EVERY, ColumnLog, percentiles_us, write_figures
from controller.law import ControlLaw
from controller.trajectory import Trajectory


@dataclass
class ControllerNodeConfig:
    dt: float
    ticks: int
    mode: str = "lockstep"
    rt_phase: float = 0.25  # realtime: the ticks' offset after the plant's, as a fraction of dt
    stale_timeout: float = 1.0
    startup_timeout: float = 60.0
    kill_at: int = -1  # fault injection: the node crashes (SIGKILL) on the sensor set of this tick
    out: Path | None = None


@dataclass
class SensorSet:
    tick: int = -1
    frames: dict | None = None
    arrived: float = 0.0  # when its SYNC was received (epoch seconds, the frame's timestamp)

    def complete(self, n_frames: int) -> bool:
        return self.tick >= 0 and self.frames is not None and len(self.frames) == n_frames


class ControllerNode:
    def __init__(self, cfg: ControllerNodeConfig, codec: Codec, link: Link, law: ControlLaw,
                 trajectory: Trajectory):
        self.cfg, self.codec, self.link, self.law, self.trajectory = cfg, codec, link, law, trajectory
        nv, ntask = codec.layout.nv, law.model.ntask
        self.log = ColumnLog(cfg.ticks, {"tick": 0, "tau_cmd": nv, "k": ntask, "e_meas": ntask}, ints=("tick",))
        self.sets: dict[int, SensorSet] = {}  # by counter
        self.newest: SensorSet | None = None
        self.plant_state = "INIT"
        self.state, self.fault = "READY", "NONE"
        self.status_count = 0
        self.memory = law.initial_memory()
        self.last_tick = -1
        self.cmd_clipped = 0
        self.nonfinite = 0
        self.lateness: list[float] = []
        self.sample_age: list[float] = []
        self.compute: list[float] = []
        self.deadline_misses = 0
        self.skipped = 0

    def heartbeat(self, tick: int) -> None:
        self.link.send([self.codec.status("ctrl", self.state, self.fault, tick, self.status_count)], inject=False)
        self.status_count += 1

    def handle(self, frame: Decoded) -> None:
        if frame.kind == "plant_status":
            self.plant_state = STATES.get(int(frame.values["State"]), "INIT")
            return
        s = self.sets.setdefault(frame.counter, SensorSet())
        if frame.kind == "sync":
            tick = int(frame.values["Tick"])
            if s.tick != tick:  # a new tick with this counter: forget the old one's frames
                s.tick, s.frames = tick, {}
            s.arrived = frame.timestamp
        elif frame.kind == "sensor":
            if s.frames is None:
                s.frames = {}
            s.frames[frame.index] = frame
        if s.complete(len(self.codec.sensor_msgs)) and (self.newest is None or s.tick > self.newest.tick):
            self.newest = SensorSet(s.tick, dict(s.frames), s.arrived)
            s.tick, s.frames = -1, None

    def drain(self, timeout: float) -> bool:
        """Handles every frame that arrives within `timeout`; True if anything came."""
        frame = self.link.receive(timeout)
        got = frame is not None
        while frame is not None:
            self.handle(frame)
            frame = self.link.receive(0.0)
        return got

    def step(self, sensors: SensorSet) -> None:
        """Runs the law on one sensor set and sends the command."""
        t0 = time.perf_counter()
        n = sensors.tick
        if n == self.cfg.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)  # a crash: no log, no goodbye
        q, qd = self.codec.sensor_values(list(sensors.frames.values()))
        ref = self.trajectory.sample(n * self.cfg.dt)
        out, self.memory = self.law.compute(n * self.cfg.dt, q, qd, ref, self.memory)
        if not np.all(np.isfinite(out.tau)):
            self.nonfinite += 1  # dropped on the real-time path: the plant holds, then its watchdog acts
            self.last_tick = n
            return
        tau, clipped = self.codec.clamp_commands(out.tau)
        self.cmd_clipped += clipped
        self.link.send(self.codec.commands(n, tau))
        self.compute.append(time.perf_counter() - t0)
        self.sample_age.append(time.time() - sensors.arrived)
        r = self.log.rows
        if r < self.cfg.ticks:
            self.log.record(r, tick=n, tau_cmd=tau, k=out.k, e_meas=out.e)
            if r % FLUSH_EVERY == FLUSH_EVERY - 1:
                self.log.flush()
        self.last_tick = n

    def plant_finished(self) -> str | None:
        """How the run ends if the plant has said it is over: "done" for a normal end."""
        if self.plant_state == "DONE":
            return "done"
        if self.plant_state in ("FAULT", "STOPPED"):
            return f"plant {self.plant_state.lower()} after tick {self.last_tick}"
        return None

    def wait_first_sync(self) -> None:
        await_peer(lambda: self.newest is not None, lambda: self.heartbeat(0), self.drain,
                   self.cfg.startup_timeout, "sensor frames")
        self.state = "RUNNING"
        self.heartbeat(0)

    def run_lockstep(self) -> str:
        while True:
            if self.newest is not None and self.newest.tick > self.last_tick:
                sensors, self.newest = self.newest, None
                self.step(sensors)
                if sensors.tick % 10 == 0:
                    self.heartbeat(sensors.tick)
                if sensors.tick >= self.cfg.ticks - 1:
                    return "done"
            ending = self.plant_finished()
            if ending:
                return ending
            if not self.drain(self.cfg.stale_timeout) and self.newest is None:
                self.fault = "SENSORS_STALE"
                return f"sensors stale: nothing for {self.cfg.stale_timeout:g} s after tick {self.last_tick}"

    def run_realtime(self) -> str:
        first = self.newest
        arrived = first.arrived - (time.time() - time.perf_counter())  # on the perf_counter clock
        clock = WallClock(self.cfg.dt, start=arrived + (self.cfg.rt_phase - first.tick) * self.cfg.dt)
        k = first.tick
        while True:
            late = clock.wait(k)
            self.lateness.append(late)
            if late > self.cfg.dt:  # a whole period late: skip the missed deadlines
                missed = int(late // self.cfg.dt)
                self.deadline_misses += missed
                k += missed
            self.drain(0.0)
            if self.newest is not None and self.newest.tick > self.last_tick:
                sensors, self.newest = self.newest, None
                self.step(sensors)
                if sensors.tick >= self.cfg.ticks - 1:
                    return "done"
            elif self.plant_finished():
                return self.plant_finished()
            else:
                self.skipped += 1
                if time.perf_counter() - self.link.last_rx_time > self.cfg.stale_timeout:
                    self.fault = "SENSORS_STALE"
                    return f"sensors stale: nothing for {self.cfg.stale_timeout:g} s after tick {self.last_tick}"
            if k % 10 == 0:
                self.heartbeat(self.last_tick)
            k += 1

    def figures(self) -> dict:
        return {
            **self.link.figures(),
            "rows": self.log.rows,
            "deadline_misses": self.deadline_misses,
            "skipped_ticks": self.skipped,
            "cmd_clipped_ticks": self.cmd_clipped,
            "nonfinite_commands": self.nonfinite,
            "wake_lateness_us": percentiles_us(self.lateness),
            "sample_age_us": percentiles_us(self.sample_age),
            "compute_us": percentiles_us(self.compute),
        }


def run_controller_node(cfg: ControllerNodeConfig, codec: Codec, link: Link, law: ControlLaw,
                        trajectory: Trajectory) -> tuple[str, dict]:
    """Runs the node until the plant is done (or the sensors go stale, or it is stopped); writes its log."""
    node = ControllerNode(cfg, codec, link, law, trajectory)
    if cfg.out is not None:
        cfg.out.mkdir(parents=True, exist_ok=True)
        node.log.stream(cfg.out / "controller_ticks.csv")
    try:
        node.wait_first_sync()
        ending = node.run_lockstep() if cfg.mode == "lockstep" else node.run_realtime()
        node.state = "FAULT" if node.fault != "NONE" else "DONE"
    except (NodeStop, KeyboardInterrupt):
        ending = f"stopped after tick {node.last_tick}"
        node.state = "STOPPED"
    except TimeoutError as exc:
        ending = f"startup: {exc}"
        node.state = "FAULT"
    with contextlib.suppress(Exception):  # the bus may be gone: the log matters more
        node.heartbeat(node.last_tick)
    node.log.close()
    figures = {**node.figures(), "ending": ending}
    if cfg.out is not None:
        write_figures(cfg.out / "controller.json", figures)
    return ending, figures
