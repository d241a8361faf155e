"""Scenarios: TOML files of sections and keys (the contract names of docs/architecture.md), ``--set``
overrides, the resolved JSON form (``scenario.json``), and validation that names the file, the key and
the reason.

Each section is a dataclass; a field's metadata (:func:`bridge.params.param`) says what a valid value
is (type, choices, bounds, unit, and for vectors whose length follows the plant — ``nq``, ``nv`` or the
task dimension — that rule). A vector key also takes a single number, meaning the same value on every
axis. The schema is derived from the registries: ``[controller]`` holds the common keys and every
registered law's own (``controller.law`` chooses among them), ``[trajectory]`` every trajectory kind's,
``bus.protection`` the registered frame protections. ``engine`` is a top-level key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
import threading
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bridge.actuation import BASE_FRAMES
from bridge.errors import BadInput
from bridge.framelog import FOREIGN_LOG_LIMIT, FOREIGN_MAX
from bridge.params import param, params_of
from bridge.protection import DEFAULT as DEFAULT_PROTECTION
from bridge.protection import PROTECTIONS
from controller.law import DT, ControlLaw
from controller.laws import LAWS
from controller.task import TASK_BLOCKS
from controller.trajectory import TRAJECTORIES
from mtjsim import scenarios
from plant_fmu.model_description import DEFAULT_H

ENGINES = ("can", "inproc")
CONTROL_READINGS = ("sampled", "continuous")  # timing.control: how often the law is evaluated


class ScenarioError(BadInput, ValueError):
    """A scenario value is wrong: the message names the source (file or --set), the key and why."""

    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: {key}: {reason}" if key else f"{source}: {reason}")


_key = param  # the scenario's own keys are declared like every component's (bridge.params)
INF = math.inf
MAX_WAIT_S = threading.TIMEOUT_MAX  # a wait in wall seconds (the timeouts) at most: the longest the platform can
# give a wait (≈ 292 years; beyond it a node's first wait raises OverflowError)


@dataclass
class Plant:
    fmu: str = _key("two_link", "str", doc="model name in plant_fmu/models, or a path to an .fmu file")
    model: str = _key("", "str", doc="MJCF of the plant (for the true task position; default: the model's)")
    q0: list = _key([], "floats", size="nq", doc="initial q (default: the FMU's, the paper's state)")
    qd0: list = _key([], "floats", size="nv", doc="initial q̇ (default: the FMU's)")
    h: float = _key(DEFAULT_H, "float", low=0.0, low_open=True, unit="s", doc="the FMU's internal RK4 step")
    edits: list = _key([], "strs", doc="a variant of the model: edits 'BODY [inertial|geom|site] ATTR=VALUE ...' "
                                       "(e.g. 'arm1_link4 inertial mass=8', 'arm1_link4 length=0.7'; see "
                                       "plant_fmu/edits.py); the plant's FMU and MJCF, and the controller's "
                                       "default model, are the edited one")


@dataclass
class Controller:
    """``[controller]``: the keys every law shares, declared here (a type checker sees them); each registered
    law's own keys (its ``Options``) are added to the section as registered (:data:`SECTIONS`), read by
    :meth:`Scenario.law_options`."""

    law: str = _key("mtj", "str", choices=LAWS, doc="the control law")
    kp: list = _key([30.0], "floats", size="ntask", low=0.0, doc="diag(Kp), task stiffness")
    kd: list = _key([60.0], "floats", size="ntask", low=0.0, doc="diag(Kd), task damping")
    model_error: float = _key(0.0, "float", low=-1.0, low_open=True,
                              doc="the controller's model: every body's mass and inertia × (1 + model_error)")
    model: str = _key("", "str", doc="MJCF the controller knows (default: the plant's)")
    site: str = _key("end_effector", "str", doc="MuJoCo site of the task point")
    task_axes: list = _key([0, 1], "ints", doc="world axes of the task vector (0 = x, 1 = y, 2 = z)")
    task: str = _key("", "str", doc="the task vector as blocks, e.g. 'position base; attitude base; angle ee1 "
                                    "arm1_link1 y' (kinds: " + ", ".join(TASK_BLOCKS) + "; see controller/task.py); "
                                    "empty: controller.site along controller.task_axes")


@dataclass
class Trajectory:
    """``[trajectory]``: ``kind``, declared here; each registered kind's own keys are added as registered."""

    kind: str = _key("eq31", "str", choices=TRAJECTORIES, doc="the reference trajectory")


def _section(name: str, base: type, components: list[type]) -> type:
    """A section dataclass: `base`'s keys, then every component's own (declared once, or alike)."""
    fields_: list[tuple[str, Any, Any]] = []  # (name, type or its annotation's text, dataclasses.field)
    seen: dict[str, dataclasses.Field] = {f.name: f for f in dataclasses.fields(base)}
    for options in components:
        for f in params_of(options):
            if f.name in seen:
                if seen[f.name].metadata != f.metadata:
                    raise TypeError(f"{name}.{f.name} is declared twice, differently ({options.__name__})")
                continue
            seen[f.name] = f
            fields_.append((f.name, f.type, dataclasses.field(default=f.default, default_factory=f.default_factory,
                                                              metadata=f.metadata)))
    cls = dataclasses.make_dataclass(name, fields_, bases=(base,))
    cls.__module__ = __name__  # found again by name (pickle): the module's __getattr__ builds it
    return cls


# the sections whose keys follow a registry: (the dataclass's name, its base, the registry)
_REGISTERED: dict[str, tuple[str, type, Mapping[str, Any]]] = {
    "controller": ("ControllerSection", Controller, LAWS),
               "trajectory": ("TrajectorySection", Trajectory, TRAJECTORIES)}
_built: dict[tuple, type] = {}


def registered_section(section: str) -> type:
    """The dataclass of a registry's section as the registry is now: a law or trajectory kind registered at
    any time brings its keys (built once per state of the registry)."""
    name, base, registry = _REGISTERED[section]
    key = (section, tuple((k, id(v.Options)) for k, v in registry.items()))
    if key not in _built:
        _built[key] = _section(name, base, [v.Options for v in registry.values()])
    return _built[key]


def __getattr__(name: str) -> type:
    for section, (cls_name, _, _) in _REGISTERED.items():
        if name == cls_name:
            return registered_section(section)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class Timing:
    dt: float = _key(DT, "float", low=0.0, low_open=True, unit="s", doc="control period")
    duration: float = _key(10.0, "float", low=0.0, low_open=True, unit="s", doc="simulated time")
    mode: str = _key("lockstep", "str", choices=("lockstep", "realtime"))
    watchdog_ticks: int = _key(5, "int", low=1.0, doc="ticks without a valid command before zero torque")
    cmd_timeout: float = _key(20.0, "float", low=0.0, low_open=True, high=MAX_WAIT_S, unit="s",
                              doc="lockstep: wall seconds either node waits for its peer's answer to one tick "
                                  "before the run fails (a slow peer costs time, never a stale step)")
    resend_after: float = _key(0.05, "float", low=0.0, low_open=True, high=MAX_WAIT_S, unit="s",
                               doc="lockstep: wall seconds before the plant sends an unanswered tick again "
                                   "(doubling up to 0.5 s): recovers frames the transport lost")
    stale_timeout: float = _key(1.0, "float", low=0.0, low_open=True, high=MAX_WAIT_S,
                                doc="wall seconds without sensor frames before the controller stops")
    startup_timeout: float = _key(60.0, "float", low=0.0, low_open=True, high=MAX_WAIT_S,
                                  doc="wall seconds for both nodes to report ready")
    rt_wait: float = _key(0.5, "float", low=0.0, high=1.0, doc="realtime: fraction of dt the plant waits for the "
                                                      "answer to its tick (0: apply the newest, one tick late)")
    delay_ticks: int = _key(0, "int", low=0.0, unit="ticks",
                            doc="engine = inproc: the command computed at tick n is applied from tick n + delay_ticks "
                                "(transport delay, as a realtime rig with rt_wait = 0 has one tick of it)")
    strict: bool = _key(False, "bool", doc="a degraded run (realtime: deadline misses, late commands, a watchdog "
                                           "trip; any: an incomplete CAN log; continuous: not converged in its "
                                           "substep) fails (exit 1) instead of a warning")
    rt_phase: float = _key(0.25, "float", low=0.0, high=1.0,
                           doc="realtime: the controller's ticks, as a fraction of dt after the plant's")
    control: str = _key("sampled", "str", choices=CONTROL_READINGS,
                        doc="sampled: the law runs once per dt, its command held over the tick (a digital "
                            "controller, the rig); continuous (engine = inproc only): the law is evaluated every "
                            "timing.substep, as in a continuous-time simulation, ticks.csv still one row per dt")
    memory_delay: float = _key(0.0, "float", low=0.0, unit="s",
                               doc="Δt_n, the age of the memory the law reads (MTJ: F(t − Δt_n)); 0: timing.dt. "
                                   "A multiple of the law's step (dt, or substep when continuous); other than dt "
                                   "in the in-process engine only")
    substep: float = _key(0.0, "float", low=0.0, unit="s",
                          doc="continuous: the step at which the law is evaluated and the FMU stepped (0: plant.h); "
                              "divides dt. Ignored when sampled")
    substep_check: bool = _key(True, "bool",
                               doc="continuous: after the run, the same plan once more at half the substep (in "
                                   "process, no plots, into convergence/h…ms/ in the run's folder); energy, RMS "
                                   "errors and the largest peak torque compared (summary.json convergence); not "
                                   "converged: a warning naming both figures, and the run is degraded (--strict: "
                                   "exit 1). false: no second run (for a caller that runs its own ladder of "
                                   "substeps). Ignored when sampled")
    compute: float = _key(2e-4, "float", low=0.0, unit="s",
                          doc="bus.timing = wire: the controller's modelled time from the arrival of a tick's sensor "
                              "set to its command set's queueing (a constant, never a measured time: runs must not "
                              "differ; the law's measured cost is in the summary beside it)")


@dataclass
class Bus:
    interface: str = _key("auto", "str", doc="auto | virtual | udp_multicast | socketcan | <any python-can interface>")
    channel: str = _key("", "str", doc="vcan0, an ff11:: group, … (default: chosen per run)")
    port: int = _key(0, "int", low=0.0, high=65535.0, doc="udp_multicast port (0: chosen per run)")
    bitrate: int = _key(1_000_000, "int", low=0.0, low_open=True,
                        doc="nominal (arbitration) bitrate, bit/s: the bus load, and the frames' time with bus.timing "
                            "= wire")
    data_bitrate: int = _key(2_000_000, "int", low=0.0, low_open=True,
                             doc="CAN FD's data-phase bitrate, bit/s (the rig's FD frames switch to it), at least "
                                 "bus.bitrate; classical CAN ignores it")
    timing: str = _key("ideal", "str", choices=("ideal", "wire"),
                       doc="ideal: a lockstep tick's command acts from t_n, as if the frames took no time; wire: "
                           "each frame takes its bit time at bus.bitrate (stuffing included, arbitration by ID), "
                           "the controller timing.compute, and the command acts from its last frame's arrival "
                           "(the FMU's step split there); lockstep and in process alike (docs/bus-timing.md)")
    spill: bool = _key(False, "bool",
                       doc="bus.timing = wire: a layout whose tick's frames cannot fit the tick at bus.bitrate runs, "
                           "its frames spilling into the next ticks (else it is refused)")
    fd: bool = _key(False, "bool", doc="CAN FD frames (more per frame)")
    tau_range: list = _key([0.0], "floats", size="nv", low=0.0,
                           doc="command frame range ±tau_range (0: twice actuators.tau_max, or 1000)")
    options: dict = _key({}, "table", doc="extra keyword arguments for a python-can interface")
    log: str = _key("blf", "str", choices=("blf", "asc", "log", "mf4", "trc", "csv"), doc="CAN log format")
    ideal: bool = _key(False, "bool", doc="engine = inproc only: no quantisation or range limits (an ideal channel)")
    protection: str = _key(DEFAULT_PROTECTION, "str", choices=PROTECTIONS,
                           doc="frame protection: " + "; ".join(f"{k}: {v.description}"
                                                                for k, v in PROTECTIONS.items()))
    poll_us: float = _key(1000.0, "float", low=0.0, unit="µs",
                          doc="how long a node polls the bus (yielding the CPU between polls) before it sleeps "
                              "waiting for a frame: an answer within it costs no wake-up; never while other tasks "
                              "wait for a CPU (Linux CPU pressure; nor where the kernel does not report it). 0: "
                              "always sleep; the virtual bus never polls, its nodes are threads of one process")
    foreign_log_max: int = _key(FOREIGN_MAX, "int", low=0.0, high=FOREIGN_LOG_LIMIT, unit="frames",
                                doc="third-party frames each node writes to the CAN log at most (frames on IDs outside "
                                    "the DBC, frames on the run's IDs that never verified); beyond it they are "
                                    "counted (summary frames_not_logged) and the log is marked incomplete: a flood "
                                    "grows neither memory nor the output folder past it (docs/security.md)")
    rx_loss: float = _key(0.0, "float", low=0.0, high=0.9,
                          doc="testing: share of received datagrams each node's transport discards below the codec "
                              "(a lossy transport; lockstep recovers them)")


@dataclass
class Noise:
    q_std: list = _key([0.0], "floats", size="nq", low=0.0, doc="σ of position noise, rad or m")
    qd_std: list = _key([0.0], "floats", size="nv", low=0.0, doc="σ of velocity noise, rad/s or m/s")
    seed: int = _key(0, "int", low=0.0)


@dataclass
class Actuators:
    tau_max: list = _key([INF], "floats", size="nv", low=0.0, low_open=True, inf=True,
                         doc="saturation, N·m or N (inf: none)")
    base_frame: str = _key("world", "str", choices=BASE_FRAMES,
                           doc="a free joint's force commands tau1..3: world (the FMU's generalised force) or body "
                               "(thrusters fixed to the base: saturated per body axis, rotated by the attitude)")


def _rate(what: str) -> Any:
    return _key(0.0, "float", low=0.0, high=1.0, doc=f"probability per frame: {what}")


@dataclass
class Faults:
    """Seeded fault injection on the CAN path (not in the in-process loop, which has no frames)."""

    seed: int = _key(0, "int", low=0.0)
    sensor_corrupt: float = _rate("flip a bit of a SYNC/sensor frame")
    sensor_drop: float = _rate("drop a SYNC/sensor frame")
    sensor_duplicate: float = _rate("send a SYNC/sensor frame twice")
    sensor_replay: float = _rate("send an 8-tick-old SYNC/sensor frame again")
    command_corrupt: float = _rate("flip a bit of a command frame")
    command_drop: float = _rate("drop a command frame")
    command_duplicate: float = _rate("send a command frame twice")
    command_replay: float = _rate("send an 8-tick-old command frame again")
    kill_controller_at: int = _key(-1, "int", low=-1.0, doc="tick at which the controller node crashes (SIGKILL)")
    kill_plant_at: int = _key(-1, "int", low=-1.0, doc="tick at which the plant node crashes (SIGKILL)")
    sensor_burst: float = _key(0.0, "float", low=0.0, high=1.0,
                               doc="probability per tick that a burst of lost SYNC/sensor sets starts")
    command_burst: float = _key(0.0, "float", low=0.0, high=1.0,
                                doc="probability per tick that a burst of lost command sets starts")
    burst_ticks: int = _key(5, "int", low=1.0, doc="ticks a burst of drops lasts")
    sensor_delay: float = _key(0.0, "float", low=0.0, high=1.0,
                               doc="probability per tick that its SYNC/sensor set arrives delay_ticks late")
    command_delay: float = _key(0.0, "float", low=0.0, high=1.0,
                                doc="probability per tick that its command set arrives delay_ticks late")
    delay_ticks: int = _key(2, "int", low=1.0, high=7.0,
                            doc="how late a delayed set arrives, ticks (below the protection's counter window: "
                                "E2E's 8, so ≤ 7; its counter must not pass for a recent one)")
    sensor_reorder: float = _key(0.0, "float", low=0.0, high=1.0,
                                 doc="probability per tick that its SYNC/sensor frames go out in reverse order")
    command_reorder: float = _key(0.0, "float", low=0.0, high=1.0,
                                  doc="probability per tick that its command frames go out in reverse order")
    bus_off_node: str = _key("", "str", choices=("", "plant", "controller"),
                             doc="the node whose CAN controller goes bus-off (sends nothing) for a span")
    bus_off_at: int = _key(-1, "int", low=-1.0, doc="tick at which the bus-off starts")
    bus_off_ticks: int = _key(20, "int", low=1.0, doc="ticks the bus-off lasts")
    stuck_sensor: int = _key(0, "int", low=0.0, doc="coordinate (1-based) whose reading (q and q̇) freezes; 0: none")
    stuck_at: int = _key(-1, "int", low=-1.0, doc="tick at which that reading freezes at its value")
    stuck_ticks: int = _key(0, "int", low=0.0, doc="ticks it stays frozen (0: to the end)")
    pause_controller_at: int = _key(-1, "int", low=-1.0,
                                    doc="tick at which the controller process is paused (SIGSTOP)")
    pause_s: float = _key(1.0, "float", low=0.0, low_open=True, high=MAX_WAIT_S, unit="s",
                          doc="wall seconds until it is resumed (SIGCONT)")


@dataclass
class Security:
    """SecOC-style authentication of the frames (bridge.secoc); the threat model is docs/security.md."""

    auth: str = _key("secoc", "str", choices=("secoc", "none"),
                     doc="secoc: a truncated MAC and a freshness value on every protected frame; none: off")
    key_file: str = _key("", "str", doc="the shared key (hex, mode 0600; default: $MTJSIM_KEY_FILE, else mtjsim run "
                                        "makes an ephemeral one per run; mtjsim key FILE makes one)")
    scope: str = _key("all", "str", choices=("all", "commands"),
                      doc="all: both directions; commands: the frames that move the plant (commands, the "
                          "controller's heartbeat)")
    mac: str = _key("aes-cmac", "str", choices=("aes-cmac", "hmac-sha256"), doc="the MAC (truncated to 40 bits)")


@dataclass
class Metrics:
    t_settle: float = _key(2.0, "float", low=0.0, doc="steady-state metrics over t ≥ t_settle, s")


class _Sections(Mapping[str, type]):
    """Section name → its dataclass, in the scenario's order; the registries' sections as registered now."""

    FIXED: ClassVar[dict[str, type | None]] = {
        "plant": Plant, "controller": None, "trajectory": None, "timing": Timing, "bus": Bus, "noise": Noise,
        "actuators": Actuators, "faults": Faults, "metrics": Metrics, "security": Security,
    }

    def __getitem__(self, name: str) -> type:
        cls = self.FIXED[name]
        return registered_section(name) if cls is None else cls

    def __iter__(self) -> Iterator[str]:
        return iter(self.FIXED)

    def __len__(self) -> int:
        return len(self.FIXED)


SECTIONS: Mapping[str, type] = _Sections()


@dataclass
class Scenario:
    source: str
    engine: str = "can"
    description: str = ""
    plant: Plant = field(default_factory=Plant)
    controller: Controller = field(default_factory=lambda: registered_section("controller")())
    trajectory: Trajectory = field(default_factory=lambda: registered_section("trajectory")())
    timing: Timing = field(default_factory=Timing)
    bus: Bus = field(default_factory=Bus)
    noise: Noise = field(default_factory=Noise)
    actuators: Actuators = field(default_factory=Actuators)
    faults: Faults = field(default_factory=Faults)
    metrics: Metrics = field(default_factory=Metrics)
    overrides: list[str] = field(default_factory=list)
    security: Security = field(default_factory=Security)
    warnings: list[str] = field(default_factory=list)  # said on stderr by the CLI; not part of the scenario

    @property
    def ticks(self) -> int:
        return round(self.timing.duration / self.timing.dt)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario (``scenario.json``): the top-level keys and every section."""
        sections = {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}
        return {"engine": self.engine, "description": self.description, **sections}

    def law_options(self, law_cls: type[ControlLaw]) -> Any:
        """The law's own options, from ``[controller]``."""
        keys = params_of(law_cls.Options)
        return law_cls.Options(**{f.name: _frozen(getattr(self.controller, f.name)) for f in keys})

    def trajectory_options(self, kind_options: type) -> Any:
        return kind_options(**{f.name: _frozen(getattr(self.trajectory, f.name)) for f in params_of(kind_options)})


TOP_LEVEL = {"engine": _key("can", "str", choices=ENGINES, doc="can: two nodes over a bus; inproc: the "
                                                            "in-process reference loop, no bus"),
             "description": _key("", "str", doc="one line on what the scenario is (mtjsim scenarios lists it)")}


def _frozen(value: Any) -> Any:
    return list(value) if isinstance(value, list) else value


# -- reading ---------------------------------------------------------------------------------------

_BARE_WORD = re.compile(r"^[A-Za-z_./~][A-Za-z0-9_.:/+~-]*$")  # a word, a name, a path


def parse_override(text: str) -> tuple[str, Any]:
    """``key=value`` with value a TOML literal; a bare word is a string."""
    source = f"--set {text}"
    if "=" not in text:
        raise ScenarioError(source, "", "expected key=value")
    key, raw = (s.strip() for s in text.split("=", 1))
    if not key:
        raise ScenarioError(source, "", "expected key=value")
    try:
        return key, tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.match(raw) and raw.lower() not in {"true", "false"}:
            return key, raw
        raise ScenarioError(source, key, f"{raw!r} is not a TOML value (quote strings with spaces)") from None


def toml_literal(value: Any) -> str:
    """`value` as the TOML literal that ``--set`` (:func:`parse_override`) reads back to the same value,
    floats exactly (a sweep's points, the API's ``set={key: value}``); TypeError for what has none."""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: the same escapes
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {toml_literal(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML literal for {value!r}")


def overrides_of(values: dict[str, Any] | Sequence[str] | None) -> list[str]:
    """``--set`` texts from a mapping of dotted keys to values (or texts as they are)."""
    if values is None:
        return []
    if isinstance(values, dict):
        out = []
        for key, value in values.items():
            try:
                out.append(f"{key}={toml_literal(value)}")
            except TypeError:
                raise ScenarioError(f"set={{{key!r}: ...}}", key, f"{value!r} ({type(value).__name__}) is not a "
                                    "scenario value (a number, string, bool, list or table)") from None
        return out
    if isinstance(values, str):
        return [values]
    return list(values)


def load(path: str | Path, overrides: Sequence[str] = (), dims: Callable[[Scenario], dict[str, int]] | None = None,
         ) -> Scenario:
    """Reads and validates a scenario file, then applies ``--set`` overrides (validated the same way).

    `dims(scenario)` gives the sizes the vector keys must have (nq, nv, ntask); without it, lengths are
    not checked.
    """
    path = Path(path)
    source = str(path)
    resolved = path.suffix == ".json"
    try:
        text = path.read_text()
        raw = json.loads(text) if resolved else tomllib.loads(text)
    except FileNotFoundError:
        raise ScenarioError(source, "", "no such file, and no shipped scenario of that name (shipped: "
                                        f"{', '.join(scenarios.shipped())})") from None
    except IsADirectoryError:
        raise ScenarioError(source, "", "is a directory, not a scenario file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"not valid TOML: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ScenarioError(source, "", f"not valid JSON (a resolved scenario.json): {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(source, "", f"cannot read: {exc}") from None
    return from_raw(raw, source, path.parent, overrides, dims)


def from_raw(raw: Any, source: str, base: Path, overrides: Sequence[str] = (),
             dims: Callable[[Scenario], dict[str, int]] | None = None) -> Scenario:
    """A scenario from its sections as read (a TOML file's tables, a resolved scenario's dict), validated as
    :func:`load` does; `source` names it in errors, relative paths in it are relative to `base`."""
    if not isinstance(raw, dict):
        raise ScenarioError(source, "", "expected a table of sections")
    scenario = Scenario(source=source, overrides=list(overrides))
    for section, values in raw.items():
        if section in TOP_LEVEL:
            _assign(scenario, source, section, values)
            continue
        if not isinstance(values, dict):
            if section in SECTIONS:
                raise ScenarioError(source, section, f"expected a [{section}] table of keys")
            valid = ", ".join([*TOP_LEVEL, *SECTIONS])
            raise ScenarioError(source, section, f"unknown key {section!r}; valid: {valid}")
        for key, value in values.items():
            _assign(scenario, source, f"{section}.{key}", value)
    for text in overrides:
        key, value = parse_override(text)
        _assign(scenario, f"--set {text}", key, value)
    _resolve_paths(scenario, base)
    if dims is not None:
        check_sizes(scenario, dims(scenario))
    return scenario


def _resolve_paths(scenario: Scenario, base: Path) -> None:
    """A path in the scenario is relative to the scenario file."""
    for obj, name in ((scenario.plant, "fmu"), (scenario.plant, "model"), (scenario.controller, "model")):
        value = getattr(obj, name)
        if value and ("/" in value or value.endswith((".fmu", ".xml"))) and not Path(value).is_absolute():
            setattr(obj, name, str((base / value).resolve()))


def _field(source: str, dotted: str) -> tuple[str, dataclasses.Field]:
    section, _, key = dotted.partition(".")
    if not key and section in TOP_LEVEL:
        return "", TOP_LEVEL[section]
    if section not in SECTIONS:
        raise ScenarioError(source, dotted, f"unknown section {section!r}; valid: {', '.join(SECTIONS)}")
    fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
    if key not in fields:
        raise ScenarioError(source, dotted, f"unknown key {key!r} in [{section}]; valid: {', '.join(fields)}")
    return section, fields[key]


def _assign(scenario: Scenario, source: str, dotted: str, value: Any) -> None:
    if dotted == "bus.interface" and value == "inproc":
        raise ScenarioError(source, dotted, "inproc is an engine, not a bus: use engine = \"inproc\" "
                                            "(--set engine=inproc)")
    section, f = _field(source, dotted)
    if not section:
        setattr(scenario, dotted, _coerce(source, dotted, f.metadata, value))
        return
    setattr(getattr(scenario, section), f.name, _coerce(source, dotted, f.metadata, value))


def _coerce(source: str, key: str, meta: Mapping, value: Any) -> Any:
    kind = meta["kind"]

    def bad(reason: str) -> ScenarioError:
        return ScenarioError(source, key, reason)

    def number(v: Any, integer: bool) -> float | int:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise bad(f"expected {'an integer' if integer else 'a number'}, got {v!r}")
        if integer and not isinstance(v, int):
            raise bad(f"expected an integer, got {v!r}")
        if isinstance(v, float) and math.isnan(v):
            raise bad("NaN is not a valid value")
        if isinstance(v, int) and not integer and abs(v) > sys.float_info.max:
            raise bad(f"{v} is beyond the largest number ({sys.float_info.max:g})")
        if isinstance(v, float) and math.isinf(v) and not (meta.get("inf") and v > 0):
            raise bad(f"must be finite, got {v!r}" + (" (a number above 1.8e308 is inf)" if v > 0 else ""))
        low = meta["low"]
        if low is not None and (v < low or (meta["low_open"] and v == low)):
            raise bad(f"must be {'>' if meta['low_open'] else '≥'} {low:g}, got {v!r}")
        if meta["high"] is not None and v > meta["high"]:
            raise bad(f"must be ≤ {meta['high']:g}, got {v!r}")
        return v if integer else float(v)

    if kind == "str":
        if not isinstance(value, str):
            raise bad(f"expected a string, got {value!r}")
        if meta["choices"] and value not in meta["choices"]:
            raise bad(f"{value!r} is not one of {', '.join(meta['choices'])}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise bad(f"expected true or false, got {value!r}")
        return value
    if kind in ("float", "int"):
        return number(value, kind == "int")
    if kind == "strs":
        items = value if isinstance(value, list) else [value]  # a single string: a list of one
        if not all(isinstance(v, str) for v in items):
            raise bad(f"expected a list of strings, got {value!r}")
        return list(items)
    if kind == "table":
        if not isinstance(value, dict):
            raise bad(f"expected a table (e.g. {{ key = value }}), got {value!r}")
        return dict(value)
    items = value if isinstance(value, list) else [value]  # a single number: every axis
    if not items and kind == "ints":
        raise bad("needs at least one value")
    return [number(v, kind == "ints") for v in items]


def check_sizes(scenario: Scenario, dims: dict[str, int]) -> None:
    """Vectors must have one value per coordinate (or a single value, spread over all)."""
    for section in SECTIONS:
        obj = getattr(scenario, section)
        for f in dataclasses.fields(obj):
            size = f.metadata.get("size")
            value = getattr(obj, f.name)
            if not size or not isinstance(value, list) or not value:
                continue
            n = dims[size]
            if len(value) == 1 and n != 1:
                value = value * n
                setattr(obj, f.name, value)
            if len(value) != n:
                what = {"nq": "generalised coordinate", "nv": "generalised velocity", "ntask": "task axis"}[size]
                raise ScenarioError(source_of(scenario, f"{section}.{f.name}"), f"{section}.{f.name}",
                                    f"needs {n} value{'s' if n != 1 else ''} (one per {what}) or one for all, "
                                    f"got {len(value)}")


def source_of(scenario: Scenario, key: str) -> str:
    for text in reversed(scenario.overrides):
        if text.split("=", 1)[0].strip() == key:
            return f"--set {text}"
    return scenario.source


def schema() -> list[dict[str, Any]]:
    """Every key, in order: name, kind, default, unit, choices, size rule, doc (for --help and the docs)."""
    rows = [{"key": name, **_describe(f)} for name, f in TOP_LEVEL.items()]
    for section, cls in SECTIONS.items():
        rows += [{"key": f"{section}.{f.name}", **_describe(f)} for f in dataclasses.fields(cls)]
    return rows


def _describe(f: dataclasses.Field) -> dict[str, Any]:
    m = f.metadata
    default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
    return {"kind": m["kind"], "default": default, "unit": m.get("unit", ""), "choices": list(m["choices"]),
            "size": m["size"], "doc": m["doc"]}


def keys_markdown() -> str:
    """The keys as a Markdown table (mtjsim/scenarios/README.md's, between its ``keys`` markers)."""
    from mtjsim.engine.report import fmt_value, md_row

    lines = ["| key | kind | default | unit | meaning |", "|---|---|---|---|---|"]
    for r in schema():
        kind = r["kind"] + (f" ({'/'.join(r['choices'])})" if r["choices"] else "") + \
            (f", one per {r['size']}" if r["size"] else "")
        default = r["default"]
        shown = "–" if default in ("", [], {}) else (f"`{default}`" if isinstance(default, str)
                                                      else fmt_value(default))
        lines.append(md_row([f"`{r['key']}`", kind, shown, r["unit"] or "–", r["doc"]]))
    return "\n".join(lines) + "\n"


def keys_text() -> str:
    """The keys as a plain-text list."""
    lines = []
    for r in schema():
        default = r["default"]
        shown = "" if default in ("", [], {}) else f" = {default!r}"
        extra = []
        if r["choices"]:
            extra.append("|".join(r["choices"]))
        if r["size"]:
            extra.append(f"one per {r['size']}")
        if r["unit"]:
            extra.append(r["unit"])
        lines.append(f"  {r['key']}{shown}  ({', '.join([r['kind'], *extra])}) {r['doc']}".rstrip())
    return "\n".join(lines)
