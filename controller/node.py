"""The controller node: the separate process that runs the law at a fixed 10 ms tick.

``lockstep``: tick n starts when SYNC(n) and the complete, valid set of sensor frames of tick n have
arrived (matched by their protection's counter, tick n's, so reordering does no harm); the law runs with
t = n·dt and the command frames go back tagged with n. When there is no command for tick n (the law
gave a non-finite one, dropped here as on any real-time path, or the modelled bus lost one of its
frames, ``faults.command_*``), the node says so in a heartbeat (fault NO_COMMAND, tick n) so that the
plant applies its hold policy instead of waiting. A repeated SYNC(n) is the plant asking again (its
answer was lost below the codec): the node sends the same answer again, unchanged. In lockstep the
node waits for the plant as long as ``timing.cmd_timeout`` allows: a slow plant costs time.

``realtime``: the node runs on its own wall clock with absolute deadlines, ``rt_phase``·dt after the
plant's ticks (aligned on the first SYNC it sees); at each deadline it takes the newest complete
sensor set, runs the law and sends the command. It counts deadline misses, measures its wake-up
jitter and the age of the sample it used, skips (without commanding) a tick with no new set, and stops
when the sensors go stale (no new set for ``stale_timeout`` s).

Either way it ends when the plant reports it is done or faulted (believed at once where the plant's heartbeats
are authenticated; where a third party could have sent them — ``security.scope = "commands"``, ``security.auth =
"none"`` — a "done" once this node has answered the run's last tick, any ending once the plant has then been
silent for a while: :meth:`~bridge.node.NodeShell.peer_over`), or by itself once it has answered the last tick
and the plant asks nothing more. A SYNC for a tick the run does not have is refused (counted in
``malformed_rx``): a third party's frames never keep it going past the run.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.actuation import IDENTITY, Actuation
from bridge.clock import WallClock
from bridge.codec import Codec, Decoded
from bridge.dbc import Q_SCALE, NodeFault, NodeState
from bridge.link import Link
from bridge.node import HEARTBEAT_TICKS, NodeShell
from bridge.nodelog import ColumnLog, percentiles_us
from controller.law import ControlLaw, LawOutput
from controller.trajectory import Trajectory

AFTER_LAST_S = 2.0  # lockstep: after answering the last tick, wait this long for the plant to ask again
STUCK_TICKS = 3  # a reading (q_i, q̇_i) bit-identical over this many sets while q̇_i says it moves: stuck


@dataclass
class ControllerNodeConfig:
    dt: float
    ticks: int
    mode: str = "lockstep"
    rt_phase: float = 0.25  # realtime: the ticks' offset after the plant's, as a fraction of dt
    stale_timeout: float = 1.0  # realtime: wall seconds without sensor frames before the node stops
    cmd_timeout: float = 20.0  # lockstep: wall seconds without any frame of the plant before the node stops
    startup_timeout: float = 60.0
    kill_at: int = -1  # fault injection: the node crashes (SIGKILL) on the first sensor set of this tick or later
    # (in realtime a stalled controller may skip the very tick)
    bus_off: tuple[int, int] | None = None  # fault: ticks [a, b) in which this node is off the bus
    out: Path | None = None
    actuation: Actuation = IDENTITY  # the law's generalised forces → the command signals (bridge.actuation)


@dataclass
class SensorSet:
    tick: int = -1
    frames: dict = field(default_factory=dict)  # index -> its frame
    arrived: float = 0.0  # when its SYNC was received (epoch seconds, the frame's timestamp)
    seqs: dict = field(default_factory=dict)  # index -> arrival number of its frame

    def complete(self, n_frames: int) -> bool:
        return self.tick >= 0 and len(self.frames) == n_frames


@dataclass
class Command:
    """What the controller makes of one sensor set (:class:`LawStep`): the law's output (``out``: its τ, k, e), and
    the command it sends — ``tau``, limited to the command frames' range (``clipped``: it had to be), or None: none
    is sent (``stuck``: the reading is frozen; else the command was not finite, dropped on the real-time path)."""

    out: LawOutput
    tau: np.ndarray | None
    clipped: bool = False
    stuck: bool = False


# A free or ball joint's rotation rate against its quaternion: over the STUCK_TICKS − 1 intervals a turn of |ω| dt
# per tick changes the largest quaternion component by at least (STUCK_TICKS − 1)·|ω| dt / 4; it is checked only
# where that is several units of the readings' resolution (|ω| dt above ROTATION_MOVES units), so that a slow turn
# read through the quantised quaternion is never taken for a frozen one.
ROTATION_MOVES = 8.0


def coordinates_of_dofs(m) -> list[tuple[np.ndarray, float]]:
    """Per velocity coordinate of a MuJoCo model: its own position coordinates (a hinge's or a slide's; a free
    joint's translation; a free or ball joint's rotation: its whole quaternion) and how many units of the
    position's resolution |q̇|·dt must exceed before a reading that does not change is taken for a frozen one."""
    out: list[tuple[np.ndarray, float]] = [(np.zeros(0, dtype=int), np.inf)] * m.nv
    for j in range(m.njnt):
        kind, qa, da = int(m.jnt_type[j]), int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        if kind == 0:  # mjJNT_FREE: x y z then the quaternion; dofs v_xyz then ω
            for i in range(3):
                out[da + i] = (np.array([qa + i]), 2.0)
                out[da + 3 + i] = (np.arange(qa + 3, qa + 7), ROTATION_MOVES)
        elif kind == 1:  # mjJNT_BALL: the quaternion; dofs ω
            for i in range(3):
                out[da + i] = (np.arange(qa, qa + 4), ROTATION_MOVES)
        elif kind in (2, 3):  # mjJNT_SLIDE, mjJNT_HINGE
            out[da] = (np.array([qa]), 2.0)
    return out


class LawStep:
    """The controller's computation of one tick's command from one sensor set, without the bus: the reference at
    t_n = n·dt, the law with its memory (the memory of the set before), the actuation map, the frozen-sensor
    check, non-finite commands dropped, the command limited to the frames' range. The controller node runs every
    set through it, and so does an open-loop replay of a recorded run (:mod:`mtjsim.engine.replay`), so that the
    same sets give the same commands, bit for bit."""

    def __init__(self, codec: Codec, law: ControlLaw, trajectory: Trajectory, dt: float,
                 actuation: Actuation = IDENTITY):
        self.codec, self.law, self.trajectory, self.dt, self.actuation = codec, law, trajectory, dt, actuation
        self.memory = law.initial_memory()
        self._last_reading: tuple[np.ndarray, np.ndarray] | None = None
        self._same = np.zeros(0, dtype=int)  # per velocity coordinate: consecutive sets with an identical reading
        self.stuck_detected_at: int | None = None
        mj = getattr(getattr(law, "model", None), "model", None)
        self._coords = coordinates_of_dofs(mj) if mj is not None else None

    def __call__(self, n: int, q: np.ndarray, qd: np.ndarray) -> Command:
        """The command for sensor set n (the readings q, q̇ as decoded from its frames)."""
        ref = self.trajectory.sample(n * self.dt)
        out, self.memory = self.law.compute(n * self.dt, q, qd, ref, self.memory)
        command = self.actuation.to_actuators(q, out.tau)
        if self.sensor_stuck(n, q, qd):
            return Command(out, None, stuck=True)
        if not np.isfinite(command).all():
            return Command(out, None)
        tau, clipped = self.codec.clamp_commands(command)
        return Command(out, tau, clipped)

    def sensor_stuck(self, n: int, q: np.ndarray, qd: np.ndarray) -> bool:
        """A coordinate whose reading (q̇_i and its own position coordinates, to the last bit) has not changed for
        STUCK_TICKS sets while its velocity reading says it moves (|q̇_i|·dt above two steps of the position's
        resolution; a rotation's quaternion: :data:`ROTATION_MOVES`): the two disagree, a frozen sensor. An arm
        at rest reads constant legitimately and is never flagged (so the check cannot latch: withholding commands
        stops the arm, not the inconsistency); a reading frozen at q̇_i = 0 cannot be told from rest, and is not
        flagged either. Without the law's model to pair them (nq ≠ nv and no model), a velocity coordinate is
        checked against the whole position reading: a whole frozen frame is still caught."""
        last, self._last_reading = self._last_reading, (q.copy(), qd.copy())
        nv = len(qd)
        coords = self._coords if self._coords is not None and len(self._coords) == nv else \
            [(np.array([i]), 2.0) for i in range(nv)] if len(q) == nv else [(np.arange(len(q)), 2.0)] * nv
        if last is None:
            self._same = np.zeros(nv, dtype=int)
            return False
        same = [len(p) > 0 and bool(np.array_equal(q[p], last[0][p])) and qd[i] == last[1][i]
                for i, (p, _) in enumerate(coords)]
        self._same = np.where(same, self._same + 1, 0)
        stuck = any(self._same[i] >= STUCK_TICKS - 1 and abs(qd[i]) * self.dt > units * Q_SCALE
                    for i, (_, units) in enumerate(coords))
        if stuck and self.stuck_detected_at is None:
            self.stuck_detected_at = n
        return stuck


class ControllerNode(NodeShell):
    role, peer_name = "ctrl", "plant"

    def __init__(self, cfg: ControllerNodeConfig, codec: Codec, link: Link, law: ControlLaw,
                 trajectory: Trajectory):
        nv, ntask = codec.layout.nv, law.model.ntask
        log = ColumnLog(cfg.ticks, {"tick": 0, "tau_cmd": nv, "k": ntask, "e_meas": ntask}, ints=("tick",))
        super().__init__(codec, link, log, cfg.out, "controller")
        self.cfg, self.law, self.trajectory = cfg, law, trajectory
        self.sets: dict[int, SensorSet] = {}  # by counter
        self.newest: SensorSet | None = None
        self.state = NodeState.READY
        self.law_step = LawStep(codec, law, trajectory, cfg.dt, cfg.actuation)
        self.last_tick = -1
        self.answer: list | None = None  # the clean command frames of last_tick (None: no command)
        self.asked_again = False
        self.seq = 0  # frames handled so far
        self.completed_seq = 0  # the frame that completed the newest set
        self.answers_resent = 0
        self.cmd_clipped = 0
        self.nonfinite = 0
        self.nonfinite_first: int | None = None  # the tick of the first non-finite command
        self.nonfinite_since: int | None = None  # the first tick of the streak of them that goes on now (None: none)
        self.no_command_ticks = 0
        self.lateness: list[float] = []
        self.sample_age: list[float] = []
        self.compute: list[float] = []
        self.deadline_misses = 0
        self.skipped = 0
        self.stuck_ticks = 0
        self.bus_off_ticks = 0
        self.active_at = time.perf_counter()  # the last set run or answer resent: the plant's last sign of going on

    def handle(self, frame: Decoded) -> None:
        """Collects SYNC and sensor frames into sets by counter. A repeated SYNC of the tick last answered
        is the plant asking again; other repeats are the same data again, kept where a frame is missing."""
        if frame.repeat and frame.kind == "sync" and frame.tick <= self.last_tick:
            self.asked_again = self.asked_again or frame.tick == self.last_tick
            return
        if frame.kind == "sync" and not 0 <= frame.tick < self.cfg.ticks:
            self.link.malformed["tick_beyond_run"] += 1  # never the plant's: its ticks are the run's
            return
        self.seq += 1
        s = self.sets.setdefault(frame.counter, SensorSet())
        if frame.kind == "sync":
            tick = frame.tick
            if s.tick != tick:  # a new tick with this counter: keep only frames that came after the last set
                s.tick = tick
                s.frames = {i: f for i, f in s.frames.items() if s.seqs.get(i, 0) > self.completed_seq}
            s.arrived = frame.timestamp
        elif frame.kind == "sensor":
            s.frames[frame.index] = frame
            s.seqs[frame.index] = self.seq
        if s.complete(len(self.codec.sensor_msgs)) and (self.newest is None or s.tick > self.newest.tick):
            self.newest = SensorSet(s.tick, dict(s.frames), s.arrived)
            self.completed_seq = self.seq
            s.tick, s.frames, s.seqs = -1, {}, {}

    def off_bus(self, n: int) -> bool:
        """faults.bus_off_*: a bus-off node neither sends nor receives; the sets of those ticks never reach
        it (decided by the set's tick, so that it does not depend on how fast the plant goes meanwhile)."""
        off = self.cfg.bus_off
        if off is None or not off[0] <= n < off[1]:
            return False
        self.link.faults.tick = n
        self.last_tick = n
        self.bus_off_ticks += 1
        return True

    def step(self, sensors: SensorSet) -> None:
        """Runs the law on one sensor set and sends the command (or says there is none)."""
        t0 = self.active_at = time.perf_counter()
        n = sensors.tick
        if self.off_bus(n):
            return
        if 0 <= self.cfg.kill_at <= n:
            os.kill(os.getpid(), signal.SIGKILL)  # a crash: no log, no goodbye
        self.link.faults.tick = n  # bus-off spans are in ticks
        q, qd = self.codec.sensor_values(list(sensors.frames.values()))
        t = time.perf_counter()
        c = self.law_step(n, q, qd)
        self.link.costs.add("law", t)
        self.last_tick = n
        if c.stuck:
            self.stuck_ticks += 1  # no command from a frozen reading: the plant holds, then its watchdog acts
            self.fault = NodeFault.SENSOR_STUCK
            self.answer = None
            self.say_no_command(n)
            return
        if self.fault == NodeFault.SENSOR_STUCK:
            self.fault = NodeFault.NONE  # the reading moves again: commands resume
        if c.tau is None:
            self.nonfinite += 1  # dropped on the real-time path: the plant holds, then its watchdog acts
            self.nonfinite_first = n if self.nonfinite_first is None else self.nonfinite_first
            self.nonfinite_since = n if self.nonfinite_since is None else self.nonfinite_since
            self.answer = None
            self.say_no_command(n)
            return
        self.nonfinite_since = None
        self.cmd_clipped += c.clipped
        frames = self.codec.commands(n, c.tau)
        damaged = self.link.send(frames, tick=n)  # tick n's set: its freshness is n
        self.answer = self.link.last_sent  # as secured: answered again byte for byte
        if damaged and self.cfg.mode == "lockstep":
            self.answer = None  # the modelled bus lost this tick's command: there is none for tick n
            self.say_no_command(n)
        self.compute.append(time.perf_counter() - t0)
        self.sample_age.append(time.time() - sensors.arrived)
        r = self.log.rows
        if r < self.cfg.ticks:
            self.record(r, tick=n, tau_cmd=c.tau, k=c.out.k, e_meas=c.out.e)

    @property
    def stuck_detected_at(self) -> int | None:
        return self.law_step.stuck_detected_at

    def say_no_command(self, n: int) -> None:
        if self.cfg.mode == "lockstep":
            self.no_command_ticks += 1
            self.heartbeat(n, fault=NodeFault.NO_COMMAND)

    def answer_again(self) -> None:
        """The plant sent SYNC(last_tick) again: its answer was lost below the codec."""
        self.asked_again = False
        self.active_at = time.perf_counter()
        self.answers_resent += 1
        if self.answer is None:
            self.heartbeat(self.last_tick, fault=NodeFault.NO_COMMAND)
        else:
            self.link.send(self.answer, inject=False, retransmission=True)

    def plant_finished(self, sets_stopped: bool = False) -> str | None:
        """How the run ends if the plant has said it is over: "done" for a normal end. Where the plant's heartbeats
        are not authenticated, what they say is believed as far as the plant's behaviour bears it out: a "done"
        once this node has answered the run's last tick, any ending once the plant has been silent since
        (peer_over) or its sets have stopped coming (`sets_stopped`: none for the stale time)."""
        state = self.peer_state
        if not state.over:
            return None
        believed = self.peer_trusted or sets_stopped or self.peer_over()
        if state == NodeState.DONE and (believed or self.last_tick >= self.cfg.ticks - 1):
            return "done"
        if believed:
            return f"plant {state.name.lower()} after tick {self.last_tick}"
        return None

    @property
    def progress_tick(self) -> int:
        return self.last_tick

    def main(self) -> str:
        self.await_peer(lambda: self.newest is not None, self.cfg.startup_timeout, "sensor frames")
        self.state = NodeState.RUNNING
        self.heartbeat(0)
        return self.run_lockstep() if self.cfg.mode == "lockstep" else self.run_realtime()

    def run_lockstep(self) -> str:
        self.active_at = time.perf_counter()
        while True:
            if self.newest is not None and self.newest.tick <= self.last_tick:
                self.newest = None  # an older set completing late: nothing to run
            if self.newest is not None:
                sensors, self.newest = self.newest, None
                self.step(sensors)
                if sensors.tick % HEARTBEAT_TICKS == 0 and not self.link.faults.silenced():
                    self.heartbeat(sensors.tick)
            elif self.asked_again:
                self.answer_again()
            ending = self.plant_finished()
            if ending:
                return ending
            # the plant goes on only through sets to run and answers to send again: frames besides them (anyone's)
            # never keep this node waiting
            answered_all = self.last_tick >= self.cfg.ticks - 1
            limit = AFTER_LAST_S if answered_all else self.cfg.cmd_timeout
            idle = time.perf_counter() - self.active_at
            if idle >= limit and self.newest is None and not self.asked_again:
                if answered_all:  # the plant's end was lost, and it has not asked again: it has them all
                    return "done"
                if ending := self.plant_finished(sets_stopped=True):
                    return ending
                self.fault = NodeFault.SENSORS_STALE
                return f"sensors stale: nothing for {self.cfg.cmd_timeout:g} s after tick {self.last_tick}"
            self.drain(max(min(limit - idle, self.claim_wait()), 0.0))

    def run_realtime(self) -> str:
        first = self.newest
        assert first is not None  # main waited for it
        arrived = first.arrived - (time.time() - time.perf_counter())  # on the perf_counter clock
        clock = WallClock(self.cfg.dt, start=arrived + (self.cfg.rt_phase - first.tick) * self.cfg.dt)
        k = first.tick
        self.active_at = time.perf_counter()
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
            elif ending := self.plant_finished():
                return ending
            else:
                self.skipped += 1
                # stale: no new set for stale_timeout (frames besides sets, anyone's, never keep it going)
                if time.perf_counter() - self.active_at > self.cfg.stale_timeout:
                    if self.last_tick >= self.cfg.ticks - 1:
                        return "done"  # it answered the last tick; the plant's end was lost
                    if ending := self.plant_finished(sets_stopped=True):
                        return ending  # the plant said it ended, and its sets stopped
                    self.fault = NodeFault.SENSORS_STALE
                    return f"sensors stale: nothing for {self.cfg.stale_timeout:g} s after tick {self.last_tick}"
            if k % HEARTBEAT_TICKS == 0:
                self.heartbeat(self.last_tick)
            k += 1

    def figures(self) -> dict:
        return {
            **super().figures(),
            "deadline_misses": self.deadline_misses,
            "skipped_ticks": self.skipped,
            "cmd_clipped_ticks": self.cmd_clipped,
            "nonfinite_commands": self.nonfinite, "nonfinite_first_tick": self.nonfinite_first,
            "nonfinite_since_tick": self.nonfinite_since,
            "no_command_ticks": self.no_command_ticks,
            "answers_resent": self.answers_resent,
            "stuck_sensor_ticks": self.stuck_ticks,
            "bus_off_sets_ignored": self.bus_off_ticks,
            "stuck_sensor_detected_at": self.stuck_detected_at,
            "wake_lateness_us": percentiles_us(self.lateness),
            "sample_age_us": percentiles_us(self.sample_age),
            "compute_us": percentiles_us(self.compute),
        }


def run_controller_node(cfg: ControllerNodeConfig, codec: Codec, link: Link, law: ControlLaw,
                        trajectory: Trajectory) -> tuple[str, dict]:
    """Runs the node until the plant is done (or the sensors go stale, or it is stopped); writes its logs."""
    return ControllerNode(cfg, codec, link, law, trajectory).run()
