"""From a scenario to one immutable run plan: the plant FMU and its MJCF, the controller's law with its
own robot model, the trajectory, the frames, the impairments. The one place that knows both sides.

:func:`load_scenario` reads and validates a scenario (sizes for its plant included); :func:`make_plan`
checks everything a run needs before anything is written (the law, the trajectory, the frames, the
engine's constraints) and returns a :class:`RunPlan`, which both engines consume.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from fmpy import read_model_description

from bridge import secoc
from bridge.actuation import IDENTITY, Actuation
from bridge.bus import BusConfig
from bridge.codec import Codec
from bridge.dbc import ID_COMMAND, ID_SENSOR, Layout, dbc_text
from bridge.impairments import FrameFaultRates
from bridge.params import params_of
from bridge.protection import make_protection
from bridge.wiretime import Wire, WireModel
from controller.errors import ConfigError
from controller.law import DT as DEFAULT_DT
from controller.law import ControlLaw, LawConfig
from controller.laws import law_class
from controller.node import ControllerNodeConfig
from controller.robot_model import RobotModel
from controller.task import task_size
from controller.trajectory import TRAJECTORIES, Trajectory, make_trajectory
from mtjsim import scenarios
from mtjsim.engine import scenario as scn
from plant_fmu.build import available_models, cache_dir, fmu_path, model_xml
from plant_fmu.edits import EditError, write_edited
from plant_fmu.model_description import read_interface
from plant_fmu.node import PlantNodeConfig

MAX_SANE_DT = 0.1  # s: a control period above this is warned about
DEFAULT_TAU_RANGE = 1000.0  # N·m or N: the command frames' range when the actuators have no limit
# The most ticks a run can have (timing.duration / timing.dt): its logs are held in memory, the tick log and, over
# CAN, the bus log the runner merges from the nodes' records: the runner's peak grew by ≈ 2.6 kB a tick for the
# two-link arm over udp_multicast (155 MB at 15 000 ticks, 121 MB at 2 000), so 10^6 ticks (2.8 h at the paper's
# 10 ms) are ≈ 3 GB, more for the 14-DOF free flyer. Beyond it a run cannot be held (docs/architecture.md, "Limits").
MAX_TICKS = 1_000_000
# The most steps one tick (or one continuous-control step) can be split into: the law's evaluations per tick
# (timing.substep) and the FMU's RK4 steps per step it is given (plant.h), whose count the FMU keeps in a C long.
MAX_STEPS_PER_TICK = 1_000_000


@dataclass(frozen=True)
class PlantSpec:
    fmu: Path
    mjcf: Path
    nq: int
    nv: int
    units_q: tuple[str, ...] = ()
    units_qd: tuple[str, ...] = ()
    units_tau: tuple[str, ...] = ()
    quaternions: tuple[int, ...] = ()  # where a unit quaternion starts in q (free and ball joints)
    free_joints: tuple[tuple[int, int], ...] = ()  # (qpos address, dof address) of each free joint


def scenario_error(s: scn.Scenario, key: str, reason: str) -> scn.ScenarioError:
    """An error about `key`, attributed to the --set that gave it, or else to the scenario file."""
    return scn.ScenarioError(scn.source_of(s, key), key, reason)


def plant_spec(s: scn.Scenario, *, build: bool = True) -> PlantSpec:
    """Resolves plant.fmu (a model name, built and cached, or an .fmu file) and the plant's MJCF."""
    name = s.plant.fmu
    if name.endswith(".fmu"):
        fmu = Path(name)
        if not fmu.is_file():
            raise scenario_error(s, "plant.fmu", f"no such FMU file {name!r}")
        try:
            md = read_model_description(str(fmu))
        except Exception as exc:  # FMPy raises plain exceptions for broken archives
            raise scenario_error(s, "plant.fmu", f"{name!r} is not a readable FMU: {exc}") from None
        unit = {v.name: v.unit or "" for v in md.modelVariables}
        nq = sum(n.startswith("q[") for n in unit)
        nv = sum(n.startswith("qd[") for n in unit)
        units_q, units_qd, units_tau = (tuple(unit.get(f"{g}[{i}]", "") for i in range(1, n + 1))
                                        for g, n in (("q", nq), ("qd", nv), ("tau", nv)))
        units = (units_q, units_qd, units_tau)
        if not s.plant.model:
            raise scenario_error(s, "plant.model",
                                 "needed when plant.fmu is an FMU file (the MJCF, for task positions)")
        if s.plant.edits:
            raise scenario_error(s, "plant.edits", "needs plant.fmu to be a model name (the FMU is built from the "
                                                   f"edited model), not the FMU file {name!r}")
        mjcf = Path(s.plant.model)
    else:
        if name not in available_models():
            raise scenario_error(s, "plant.fmu", f"unknown model {name!r}; valid: {', '.join(available_models())} "
                                         "or a path to an .fmu file")
        mjcf = Path(s.plant.model) if s.plant.model else model_xml(name)
        variant = None
        if s.plant.edits:
            variant = mjcf = _variant(s, mjcf)
        fmu = fmu_path(name, variant) if build else Path()
        nq = nv = -1
    if not mjcf.is_file():
        raise scenario_error(s, "plant.model", f"no such MJCF file {str(mjcf)!r}")
    if nq < 0:
        try:
            iface = read_interface(name, mjcf)
        except ValueError as exc:
            raise scenario_error(s, "plant.model", str(exc)) from None
        nq, nv = iface.nq, iface.nv
        units = (tuple(c.unit for c in iface.positions), tuple(c.unit for c in iface.velocities),
                 tuple(c.force_unit for c in iface.velocities))
    return PlantSpec(fmu, mjcf, nq, nv, *units, *_joint_layout(mjcf))


def _variant(s: scn.Scenario, mjcf: Path) -> Path:
    """The model with plant.edits applied, written once per content beside the FMU cache."""
    if not mjcf.is_file():
        raise scenario_error(s, "plant.model", f"no such MJCF file {str(mjcf)!r}")
    try:
        return write_edited(mjcf, list(s.plant.edits), cache_dir() / "models")
    except EditError as exc:
        raise scenario_error(s, "plant.edits", str(exc)) from None


def _joint_layout(mjcf: Path) -> tuple[tuple[int, ...], tuple[tuple[int, int], ...]]:
    """(quaternion starts in q, (qpos, dof) addresses of the free joints) of an MJCF model."""
    try:
        m = mujoco.MjModel.from_xml_path(str(mjcf))
    except ValueError:
        return (), ()  # the loader of plant.model / controller.model says what is wrong with it
    quats, free = [], []
    for j in range(m.njnt):
        kind, qadr, dadr = int(m.jnt_type[j]), int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        if kind == int(mujoco.mjtJoint.mjJNT_FREE):
            quats.append(qadr + 3)
            free.append((qadr, dadr))
        elif kind == int(mujoco.mjtJoint.mjJNT_BALL):
            quats.append(qadr)
    return tuple(quats), tuple(free)


def task_dim(s: scn.Scenario) -> int:
    """The task's size from the scenario's words (controller.task, else controller.task_axes)."""
    try:
        return task_size(s.controller.task, s.controller.task_axes)
    except ConfigError as exc:
        raise _config_error(s, exc) from None


def dims(s: scn.Scenario) -> dict[str, int]:
    spec = plant_spec(s, build=False)
    return {"nq": spec.nq, "nv": spec.nv, "ntask": task_dim(s)}


def load_scenario(path: str | Path, overrides=()) -> scn.Scenario:
    """Reads and validates a scenario (a path, or the name of a shipped one), sizes for its plant included."""
    return check_scenario(scn.load(scenarios.resolve(path), overrides, dims=dims))


def check_scenario(s: scn.Scenario) -> scn.Scenario:
    """What a scenario's keys must be together, checked (ScenarioError), and what is odd about them added
    to its warnings; `s` returned."""
    c = s.controller
    ntask = len(c.task_axes)
    if any(a not in (0, 1, 2) for a in c.task_axes) or len(set(c.task_axes)) != ntask:
        raise scenario_error(s, "controller.task_axes", f"must be distinct axes among 0, 1, 2; got {c.task_axes}")
    t = s.timing
    if t.duration < t.dt:
        raise scenario_error(s, "timing.duration", f"shorter than one tick (dt = {t.dt})")
    ticks = t.duration / t.dt  # (inf when it overflows)
    if not ticks <= MAX_TICKS + 0.5:
        if t.duration <= MAX_TICKS * DEFAULT_DT:  # the duration would do at the default dt: dt is the one that is off
            key, what = "timing.dt", f"{t.dt:g} s over timing.duration = {t.duration:g} s"
        else:
            key, what = "timing.duration", f"{t.duration:g} s at timing.dt = {t.dt:g} s"
        raise scenario_error(s, key, f"{what} is {ticks:.3g} ticks: more than the {MAX_TICKS:,} a run can hold (its "
                                     "logs are kept in memory); give a shorter timing.duration or a longer timing.dt")
    if abs(t.duration / t.dt - s.ticks) > 1e-6:
        s.warnings.append(f"timing.duration = {t.duration:g} s is not a whole number of ticks of timing.dt = "
                          f"{t.dt:g} s: the run is {s.ticks} ticks ({s.ticks * t.dt:g} s)")
    if t.dt > MAX_SANE_DT:
        s.warnings.append(f"timing.dt = {t.dt:g} s is a very slow controller (the paper's is 0.01 s): "
                          f"{s.ticks} ticks in {t.duration:g} s")
    return s


# -- the parts ---------------------------------------------------------------------------------------


def _config_error(s: scn.Scenario, exc: ConfigError) -> scn.ScenarioError:
    return scenario_error(s, exc.key, exc.reason)


def law_config(s: scn.Scenario) -> LawConfig:
    c = s.controller
    try:
        cls = law_class(c.law)
    except ConfigError as exc:
        raise _config_error(s, exc) from None
    return LawConfig(kp=np.array(c.kp), kd=np.array(c.kd), dt=memory_delay(s), options=s.law_options(cls))


def controller_mjcf(s: scn.Scenario, spec: PlantSpec) -> Path:
    return Path(s.controller.model) if s.controller.model else spec.mjcf


def controller_model(s: scn.Scenario, spec: PlantSpec, *, exact: bool = False) -> RobotModel:
    """The robot model the controller knows (with its mass error unless `exact`)."""
    c = s.controller
    try:
        return RobotModel(controller_mjcf(s, spec), site=c.site, task_axes=tuple(c.task_axes),
                          mass_error=0.0 if exact else c.model_error, task=c.task)
    except ConfigError as exc:
        raise _config_error(s, exc) from None


def make_law(s: scn.Scenario, spec: PlantSpec) -> ControlLaw:
    try:
        return law_class(s.controller.law)(controller_model(s, spec), law_config(s))
    except ConfigError as exc:
        raise _config_error(s, exc) from None


def make_reference(s: scn.Scenario, spec: PlantSpec | None = None, truth: RobotModel | None = None) -> Trajectory:
    """The reference; a kind planned from where the task starts takes it through `truth` (the plant's exact
    kinematics, made here if not given)."""
    t = s.trajectory
    try:
        kind = TRAJECTORIES[t.kind]
        start = None
        if kind.needs_start:  # planned from where the task starts: the plant's initial state, exact kinematics
            spec = spec or plant_spec(s, build=False)
            q0 = initial_q(s, spec)
            start = (truth or truth_model(s, spec)).evaluate(q0, np.zeros(spec.nv)).x
        reference = make_trajectory(t.kind, s.trajectory_options(kind.Options), ntask=task_dim(s), start=start)
    except ConfigError as exc:
        raise _config_error(s, exc) from None
    check_reference(s, reference)
    return reference


def check_reference(s: scn.Scenario, reference: Trajectory) -> None:
    """The reference is a number at the run's first ticks and its last (ScenarioError naming the trajectory's keys
    if not: a value that makes it overflow, e.g. trajectory.omega = 1e308, would fail the run inside the law)."""
    dt = s.timing.dt
    for t in (0.0, dt, (s.ticks - 1) * dt, s.ticks * dt):
        try:
            r = reference.sample(t)
            finite = all(np.isfinite(v).all() for v in (r.x, r.xd, r.xdd))
        except (ValueError, ArithmeticError):
            finite = False
        if not finite:
            keys = [f"trajectory.{f.name}" for f in params_of(TRAJECTORIES[s.trajectory.kind].Options)]
            values = ", ".join(f"{k} = {getattr(s.trajectory, k.split('.', 1)[1])!r}" for k in keys)
            key = keys[0] if len(keys) == 1 else "trajectory.kind"
            raise scenario_error(s, key, f"the reference ({s.trajectory.kind}{': ' + values if values else ''}) is not "
                                         f"a finite number at t = {t:g} s")


def truth_model(s: scn.Scenario, spec: PlantSpec) -> RobotModel:
    """The plant's own kinematics, exact: where the task point really is (for x and e in ticks.csv)."""
    c = s.controller
    try:
        return RobotModel(spec.mjcf, site=c.site, task_axes=tuple(c.task_axes), task=c.task)
    except ConfigError as exc:
        raise _config_error(s, exc) from None


def initial_q(s: scn.Scenario, spec: PlantSpec) -> np.ndarray:
    """The plant's initial configuration: plant.q0, else the model's first keyframe (the FMU's default)."""
    if s.plant.q0:
        return np.array(s.plant.q0, dtype=float)
    return np.array(read_interface(spec.mjcf.stem, spec.mjcf).q0)


def actuation(s: scn.Scenario, spec: PlantSpec) -> Actuation:
    """What the command signals mean (bridge.actuation): body-frame base forces if asked and there is a base."""
    if s.actuators.base_frame == "world":
        return IDENTITY
    if not spec.free_joints:
        raise scenario_error(s, "actuators.base_frame", f"body: the plant {spec.mjcf.name} has no free joint (base)")
    return Actuation(spec.free_joints)


def start_values(s: scn.Scenario) -> dict[str, object]:
    values: dict[str, object] = {"h": s.plant.h}
    if s.plant.q0:
        values["q0"] = s.plant.q0
    if s.plant.qd0:
        values["qd0"] = s.plant.qd0
    return values


def bus_config(s: scn.Scenario) -> BusConfig:
    b = s.bus
    return BusConfig(interface=b.interface, channel=b.channel, port=b.port, bitrate=b.bitrate, fd=b.fd,
                     options=dict(b.options))


def codec(s: scn.Scenario, spec: PlantSpec) -> Codec:
    """The frames of this plant: the DBC from its size and units, torque ranges from the actuators."""
    tau_range = []
    for i, (r, limit) in enumerate(zip(s.bus.tau_range, s.actuators.tau_max, strict=True)):
        if r > 0:
            tau_range.append(r)
        elif math.isfinite(limit):
            tau_range.append(2.0 * limit)
        else:
            tau_range.append(DEFAULT_TAU_RANGE)
        if not math.isfinite(tau_range[-1]):  # twice a finite limit beyond 9e307
            raise scenario_error(s, "actuators.tau_max", f"{limit:g}: twice it, the command frames' range of "
                                                         f"tau{i + 1}, is beyond the largest number; give "
                                                         "bus.tau_range (or a smaller limit)")
        if math.isfinite(s.actuators.tau_max[i]) and tau_range[-1] < s.actuators.tau_max[i]:
            raise scenario_error(s, "bus.tau_range", f"range {tau_range[-1]:g} of tau{i + 1} is below its "
                                                     f"actuator limit {s.actuators.tau_max[i]:g}")
    protection = make_protection(s.bus.protection)
    trailer = 8 * secoc.TRAILER_BYTES if s.security.auth == "secoc" and s.bus.fd else 0
    layout = Layout(spec.nq, spec.nv, s.bus.fd, tuple(tau_range), header_bits=protection.header_bits,
                    sensor_trailer_bits=trailer if s.security.scope == "all" else 0, command_trailer_bits=trailer)
    streams = auth_streams(s, layout)
    text = dbc_text(layout, list(spec.units_q), list(spec.units_qd), list(spec.units_tau),
                    header=protection.header_signals, auth=streams)
    return Codec(layout, text, protection, auth=streams)


def auth_streams(s: scn.Scenario, layout: Layout) -> secoc.Streams | None:
    """What security.auth/scope authenticate, for this layout's frames (None: authentication off)."""
    if s.security.auth != "secoc":
        return None
    return secoc.Streams.of(s.security.scope, layout.fd,
                            [ID_SENSOR + k for k in range(1, len(layout.sensor_frames) + 1)],
                            [ID_COMMAND + k for k in range(1, len(layout.command_frames) + 1)])


def key_source(s: scn.Scenario) -> tuple[str, str] | None:
    """Where this node's key comes from: (path, "file" | "environment"), or None (none given)."""
    if s.security.key_file:
        return s.security.key_file, "file"
    env = os.environ.get(secoc.ENV_KEY_FILE, "")
    return (env, "environment") if env else None


def read_key(s: scn.Scenario) -> tuple[secoc.Key, str]:
    """The shared key of a node (ScenarioError naming security.key_file when there is none or it is unusable)."""
    found = key_source(s)
    if found is None:
        raise scenario_error(s, "security.key_file",
                             "security.auth = secoc needs the key both nodes share: give both nodes "
                             f"--set security.key_file=FILE or {secoc.ENV_KEY_FILE}=FILE (mtjsim key FILE makes "
                             "one; mtjsim run makes one per run by itself), or --set security.auth=none")
    path, origin = found
    try:
        return secoc.read_key_file(path, s.security.mac), origin
    except secoc.KeyFileError as exc:
        key = "security.key_file" if origin == "file" else secoc.ENV_KEY_FILE
        raise scenario_error(s, key, str(exc)) from None


def security(s: scn.Scenario, codec: Codec, role: str) -> secoc.Security | None:
    """One node's authentication (its signer and verifier), or None when security.auth = none."""
    if codec.auth is None:
        return None
    key, origin = read_key(s)
    peer = codec.ctrl_ids if role == "plant" else codec.plant_ids
    return secoc.make_security(key, origin, codec.auth, codec.protection, peer)


def frame_faults(s: scn.Scenario, role: str) -> tuple[FrameFaultRates, int]:
    """The fault plan of one node's sending side (the plant's sensor frames or the controller's commands):
    its rates and its injector's seed (:class:`FrameFaults` is made from them where the node runs)."""
    f = s.faults
    prefix = "sensor" if role == "plant" else "command"
    node = "plant" if role == "plant" else "controller"
    bus_off = (f.bus_off_at, f.bus_off_at + f.bus_off_ticks) if f.bus_off_node == node and f.bus_off_at >= 0 else None
    per_node = ("corrupt", "drop", "duplicate", "replay", "burst", "delay", "reorder")  # faults.<prefix>_<rate>
    rates = FrameFaultRates(**{k: getattr(f, f"{prefix}_{k}") for k in per_node}, burst_ticks=f.burst_ticks,
                            delay_ticks=f.delay_ticks, bus_off=bus_off)
    return rates, f.seed * 2 + (role != "plant")


def faults_active(s: scn.Scenario) -> bool:
    f = s.faults
    return (frame_faults(s, "plant")[0].any or frame_faults(s, "controller")[0].any
            or f.kill_controller_at >= 0 or f.kill_plant_at >= 0 or (f.stuck_sensor > 0 and f.stuck_at >= 0)
            or f.pause_controller_at >= 0)


def controller_bus_off(s: scn.Scenario) -> tuple[int, int] | None:
    f = s.faults
    return (f.bus_off_at, f.bus_off_at + f.bus_off_ticks) if f.bus_off_node == "controller" and f.bus_off_at >= 0 \
        else None


def plant_fault_config(s: scn.Scenario) -> dict:
    """The plant node's share of the fault plan: its stuck sensor, and (lockstep) the span in which the
    modelled bus lets nothing of the controller through (its bus-off)."""
    f = s.faults
    stuck = (f.stuck_sensor - 1, f.stuck_at, f.stuck_ticks) if f.stuck_sensor > 0 and f.stuck_at >= 0 else None
    return {"stuck_sensor": stuck, "controller_bus_off": controller_bus_off(s)}


def check_bus(s: scn.Scenario) -> None:
    """The bus the scenario names exists in python-can (a plan may run on another machine: what this
    machine has is checked where it runs, by check_bus_here)."""
    import can

    name = s.bus.interface
    valid = ("auto", *sorted(can.VALID_INTERFACES))
    if name not in valid:
        hint = ""
        if Path("/sys/class/net", name).exists() or name.rstrip("0123456789") in ("can", "vcan", "slcan"):
            hint = f" ({name} is a network interface: use bus.interface=socketcan with bus.channel={name})"
        raise scenario_error(s, "bus.interface", f"unknown interface {name!r}{hint}; valid: {', '.join(valid)}")


def check_bus_here(s: scn.Scenario) -> None:
    """A SocketCAN channel the scenario names exists on this machine (ScenarioError saying how to make one)."""
    if s.engine == "can" and s.bus.interface == "socketcan":
        channel = s.bus.channel or "vcan0"
        if not Path("/sys/class/net", channel).exists():
            raise scenario_error(s, "bus.channel" if s.bus.channel else "bus.interface",
                                 f"no network interface {channel!r} on this machine; create a virtual one with: "
                                 f"sudo modprobe vcan && sudo ip link add {channel} type vcan && "
                                 f"sudo ip link set up {channel} (or use bus.interface=auto: udp_multicast "
                                 "where there is no vcan0)")


# -- timing: how often the law is evaluated, and how old the memory it reads is ------------------------

STEP_TOLERANCE = 1e-9  # relative: a step divides a period when their ratio is an integer to this


@dataclass(frozen=True)
class LawTiming:
    """When the law runs. ``sampled``: once per tick, its command held over the tick (the rig's digital
    controller). ``continuous``: every `step` (timing.substep, else plant.h), `per_tick` times a tick, the
    FMU stepped at that step: a continuous-time simulation of the law, converging as the step shrinks. Either
    way the memory the law reads is the one it returned `memory_steps` evaluations ago (MTJ: F(t − Δt_n))."""

    control: str
    step: float
    per_tick: int
    memory_steps: int
    memory_delay: float

    @property
    def continuous(self) -> bool:
        return self.control == "continuous"


def memory_delay(s: scn.Scenario) -> float:
    """Δt_n: timing.memory_delay, or the tick."""
    return s.timing.memory_delay or s.timing.dt


def _whole(ratio: float) -> int | None:
    if not math.isfinite(ratio):
        return None
    n = round(ratio)
    return n if n >= 1 and abs(ratio - n) <= STEP_TOLERANCE * max(1.0, ratio) else None


def law_timing(s: scn.Scenario) -> LawTiming:
    """The law's timing from timing.control, timing.substep (or plant.h) and timing.memory_delay, checked."""
    t = s.timing
    if t.control == "continuous":
        step, key = (t.substep, "timing.substep") if t.substep else (s.plant.h, "plant.h")
        ratio = t.dt / step
        if ratio > MAX_STEPS_PER_TICK + 0.5:
            raise scenario_error(s, key, f"{step:g} s is more than {MAX_STEPS_PER_TICK:,} of the law's steps a tick "
                                         f"(timing.dt = {t.dt:g} s), the most a tick can be split into")
        per_tick = _whole(ratio)
        if per_tick is None:
            what = "timing.substep" if t.substep else "timing.substep = 0 takes plant.h, whose"
            raise scenario_error(s, key, f"{what} {step:g} s does not divide timing.dt = {t.dt:g} s "
                                         "(the law's steps must fall on the ticks)")
    else:
        step, per_tick = t.dt, 1
    delay = memory_delay(s)
    ratio = delay / step
    if ratio > MAX_TICKS + 0.5:  # the law's memories of that span are held, one per step
        raise scenario_error(s, "timing.memory_delay", f"{delay:g} s is more than {MAX_TICKS:,} of the law's steps "
                                                       f"({step:g} s), a memory held for each")
    steps = _whole(ratio)
    if steps is None:
        raise scenario_error(s, "timing.memory_delay", f"{delay:g} s is not a whole number (≥ 1) of the law's step "
                                                       f"{step:g} s ({t.control})")
    fmu_steps = step / s.plant.h
    if fmu_steps > MAX_STEPS_PER_TICK + 0.5:
        raise scenario_error(s, "plant.h", f"{s.plant.h:g} s is more than {MAX_STEPS_PER_TICK:,} of the FMU's RK4 "
                                           f"steps a step of {step:g} s, the most a step can be split into")
    return LawTiming(t.control, step, per_tick, steps, delay)


def bus_wire(s: scn.Scenario) -> Wire:
    """The bit timing of the scenario's bus: ``bus.bitrate``, CAN FD's data phase at ``bus.data_bitrate``."""
    return Wire(s.bus.bitrate, s.bus.data_bitrate if s.bus.fd else None)


def wire(s: scn.Scenario) -> Wire | None:
    """The wire's bit timing with ``bus.timing = "wire"`` (None: the ideal bus)."""
    return bus_wire(s) if s.bus.timing == "wire" else None


def check_wire(s: scn.Scenario, frames: Codec) -> None:
    """What ``bus.timing = "wire"`` cannot be combined with, and a layout whose tick cannot fit its bus."""
    b, t = s.bus, s.timing
    if b.timing != "wire":
        return
    if t.mode != "lockstep":
        raise scenario_error(s, "bus.timing", "wire models the frames' time in a lockstep tick (engine = can or "
                                              "inproc); a realtime run is timed by its transport")
    for bad, key, why in ((t.control != "sampled", "timing.control", "continuous evaluates the law every substep: "
                                                                      "there is no tick's command set on a wire"),
                          (t.delay_ticks > 0, "timing.delay_ticks", "a modelled transport delay in ticks: "
                                                                      "bus.timing = wire models it from the frames")):
        if bad:
            raise scenario_error(s, key, f"cannot be combined with bus.timing = wire: {why}")
    if b.fd and b.data_bitrate < b.bitrate:
        raise scenario_error(s, "bus.data_bitrate", f"{b.data_bitrate} bit/s is below bus.bitrate = {b.bitrate}: "
                                                    "CAN FD's data phase is at least as fast as its arbitration")
    busy = WireModel(frames, bus_wire(s), t.compute, t.dt).tick_bound()
    if busy >= t.dt and not b.spill:
        raise scenario_error(s, "bus.bitrate", f"{b.bitrate} bit/s: one tick's frames take up to {busy * 1e3:.3g} ms "
                                               f"on the wire, {busy / t.dt:.0%} of the {t.dt * 1e3:g} ms tick (bus "
                                               "load ≥ 100 %, worst-case stuffing); give a faster bus.bitrate, "
                                               "bus.fd = true, a longer timing.dt, or bus.spill = true to let the "
                                               "frames spill into the next ticks")


def check_timing(s: scn.Scenario) -> LawTiming:
    """The law's timing, and what the CAN engine (the rig: a controller sampled at dt) cannot do."""
    timing = law_timing(s)
    if s.engine != "inproc" and timing.continuous:
        raise scenario_error(s, "timing.control", "continuous evaluates the law every timing.substep inside a "
                                                  "simulation: in-process only (engine = inproc); the CAN engine "
                                                  "is the rig, sampled at timing.dt")
    if s.engine != "inproc" and timing.memory_steps != 1:
        raise scenario_error(s, "timing.memory_delay", f"{timing.memory_delay:g} s: the controller node keeps the "
                                                       "last tick's memory (memory_delay = timing.dt); other delays "
                                                       "are in-process only (engine = inproc)")
    return timing


# -- the plan ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunPlan:
    """Everything a run needs, checked and built once by :func:`make_plan`: the engines and the nodes only
    read it. The resolved scenario and the plant; the law's timing; the frames (``codec``: a node takes its
    own copy for its costs, :meth:`Codec.for_node`); the controller (``law`` with its robot model,
    ``reference``); the plant's exact kinematics (``truth``: x and e in ticks.csv); the bus; each node's
    configuration (``plant_node``, ``controller_node``, without an output folder: ``dataclasses.replace``
    gives one) and each node's frame-fault rates. What holds per-run state (seeded noise and fault draws, a
    node's authentication with its freshness) is made from these by whoever runs the node."""

    scenario: scn.Scenario
    spec: PlantSpec
    law_timing: LawTiming
    ntask: int
    codec: Codec
    law: ControlLaw
    reference: Trajectory
    truth: RobotModel
    bus: BusConfig
    plant_node: PlantNodeConfig
    controller_node: ControllerNodeConfig
    fault_rates: dict[str, tuple[FrameFaultRates, int]]  # role → (rates, seed) of its sending side

    @property
    def engine(self) -> str:
        return self.scenario.engine

    @property
    def ticks(self) -> int:
        return self.scenario.ticks

    @property
    def dt(self) -> float:
        return self.scenario.timing.dt

    @property
    def law_name(self) -> str:
        return self.scenario.controller.law

    @property
    def has_regulating_factor(self) -> bool:
        return type(self.law).has_regulating_factor

    @property
    def title(self) -> str:
        return f"{Path(self.scenario.source).stem}: {self.law_name.upper()}"


def plant_node_config(s: scn.Scenario, spec: PlantSpec, act: Actuation) -> PlantNodeConfig:
    t = s.timing
    return PlantNodeConfig(fmu=spec.fmu, dt=t.dt, ticks=s.ticks, start_values=start_values(s),
                           q_std=np.array(s.noise.q_std), qd_std=np.array(s.noise.qd_std), seed=s.noise.seed,
                           tau_max=np.array(s.actuators.tau_max), mode=t.mode, rt_wait=t.rt_wait,
                           watchdog_ticks=t.watchdog_ticks, cmd_timeout=t.cmd_timeout,
                           resend_after=t.resend_after, startup_timeout=t.startup_timeout,
                           kill_at=s.faults.kill_plant_at, out=None, quaternions=spec.quaternions,
                           actuation=act, wire=wire(s), compute=t.compute, **plant_fault_config(s))


def controller_node_config(s: scn.Scenario, act: Actuation) -> ControllerNodeConfig:
    t = s.timing
    return ControllerNodeConfig(dt=t.dt, ticks=s.ticks, mode=t.mode, rt_phase=t.rt_phase,
                                stale_timeout=t.stale_timeout, cmd_timeout=t.cmd_timeout,
                                startup_timeout=t.startup_timeout, kill_at=s.faults.kill_controller_at, out=None,
                                actuation=act, bus_off=controller_bus_off(s))


def make_plan(s: scn.Scenario, *, build: bool = True) -> RunPlan:
    """Checks everything the run needs and builds its parts once (bad input shows here, before anything is
    written)."""
    inproc = s.engine == "inproc"
    if inproc and s.timing.mode != "lockstep":
        raise scenario_error(s, "timing.mode", "the in-process engine is lockstep only (realtime is for engine = can)")
    if inproc and faults_active(s):
        raise scenario_error(s, "faults", "faults act on CAN frames: the in-process engine has none "
                                          "(use engine = can)")
    if s.bus.interface == "virtual" and not inproc and (s.faults.kill_controller_at >= 0 or
                                                        s.faults.kill_plant_at >= 0):
        raise scenario_error(s, "faults", "a node crash needs nodes in processes of their own; "
                                          "virtual runs them in this one")
    if s.timing.delay_ticks and not inproc:
        raise scenario_error(s, "timing.delay_ticks", "a modelled transport delay is for engine = inproc; over the "
                                                      "bus, realtime with timing.rt_wait = 0 has one tick of it")
    if s.bus.interface == "virtual" and not inproc and s.faults.pause_controller_at >= 0:
        raise scenario_error(s, "faults.pause_controller_at", "pausing the controller (SIGSTOP) needs it in a "
                                                              "process of its own; virtual runs it in this one")
    if s.faults.bus_off_at >= 0 and not s.faults.bus_off_node:
        raise scenario_error(s, "faults.bus_off_node", "bus_off_at is set: say which node goes bus-off "
                                                       "(plant | controller)")
    if s.security.key_file and s.security.auth == "secoc":
        try:
            secoc.read_key_file(s.security.key_file, s.security.mac)
        except secoc.KeyFileError as exc:
            raise scenario_error(s, "security.key_file", str(exc)) from None
    if s.bus.ideal and not inproc:
        raise scenario_error(s, "bus.ideal", "an ideal channel exists only in the in-process engine")
    if not inproc:
        check_bus(s)
    timing = check_timing(s)
    spec = plant_spec(s, build=build)
    if s.faults.stuck_sensor > spec.nq:
        raise scenario_error(s, "faults.stuck_sensor", f"coordinate {s.faults.stuck_sensor} does not exist: the "
                                                       f"plant has {spec.nq} (1-based; 0: none)")
    act = actuation(s, spec)
    frames = codec(s, spec)
    check_wire(s, frames)
    truth = truth_model(s, spec)
    window = frames.protection.counter_window
    if (s.faults.sensor_delay or s.faults.command_delay) and s.faults.delay_ticks >= window:
        raise scenario_error(s, "faults.delay_ticks", f"{s.faults.delay_ticks} ticks: a set this late carries the "
                                                      f"counter of a recent tick ({s.bus.protection}'s counter "
                                                      f"window is {window} ticks); at most {window - 1}")
    return RunPlan(scenario=s, spec=spec, law_timing=timing, ntask=task_dim(s), codec=frames,
                   law=make_law(s, spec), reference=make_reference(s, spec, truth), truth=truth,
                   bus=bus_config(s), plant_node=plant_node_config(s, spec, act),
                   controller_node=controller_node_config(s, act),
                   fault_rates={role: frame_faults(s, role) for role in ("plant", "controller")})
