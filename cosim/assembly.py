"""From a scenario to the parts of a run: the plant FMU and its MJCF, the controller's law with its own
robot model, the trajectory, the impairments. The one place that knows both sides."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from bridge.bus import BusConfig
from bridge.codec import Codec
from bridge.dbc import Layout, dbc_text
from bridge.impairments import FrameFaultRates, FrameFaults, SensorNoise
from controller.law import ControlLaw, LawConfig
from controller.laws import make_law
from controller.node import ControllerNodeConfig
from controller.robot_model import RobotModel
from controller.trajectory import Trajectory, make_trajectory
from cosim import scenario as scn
from plant_fmu.build import available_models, fmu_path, model_xml
from plant_fmu.model_description import read_interface
from plant_fmu.node import PlantNodeConfig

DEFAULT_TAU_RANGE = 1000.0  # N·m or N: the command frames' range when the actuators have no limit


@dataclass(frozen=True)
class PlantSpec:
    fmu: Path
    mjcf: Path
    nq: int
    nv: int
    units_q: tuple[str, ...] = ()
    units_qd: tuple[str, ...] = ()
    units_tau: tuple[str, ...] = ()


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
        units = tuple(tuple(unit.get(f"{g}[{i}]", "") for i in range(1, n + 1))
                      for g, n in (("q", nq), ("qd", nv), ("tau", nv)))
        if not s.plant.model:
            raise scenario_error(s, "plant.model",
                                 "needed when plant.fmu is an FMU file (the MJCF, for task positions)")
        mjcf = Path(s.plant.model)
    else:
        if name not in available_models():
            raise scenario_error(s, "plant.fmu", f"unknown model {name!r}; valid: {', '.join(available_models())} "
                                         "or a path to an .fmu file")
        mjcf = Path(s.plant.model) if s.plant.model else model_xml(name)
        fmu = fmu_path(name) if build else Path()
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
    return PlantSpec(fmu, mjcf, nq, nv, *units)


def dims(s: scn.Scenario) -> dict[str, int]:
    spec = plant_spec(s, build=False)
    return {"nq": spec.nq, "nv": spec.nv, "ntask": len(s.controller.task_axes)}


def load_scenario(path: str | Path, overrides=()) -> scn.Scenario:
    """Reads, validates (including sizes for the plant) and cross-checks a scenario."""
    s = scn.load(path, overrides, dims=dims)
    c = s.controller
    ntask = len(c.task_axes)
    if any(a not in (0, 1, 2) for a in c.task_axes) or len(set(c.task_axes)) != ntask:
        raise scenario_error(s, "controller.task_axes", f"must be distinct axes among 0, 1, 2; got {c.task_axes}")
    if s.trajectory.kind == "eq31" and ntask != 2:
        raise scenario_error(s, "trajectory.kind", f"eq31 is a planar path: needs 2 task axes, got {ntask}")
    nv = dims(s)["nv"]
    if c.law == "ct" and ntask != nv:
        raise scenario_error(s, "controller.law", f"ct needs as many task axes as joints ({nv}), got {ntask}")
    if s.timing.duration < s.timing.dt:
        raise scenario_error(s, "timing.duration", f"shorter than one tick (dt = {s.timing.dt})")
    return s


def law_config(s: scn.Scenario) -> LawConfig:
    c = s.controller
    return LawConfig(kp=np.array(c.kp), kd=np.array(c.kd), dt=s.timing.dt, k_mode=c.k_mode,
                     e_max=np.array(c.e_max), edot_max=np.array(c.edot_max), mtj_memory=c.mtj_memory,
                     accel_term=c.accel_term, ct_cond_max=c.ct_cond_max)


def controller_mjcf(s: scn.Scenario, spec: PlantSpec) -> Path:
    return Path(s.controller.model) if s.controller.model else spec.mjcf


def make_controller(s: scn.Scenario, spec: PlantSpec) -> tuple[ControlLaw, Trajectory]:
    c = s.controller
    try:
        model = RobotModel(controller_mjcf(s, spec), site=c.site, task_axes=tuple(c.task_axes),
                           mass_error=c.model_error)
    except ValueError as exc:
        raise scenario_error(s, "controller.site" if "site" in str(exc) else "controller.model", str(exc)) from None
    trajectory = (make_trajectory("eq31", omega=s.trajectory.omega) if s.trajectory.kind == "eq31"
                  else make_trajectory("hold", point=tuple(s.trajectory.point)))
    return make_law(c.law, model, law_config(s)), trajectory


def truth_model(s: scn.Scenario, spec: PlantSpec) -> RobotModel:
    """The plant's own kinematics, exact: where the task point really is (for x and e in ticks.csv)."""
    return RobotModel(spec.mjcf, site=s.controller.site, task_axes=tuple(s.controller.task_axes))


def sensor_noise(s: scn.Scenario) -> SensorNoise:
    return SensorNoise(np.array(s.noise.q_std), np.array(s.noise.qd_std), s.noise.seed)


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
        if math.isfinite(s.actuators.tau_max[i]) and tau_range[-1] < s.actuators.tau_max[i]:
            raise scenario_error(s, "bus.tau_range", f"range {tau_range[-1]:g} of tau{i + 1} is below its "
                                                     f"actuator limit {s.actuators.tau_max[i]:g}")
    layout = Layout(spec.nq, spec.nv, s.bus.fd, tuple(tau_range))
    return Codec(layout, dbc_text(layout, list(spec.units_q), list(spec.units_qd), list(spec.units_tau)))


def plant_node_config(s: scn.Scenario, spec: PlantSpec, out: Path | None) -> PlantNodeConfig:
    return PlantNodeConfig(fmu=spec.fmu, dt=s.timing.dt, ticks=s.ticks, start_values=start_values(s),
                           q_std=np.array(s.noise.q_std), qd_std=np.array(s.noise.qd_std), seed=s.noise.seed,
                           tau_max=np.array(s.actuators.tau_max), mode=s.timing.mode, rt_wait=s.timing.rt_wait,
                           watchdog_ticks=s.timing.watchdog_ticks, cmd_timeout=s.timing.cmd_timeout,
                           startup_timeout=s.timing.startup_timeout, kill_at=s.faults.kill_plant_at, out=out)


def controller_node_config(s: scn.Scenario, out: Path | None) -> ControllerNodeConfig:
    return ControllerNodeConfig(dt=s.timing.dt, ticks=s.ticks, mode=s.timing.mode, rt_phase=s.timing.rt_phase,
                                stale_timeout=s.timing.stale_timeout, startup_timeout=s.timing.startup_timeout,
                                kill_at=s.faults.kill_controller_at, out=out)


def frame_faults(s: scn.Scenario, role: str) -> FrameFaults:
    """The fault injector of one node's sending side: the plant's sensor frames or the controller's commands."""
    f = s.faults
    prefix = "sensor" if role == "plant" else "command"
    rates = FrameFaultRates(*(getattr(f, f"{prefix}_{k}") for k in ("corrupt", "drop", "duplicate", "replay")))
    return FrameFaults(rates, f.seed * 2 + (role != "plant"))


def faults_active(s: scn.Scenario) -> bool:
    f = s.faults
    return (frame_faults(s, "plant").rates.any or frame_faults(s, "controller").rates.any
            or f.kill_controller_at >= 0 or f.kill_plant_at >= 0)
