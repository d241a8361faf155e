"""From a scenario to the parts of a run: the plant FMU and its MJCF, the controller's law with its own
robot model, the trajectory, the impairments. The one place that knows both sides."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from bridge.impairments import SensorNoise
from controller.law import ControlLaw, LawConfig
from controller.laws import make_law
from controller.robot_model import RobotModel
from controller.trajectory import Trajectory, make_trajectory
from cosim import scenario as scn
from plant_fmu.build import available_models, fmu_path, model_xml
from plant_fmu.model_description import read_interface


@dataclass(frozen=True)
class PlantSpec:
    fmu: Path
    mjcf: Path
    nq: int
    nv: int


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
        names = [v.name for v in md.modelVariables]
        nq = sum(n.startswith("q[") for n in names)
        nv = sum(n.startswith("qd[") for n in names)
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
    return PlantSpec(fmu=fmu, mjcf=mjcf, nq=nq, nv=nv)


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
