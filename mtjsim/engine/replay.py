"""Open-loop replay of a recorded run: ``mtjsim replay LOG --role controller|plant`` (docs/replay.md).

A run's record is read back (:func:`read_record`): its CAN log (``bus.blf``, ``bus.asc``, any format python-can
reads), every frame checked as the nodes check them — each side's frames through a :class:`bridge.link.Link` of
the other side, on a bus that hands it the log's frames in order (length, E2E CRC, authentication under the run's
key, counter supervision; the plant's verifier told each tick as the plant tells it) — or, for an in-process run,
which has no bus, its ``ticks.csv`` (the readings the controller received, ``q_meas``/``qd_meas``, and the commands
that reached the plant, ``tau_cmd`` where ``cmd_age`` is 0). Either way it gives each tick's sensor readings and
command (or none), in the DBC's units. A log that is not a complete run of the scenario is bad input
(:class:`ReplayLogError`, exit 2) naming the file, the tick and the frame ID: a frame on an ID the scenario's DBC
does not have, or of another length or format; a frame refused by E2E or by authentication (another key); a tick
whose sensor set or answer is missing (a truncated log).

Then one side is run again from the other side's recorded frames (:func:`replay`):

- ``controller``: each tick's recorded sensor set goes to a fresh controller (the scenario's law, gains and
  reference, or those of ``--set``) through :class:`controller.node.LawStep`, the computation the controller node
  runs on every set; its commands are encoded into frames by the codec, signed where the run was authenticated
  (under the run's key, with the tick's freshness), decoded again, and compared with the recorded commands;
- ``plant``: the recorded commands drive a fresh plant, the FMU stepped by :class:`plant_fmu.node.Rig` as the
  plant node steps it (seeded noise, hold policy, saturation, actuation), and its sensor frames are compared.

The comparison is signal by signal in the DBC's units (:class:`Comparison`): a signal diverges where
``|replayed − recorded| > tolerance`` (default: its resolution, the DBC's scale). Where the run's frames are in a
log, the replayed frames are also compared byte for byte with the recorded ones (``frames_identical``): an
unchanged side gives the same bytes, E2E and MAC included.

Only a lockstep run without injected frame faults can be replayed open loop (in realtime, which sets the
controller answered and which command the plant applied at each tick depend on arrival times; an injected fault
changes frames on the way): anything else is bad input, as is an in-process run whose law is evaluated other than
once a tick on the last tick's memory, one with a modelled transport delay, or one over an ideal channel.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import can
import numpy as np

from bridge import secoc
from bridge.codec import Codec, Decoded
from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, INTERFACE_VERSION, NodeFault
from bridge.errors import BadInput
from bridge.link import Link
from controller.node import LawStep
from mtjsim.engine.plan import RunPlan, frame_faults, key_source, load_scenario, make_plan, security
from mtjsim.engine.results import read_ticks
from plant_fmu.node import Rig
from plant_fmu.stepper import PlantError

ROLES = ("controller", "plant")
TOLERANCE_SLACK = 1e-9  # relative: a difference of one resolution step is within a tolerance of one step
# a retransmission repeats the last frame on its ID, or on a tag frames' ID one of the last few (several a set; each
# carries its set's FV, so no later set's is equal): on a data frame's ID only the last (an equal frame comes back
# with the counter, every 16 ticks, when the values stand still)
TAG_RESEND_DEPTH = 16


class ReplayLogError(BadInput):
    """The log is not a complete run of the scenario it is replayed with (exit 2); the message names the file, the
    tick and the frame ID."""


# -- the record ----------------------------------------------------------------------------------------


@dataclass
class Record:
    """A recorded run as the replay needs it: per tick the sensor readings and the command (None: there was none),
    as decoded (DBC units), and for a bus log each data stream's frames (ID → payloads, one a set, in order)."""

    source: Path
    kind: str  # "bus" (a CAN log) | "ticks" (an in-process run's ticks.csv)
    sensors: list[tuple[np.ndarray, np.ndarray]]
    commands: list[np.ndarray | None]
    frames: dict[int, list[bytes]] = field(default_factory=dict)
    frames_read: int = 0


class _LogBus:
    """A bus that hands a Link the frames put on it, one at a time (never blocks: the log is all there is)."""

    def __init__(self) -> None:
        self.queue: deque[can.Message] = deque()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.queue.popleft() if self.queue else None

    def send(self, msg: can.Message) -> None:
        raise RuntimeError("a replayed log is read, never sent on")

    def shutdown(self) -> None:
        self.queue.clear()


def _message(m: can.Message) -> can.Message:
    """A log's frame in the form a receiving node gets it from a bus (the types rxguard checks)."""
    return can.Message(timestamp=float(m.timestamp or 0.0), arbitration_id=int(m.arbitration_id),
                       data=bytearray(m.data), is_extended_id=bool(m.is_extended_id), is_fd=bool(m.is_fd),
                       bitrate_switch=bool(m.bitrate_switch), is_remote_frame=bool(m.is_remote_frame),
                       is_error_frame=bool(m.is_error_frame), dlc=m.dlc, check=False)


def _read_frames(path: Path) -> list[can.Message]:
    try:
        reader = can.LogReader(str(path))
    except (ValueError, OSError) as exc:
        raise ReplayLogError(f"{path}: not a CAN log python-can reads: {exc}") from None
    frames: list[can.Message] = []
    try:
        for m in reader:
            frames.append(_message(m))
    except Exception as exc:  # a damaged file: python-can raises what its parser meets (struct, zlib, value errors)
        raise ReplayLogError(f"{path}: unreadable after frame {len(frames)} (the file is damaged or cut short: "
                             f"{type(exc).__name__}: {exc})") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if not frames:
        raise ReplayLogError(f"{path}: no frames in the log")
    return frames


class _Refusals:
    """What a Link refused so far, summed over its checks (E2E, authentication, malformations)."""

    def __init__(self, link: Link):
        self.link = link
        self.last = self.counts()

    def counts(self) -> dict[str, int]:
        link = self.link
        out = {f"e2e {k}": v for k, v in link.monitor.figures()["rejected"].items() if v}
        if link.security is not None:
            out.update({f"authentication {k}": v for k, v in link.security.verifier.rejected.items() if v})
        out.update({k: v for k, v in link.malformed.items() if v})
        out.update({f"second sender ({i:#x})": v for i, v in link.second_sender.conflicts.items() if v})
        return out

    def new(self) -> dict[str, int]:
        now = self.counts()
        delta = {k: v - self.last.get(k, 0) for k, v in now.items() if v > self.last.get(k, 0)}
        self.last = now
        return delta


def _status_ids() -> frozenset[int]:
    """The heartbeats' IDs and their authenticators' (not compared: a heartbeat is no data)."""
    return frozenset({ID_PLANT_STATUS, ID_CTRL_STATUS, secoc.ID_AUTH_PLANT_STATUS, secoc.ID_AUTH_CTRL_STATUS,
                      *secoc.STATUS_TAG_IDS})


def _distinct(frames: Sequence[can.Message], ids: frozenset[int]) -> dict[int, list[bytes]]:
    """Per ID of `ids`, its payloads in order without retransmissions (see TAG_RESEND_DEPTH)."""
    out: dict[int, list[bytes]] = {}
    tags = frozenset(secoc.TAG_OF.values())
    for m in frames:
        if m.arbitration_id not in ids:
            continue
        seen = out.setdefault(m.arbitration_id, [])
        data = bytes(m.data)
        if data not in seen[-(TAG_RESEND_DEPTH if m.arbitration_id in tags else 1):]:
            seen.append(data)
    return out


def _where(n: int) -> str:
    return f"tick {n}" if n >= 0 else "before tick 0"


def read_bus_log(path: Path, plan: RunPlan) -> Record:
    """A CAN log of the plan's run, every frame checked as the nodes check them (see the module)."""
    s, codec = plan.scenario, plan.codec.for_node()
    ours = codec.plant_ids | codec.ctrl_ids
    buses = {"plant": _LogBus(), "controller": _LogBus()}  # each side's frames, to a Link of the other side's
    plant_side = Link(buses["plant"], codec, codec.plant_ids, security=security(s, codec, "controller"))  # type: ignore[arg-type]
    ctrl_side = Link(buses["controller"], codec, codec.ctrl_ids, security=security(s, codec, "plant"))  # type: ignore[arg-type]
    key = ""
    if plant_side.security is not None:
        k = plant_side.security.key
        key = f" under the run's key (id {k.key_id}, {s.security.key_file or 'from the environment'})"
    refusals = {id(plant_side): _Refusals(plant_side), id(ctrl_side): _Refusals(ctrl_side)}
    frames = _read_frames(path)
    fd = codec.layout.fd
    sensor_sets: dict[int, dict[int, Decoded]] = {}
    command_sets: dict[int, dict[int, Decoded]] = {}
    no_command: set[int] = set()
    tick = -1
    first_refused: str | None = None
    n_sensor, n_command = len(codec.sensor_msgs), len(codec.command_msgs)
    for i, m in enumerate(frames):
        ident = m.arbitration_id
        frame = f"frame {i + 1} (ID {ident:#x}, {_where(tick)})"
        what = f"{path}: {frame}"
        if ident not in ours or m.is_extended_id or m.is_remote_frame or m.is_error_frame:
            kind = ("an extended" if m.is_extended_id else "a remote" if m.is_remote_frame else
                    "an error" if m.is_error_frame else "a")
            raise ReplayLogError(f"{what}: {kind} frame on an ID this scenario's DBC does not have (frame IDs "
                                 f"{', '.join(f'{x:#x}' for x in sorted(ours))}): a log of another layout or "
                                 "scenario, or a third party's frames")
        if m.is_fd is not fd:
            raise ReplayLogError(f"{what}: a {'CAN FD' if m.is_fd else 'classical'} frame; this scenario's are "
                                 f"{'CAN FD' if fd else 'classical'} (bus.fd = {str(fd).lower()})")
        side = "plant" if ident in codec.plant_ids else "controller"
        link = plant_side if side == "plant" else ctrl_side
        buses[side].queue.append(m)
        while (d := link.receive(0.0)) is not None:
            if d.repeat:
                continue
            if d.kind == "sync":
                if not 0 <= d.tick < s.ticks:
                    raise ReplayLogError(f"{what}: SYNC for tick {d.tick}; the run has ticks 0 to {s.ticks - 1}")
                tick = d.tick
                sensor_sets.setdefault(tick, {})
                if ctrl_side.security is not None:  # as the plant tells its verifier before it publishes tick n
                    ctrl_side.security.verifier.expect(tick, lockstep=True)
            elif d.kind == "sensor":
                sensor_sets.setdefault(codec.protection.tick_of(d.counter, tick), {})[d.index] = d
            elif d.kind == "command":
                command_sets.setdefault(codec.protection.tick_of(d.counter, tick), {})[d.index] = d
            elif d.kind in ("plant_status", "ctrl_status"):
                if d.version != INTERFACE_VERSION:
                    raise ReplayLogError(f"{what}: a heartbeat of interface version {d.version}; this mtjsim's is "
                                         f"{INTERFACE_VERSION} (docs/interface.md): a log recorded by another version "
                                         "of the rig's interface (record it again)")
                if d.kind == "ctrl_status" and d.fault == NodeFault.NO_COMMAND:
                    no_command.add(d.tick)
        refused = refusals[id(link)].new()
        if refused and first_refused is None:
            reasons = ", ".join(f"{k} ({v})" for k, v in sorted(refused.items()))
            first_refused = f"{frame}: a {side} frame refused by the checks of its receiver{key}: {reasons}"
    held_at_end = ""
    for link in (plant_side, ctrl_side):
        held = {k: v for k, v in link.security.verifier.pending().items() if v} if link.security is not None else {}
        if held and not held_at_end:
            held_at_end = (f"the {'plant' if link is plant_side else 'controller'}'s frames at the end of the log "
                           f"never verified{key}: {', '.join(f'{k} ({v})' for k, v in held.items())}")
    sensors: list[tuple[np.ndarray, np.ndarray]] = []
    commands: list[np.ndarray | None] = []
    sensor_ids = [m.frame_id for m in codec.sensor_msgs]
    command_ids = [m.frame_id for m in codec.command_msgs]
    if first_refused:
        why = f"missing, or refused: the first frame refused is {first_refused}"
    elif held_at_end:
        why = f"missing: the log ends there; {held_at_end}"
    else:
        why = "missing: the log is cut short or frames are missing"
    for n in range(s.ticks):
        got = sensor_sets.get(n, {})
        if len(got) < n_sensor or n not in sensor_sets:
            missing = [f"{fid:#x}" for k, fid in enumerate(sensor_ids) if k not in got]
            what = "SYNC and sensor frames" if n not in sensor_sets else f"sensor frames {', '.join(missing)}"
            raise ReplayLogError(f"{path}: tick {n} (of the run's {s.ticks}): no verified {what} of the plant's "
                                 f"({why})")
        sensors.append(codec.sensor_values(list(got.values())))
        answer = command_sets.get(n, {})
        if len(answer) == n_command:
            commands.append(codec.command_values(list(answer.values())))
        elif n in no_command and not answer:
            commands.append(None)
        else:
            missing = [f"{fid:#x}" for k, fid in enumerate(command_ids) if k not in answer]
            raise ReplayLogError(f"{path}: tick {n} (of the run's {s.ticks}): no verified command frames "
                                 f"{', '.join(missing)} of the controller's, nor its word that it had no command "
                                 f"({why})")
    if first_refused or held_at_end:  # every tick complete, and a frame refused (or never verified) besides
        raise ReplayLogError(f"{path}: {first_refused or held_at_end}; not a genuine frame of this scenario's run "
                             "(another layout, another key, or damaged)")
    data_ids = frozenset(ours - _status_ids())
    return Record(path, "bus", sensors, commands, _distinct(frames, data_ids), len(frames))


def read_ticks_csv(path: Path, plan: RunPlan) -> Record:
    """An in-process run's ticks.csv: the readings the controller received and the commands the plant got."""
    s, nq, nv = plan.scenario, plan.spec.nq, plan.spec.nv
    try:
        cols = read_ticks(path)
    except (OSError, ValueError, KeyError) as exc:
        raise ReplayLogError(f"{path}: not a run's ticks.csv: {exc}") from None
    names = [*(f"q_meas[{i + 1}]" for i in range(nq)), *(f"qd_meas[{i + 1}]" for i in range(nv)),
             *(f"tau_cmd[{i + 1}]" for i in range(nv)), "cmd_age"]
    missing = [c for c in names if c not in cols]
    if missing:
        raise ReplayLogError(f"{path}: no column {', '.join(missing)}: not a ticks.csv of this scenario's plant "
                             f"({nq} positions, {nv} velocities)")
    rows = len(cols["cmd_age"])
    if rows < s.ticks:
        raise ReplayLogError(f"{path}: tick {rows}: missing (the run has {s.ticks} ticks; the file has {rows} rows)")
    q = np.column_stack([cols[f"q_meas[{i + 1}]"] for i in range(nq)])
    qd = np.column_stack([cols[f"qd_meas[{i + 1}]"] for i in range(nv)])
    tau = np.column_stack([cols[f"tau_cmd[{i + 1}]"] for i in range(nv)])
    fresh = cols["cmd_age"] == 0  # a command reached the plant at this tick (else the hold policy applied)
    sensors = [(q[n].copy(), qd[n].copy()) for n in range(s.ticks)]
    commands = [tau[n].copy() if fresh[n] else None for n in range(s.ticks)]
    return Record(path, "ticks", sensors, commands)


def find_log(log: Path) -> Path:
    """The record in `log`: a CAN log or a ticks.csv as given, or in a run's folder its CAN log (bus.*), else its
    ticks.csv (an in-process run)."""
    if log.is_dir():
        logs = sorted(p for p in log.glob("bus.*") if p.suffix not in (".dbc",))
        if logs:
            return logs[0]
        if (log / "ticks.csv").is_file():
            return log / "ticks.csv"
        raise ReplayLogError(f"{log}: a folder with no CAN log (bus.blf, bus.asc, …) and no ticks.csv")
    if not log.is_file():
        raise ReplayLogError(f"{log}: no such file")
    return log


def is_ticks_csv(log: Path) -> bool:
    """A run's ticks.csv (a CAN log may be CSV too: bus.csv)."""
    return log.suffix == ".csv" and log.name.startswith("ticks")


def read_record(log: Path, plan: RunPlan) -> Record:
    return read_ticks_csv(log, plan) if is_ticks_csv(log) else read_bus_log(log, plan)


def check_replayable(plan: RunPlan, record_kind: str, log: Path) -> None:
    """What an open-loop replay needs of the run (ReplayLogError naming the key otherwise)."""
    s = plan.scenario
    why = None
    if s.timing.mode != "lockstep":
        why = ("timing.mode = realtime: which sets the controller answered and which command the plant applied at "
               "each tick depend on arrival times; a lockstep run replays")
    elif any(frame_faults(s, role)[0].any for role in ("plant", "controller")) or s.faults.kill_plant_at >= 0 \
            or s.faults.kill_controller_at >= 0 or s.faults.pause_controller_at >= 0:
        why = "faults.*: injected faults change frames on the way (or stop a node); a run without them replays"
    elif plan.law_timing.continuous or plan.law_timing.memory_steps != 1:
        why = "timing.control / timing.memory_delay: the law must run once a tick on the last tick's memory"
    elif s.timing.delay_ticks:
        why = "timing.delay_ticks: a modelled transport delay"
    elif s.bus.ideal:
        why = "bus.ideal = true: an ideal channel carries no frames to compare"
    if why is not None:
        raise ReplayLogError(f"{log}: not replayable open loop: {why}")
    if record_kind == "bus" and s.security.auth == "secoc" and key_source(s) is None:
        raise ReplayLogError(
            f"{log}: the run's frames are authenticated under a key made for that run only (ephemeral, deleted with "
            "it): they cannot be verified. Record the run with --set security.key_file=FILE (mtjsim key FILE makes "
            "one), or give the run's key file here with --set security.key_file=FILE")


# -- replaying one side ----------------------------------------------------------------------------------


def signal_table(codec: Codec, role: str) -> list[tuple[str, float, str]]:
    """(name, resolution, unit) of the signals the replayed side sends, in the DBC's order: the commands' tau_i,
    or the sensors' q_i then qd_i."""
    msgs = codec.command_msgs if role == "controller" else codec.sensor_msgs
    found = {sig.name: (float(sig.scale), sig.unit or "") for m in msgs for sig in m.signals}
    layout = codec.layout
    names = ([f"tau{i + 1}" for i in range(layout.nv)] if role == "controller"
             else [*(f"q{i + 1}" for i in range(layout.nq)), *(f"qd{i + 1}" for i in range(layout.nv))])
    return [(name, *found[name]) for name in names]


def _decoded(codec: Codec, frames: list[can.Message]) -> list[Decoded]:
    return [d for f in frames if (d := codec.decode(f)) is not None]


def replay_controller(plan: RunPlan, record: Record) -> tuple[list[np.ndarray | None], dict[int, list[bytes]]]:
    """The commands a fresh controller gives the recorded sensor sets, tick by tick (None: it sends none), through
    the controller node's own computation (LawStep); and the frames it sends, secured, per ID."""
    codec = plan.codec.for_node()
    cfg = plan.controller_node
    step = LawStep(codec, plan.law, plan.reference, cfg.dt, cfg.actuation)
    sec = security(plan.scenario, codec, "controller") if record.kind == "bus" else None
    out: list[np.ndarray | None] = []
    sent: dict[int, list[bytes]] = {}
    for n, (q, qd) in enumerate(record.sensors):
        c = step(n, q, qd)
        if c.tau is None:
            out.append(None)
            continue
        frames = codec.commands(n, c.tau)
        out.append(codec.command_values(_decoded(codec, frames)))
        for m in sec.signer.secure(frames, n) if sec is not None else frames:
            sent.setdefault(m.arbitration_id, []).append(bytes(m.data))
    return out, sent


def replay_plant(plan: RunPlan, record: Record) -> tuple[list[np.ndarray], dict[int, list[bytes]]]:
    """The sensor readings a fresh plant sends, tick by tick, driven by the recorded commands, stepped as the plant
    node steps it (Rig); and the frames it sends (SYNC and sensors), secured, per ID."""
    codec = plan.codec.for_node()
    rig = Rig(plan.plant_node, codec)
    sec = security(plan.scenario, codec, "plant") if record.kind == "bus" else None
    out: list[np.ndarray] = []
    sent: dict[int, list[bytes]] = {}
    try:
        with rig.open_fmu() as fmu:
            state = fmu.outputs()
            for n, fresh in enumerate(record.commands):
                q, qd = state["q"], state["qd"]
                qn, qdn, _ = rig.readings(n, q, qd)
                frames = [codec.sync(n), *codec.sensors(n, qn, qdn)]
                rq, rqd = codec.sensor_values(_decoded(codec, frames[1:]))
                out.append(np.concatenate([rq, rqd]))
                for m in sec.signer.secure(frames, n) if sec is not None else frames:
                    sent.setdefault(m.arbitration_id, []).append(bytes(m.data))
                _, tau, _ = rig.command(n, fresh)
                rig.timeline(n, rq, rqd, fresh)  # bus.timing = wire: the command lands when its frames would have
                state = rig.step(fmu, n, q, tau)
    except PlantError as exc:
        from bridge.errors import RunFailed

        raise RunFailed(f"the replayed plant failed: {exc}") from None
    return out, sent


# -- the comparison ------------------------------------------------------------------------------------------


@dataclass
class Divergence:
    tick: int
    signal: str
    recorded: float | None  # None: no command at that tick
    replayed: float | None
    error: float | None  # |replayed − recorded| in the signal's unit (None: one of them has no command)
    tolerance: float


@dataclass
class Comparison:
    """Recorded against replayed, signal by signal (DBC units): per tick and signal the values and the error."""

    names: list[str]
    units: list[str]
    resolution: np.ndarray
    tolerance: np.ndarray
    recorded: np.ndarray  # ticks × signals; NaN where there was no command
    replayed: np.ndarray
    presence_mismatch: np.ndarray  # per tick: one side has a command, the other none

    @property
    def error(self) -> np.ndarray:
        err = np.abs(self.replayed - self.recorded)
        return np.where(np.isnan(err), 0.0, err)  # (no command on both sides: no error)

    @property
    def beyond(self) -> np.ndarray:
        """ticks × signals: beyond the tolerance (or a command on one side only)."""
        return (self.error > self.tolerance * (1 + TOLERANCE_SLACK)) | self.presence_mismatch[:, None]

    def max_error(self) -> dict[str, float]:
        err = self.error
        return {name: float(err[:, j].max()) if len(err) else 0.0 for j, name in enumerate(self.names)}

    def first_divergence(self) -> Divergence | None:
        beyond = self.beyond
        ticks = np.flatnonzero(beyond.any(axis=1))
        if not len(ticks):
            return None
        n = int(ticks[0])
        j = int(np.argmax(np.where(beyond[n], self.error[n] / self.resolution, -1.0)))  # the largest at that tick

        def value(a: np.ndarray) -> float | None:
            return None if math.isnan(a[n, j]) else float(a[n, j])

        rec, rep = value(self.recorded), value(self.replayed)
        err = None if rec is None or rep is None else abs(rep - rec)
        return Divergence(n, self.names[j], rec, rep, err, float(self.tolerance[j]))


def compare(signals: list[tuple[str, float, str]], recorded: Sequence[np.ndarray | None],
            replayed: Sequence[np.ndarray | None], tolerance: dict[str, float] | float | None) -> Comparison:
    names = [n for n, _, _ in signals]
    resolution = np.array([r for _, r, _ in signals])
    if tolerance is None:
        tol = resolution.copy()
    elif isinstance(tolerance, dict):
        tol = np.array([tolerance.get(n, r) for n, r, _ in signals])
    else:
        tol = np.full(len(names), float(tolerance))

    def table(rows: Sequence[np.ndarray | None]) -> np.ndarray:
        return np.array([np.full(len(names), np.nan) if r is None else np.asarray(r, dtype=float) for r in rows]
                        ).reshape(len(rows), len(names))

    rec, rep = table(recorded), table(replayed)
    mismatch = np.array([(a is None) != (b is None) for a, b in zip(recorded, replayed, strict=True)], dtype=bool)
    return Comparison(names, [u for _, _, u in signals], resolution, tol, rec, rep, mismatch)


def _first_byte_difference(recorded: dict[int, list[bytes]], replayed: dict[int, list[bytes]]) -> str | None:
    """Where the replayed frames' bytes first differ from the recorded ones (None: identical), per ID in order."""
    for ident in sorted(set(recorded) | set(replayed)):
        a, b = recorded.get(ident, []), replayed.get(ident, [])
        for k, (x, y) in enumerate(zip(a, b, strict=False)):
            if x != y:
                return f"ID {ident:#x}, its frame {k + 1}: recorded {x.hex(' ')}, replayed {y.hex(' ')}"
        if len(a) != len(b):
            return f"ID {ident:#x}: {len(a)} frames recorded, {len(b)} replayed"
    return None


# -- the whole replay ------------------------------------------------------------------------------------------


@dataclass
class ReplayResult:
    """A replay's outcome: ``ok`` (every signal within its tolerance), the first divergence, the per-signal maximum
    error, and (bus logs) whether the replayed frames are the recorded ones byte for byte. ``data`` is replay.json."""

    role: str
    log: Path
    scenario: Path
    comparison: Comparison
    divergence: Divergence | None
    frames_identical: bool | None
    frames_difference: str | None
    out: Path | None = None
    overrides: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.divergence is None

    @property
    def exit_status(self) -> int:
        return 0 if self.ok else 1

    @property
    def data(self) -> dict:
        c = self.comparison
        div = self.divergence
        return {
            "role": self.role, "log": str(self.log), "scenario": str(self.scenario), "overrides": self.overrides,
            "ticks": len(c.recorded), "ok": self.ok,
            "first_divergence": None if div is None else asdict(div),
            "max_error": c.max_error(),
            "resolution": dict(zip(c.names, c.resolution.tolist(), strict=True)),
            "tolerance": dict(zip(c.names, c.tolerance.tolist(), strict=True)),
            "units": dict(zip(c.names, c.units, strict=True)),
            "ticks_beyond_tolerance": int(c.beyond.any(axis=1).sum()),
            "command_presence_mismatches": int(c.presence_mismatch.sum()),
            "frames_identical": self.frames_identical, "frames_difference": self.frames_difference,
        }

    def lines(self) -> list[str]:
        """What the command prints."""
        c, div = self.comparison, self.divergence
        side = "commands" if self.role == "controller" else "sensor frames"
        out = [f"replay --role {self.role} of {self.log} ({len(c.recorded)} ticks, scenario {self.scenario}"
               + (f", {' '.join('--set ' + o for o in self.overrides)}" if self.overrides else "") + ")"]
        if div is None:
            out.append(f"no divergence: every signal of the replayed {side} within its tolerance")
        else:
            out.append(f"first divergence: tick {div.tick}, signal {div.signal}: recorded {_num(div.recorded)}, "
                       f"replayed {_num(div.replayed)}, error {_num(div.error)} (tolerance {div.tolerance:g})")
        maxes = c.max_error()
        out.append("max error: " + ", ".join(f"{n} {maxes[n]:.6g} {u}".rstrip() for n, u in zip(c.names, c.units,
                                                                                               strict=True)))
        if self.frames_identical is not None:
            out.append("frames: identical to the recorded ones, byte for byte" if self.frames_identical
                       else f"frames: differ from the recorded ones ({self.frames_difference})")
        if self.out is not None:
            out.append(f"report: {self.out / 'replay.md'}")
        return out


def _num(x: float | None) -> str:
    return "no command" if x is None else f"{x:.9g}"


def replay(log: str | Path, role: str, *, scenario: str | Path | None = None, overrides: Sequence[str] = (),
           tolerance: dict[str, float] | float | None = None, out: str | Path | None = None,
           plots: bool = True) -> ReplayResult:
    """Replays the recorded run `log` (a CAN log, a ticks.csv, or a run's folder) with one side (`role`) run again
    from the other side's recorded frames; compares and, with `out`, writes replay.md, replay.json and replay.png
    there. `scenario`: the run's (default: scenario.json beside the log); `overrides`: ``--set`` items for the
    replayed side (``controller.kp=[30.3,30]``). ReplayLogError (exit 2) for a log that is not this scenario's run."""
    if role not in ROLES:
        raise BadInput(f"--role {role!r}: valid: {', '.join(ROLES)}")
    found = find_log(Path(log))
    scenario_path = Path(scenario) if scenario is not None else found.parent / "scenario.json"
    if scenario is None and not scenario_path.is_file():
        raise ReplayLogError(f"{found}: no scenario.json beside the log; give the run's scenario with --scenario FILE")
    plan = make_plan(load_scenario(scenario_path, list(overrides)))
    record_kind = "ticks" if is_ticks_csv(found) else "bus"
    check_replayable(plan, record_kind, found)
    record = read_record(found, plan)
    signals = signal_table(plan.codec, role)
    recorded: Sequence[np.ndarray | None]
    replayed: Sequence[np.ndarray | None]
    if role == "controller":
        replayed, sent = replay_controller(plan, record)
        recorded = record.commands
        ids = plan.codec.ctrl_ids
    else:
        replayed, sent = replay_plant(plan, record)
        recorded = [np.concatenate(r) for r in record.sensors]
        ids = plan.codec.plant_ids
    if isinstance(tolerance, dict) and (unknown := sorted(set(tolerance) - {n for n, _, _ in signals})):
        raise BadInput(f"--tolerance {', '.join(unknown)}: no such signal of the replayed {role}'s frames; valid: "
                       f"{', '.join(n for n, _, _ in signals)}")
    comparison = compare(signals, recorded, replayed, tolerance)
    identical: bool | None = None
    difference = None
    if record.kind == "bus":  # the replayed side's data streams (their tag and authenticator frames included)
        difference = _first_byte_difference({i: v for i, v in record.frames.items() if i in ids}, sent)
        identical = difference is None
    result = ReplayResult(role, found, scenario_path, comparison, comparison.first_divergence(), identical,
                          difference, overrides=list(overrides))
    if out is not None:
        from mtjsim.engine.replay_report import write_replay_report

        here = Path(out).resolve()
        if here == found.parent.resolve() or found.resolve().is_relative_to(here):
            raise BadInput(f"--out {out}: the folder of the log itself (it would be replaced); give another")

        result.out = Path(out)
        write_replay_report(result, Path(out), plots=plots)
    return result


def default_out(log: Path, role: str) -> Path:
    """Where ``mtjsim replay`` writes without --out: ``replay-ROLE/`` beside the log."""
    found = log if log.is_dir() else log.parent
    return found / f"replay-{role}"


def parse_tolerance(items: Sequence[str]) -> dict[str, float] | float | None:
    """``--tolerance``: a number for every signal, or SIGNAL=NUMBER items (the others keep their resolution)."""
    if not items:
        return None
    per: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            number = float(value if sep else name)
        except ValueError:
            raise BadInput(f"--tolerance {item!r}: not a number (NUMBER or SIGNAL=NUMBER)") from None
        if not math.isfinite(number) or number < 0:
            raise BadInput(f"--tolerance {item!r}: must be a finite number ≥ 0")
        if not sep:
            if len(items) > 1:
                raise BadInput("--tolerance: one NUMBER for every signal, or SIGNAL=NUMBER items, not both")
            return number
        per[name.strip()] = number
    return per


def dumps(data: dict) -> str:
    return json.dumps(data, indent=2, allow_nan=False) + "\n"
