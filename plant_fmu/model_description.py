"""The FMU's interface derived from an MJCF model, and its ``modelDescription.xml``.

The value-reference layout is defined here, once (:attr:`ModelInterface.value_references`): h,
q0[1..nq], qd0[1..nv], tau[1..nv], q[1..nq], qd[1..nv]. The builder writes it into the C source's
``mtj_config.h`` (MTJ_VR_*), and ``c/mujoco_fmu.c`` asserts at compile time that it is the layout its
lookups implement. Variables are listed in value-reference order, so a variable's 1-based index is
its value reference + 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import mujoco

# s: the default of the FMU's parameter h, defined here only: the builder writes it into the FMU's
# mtj_config.h (MTJ_DEFAULT_H, what the C source starts every instance with) and render() into
# modelDescription.xml (h's start value); other defaults of h (the scenario schema's) import it.
DEFAULT_H = 1e-3

# SI base-unit exponents of every unit the FMU may declare.
_UNITS = {
    "s": {"s": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
}


@dataclass(frozen=True)
class Coordinate:
    """One entry of qpos or qvel: which joint it belongs to and its unit ("" = dimensionless)."""

    joint: str
    joint_type: str
    label: str
    unit: str
    force_unit: str = ""  # for velocities: the unit of the matching generalised force


@dataclass(frozen=True)
class ModelInterface:
    name: str
    nq: int
    nv: int
    positions: tuple[Coordinate, ...]
    velocities: tuple[Coordinate, ...]
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    # For each position index: the position indices of the same joint (a quaternion's four parts).
    joint_groups: tuple[tuple[int, ...], ...]

    @property
    def value_references(self) -> dict[str, int]:
        """First value reference of each variable group, in order: h, q0, qd0, tau, q, qd (written into
        modelDescription.xml and, as MTJ_VR_<GROUP>, into the C source's mtj_config.h)."""
        vr_q0 = 1
        vr_qd0 = vr_q0 + self.nq
        vr_tau = vr_qd0 + self.nv
        vr_q = vr_tau + self.nv
        vr_qd = vr_q + self.nq
        return {"h": 0, "q0": vr_q0, "qd0": vr_qd0, "tau": vr_tau, "q": vr_q, "qd": vr_qd}


_JOINT_TYPES = {
    mujoco.mjtJoint.mjJNT_FREE: "free",
    mujoco.mjtJoint.mjJNT_BALL: "ball",
    mujoco.mjtJoint.mjJNT_SLIDE: "slide",
    mujoco.mjtJoint.mjJNT_HINGE: "hinge",
}


def _joint_coordinates(kind: str, name: str) -> tuple[list[Coordinate], list[Coordinate]]:
    if kind == "free":
        pos = [Coordinate(name, kind, f"position {a} (world frame)", "m") for a in "xyz"]
        pos += [Coordinate(name, kind, f"orientation quaternion {a}", "") for a in ("w", "x", "y", "z")]
        vel = [Coordinate(name, kind, f"linear velocity {a} (world frame)", "m/s", "N") for a in "xyz"]
        vel += [Coordinate(name, kind, f"angular velocity {a} (body frame)", "rad/s", "N.m") for a in "xyz"]
        return pos, vel
    if kind == "ball":
        pos = [Coordinate(name, kind, f"orientation quaternion {a}", "") for a in ("w", "x", "y", "z")]
        vel = [Coordinate(name, kind, f"angular velocity {a}", "rad/s", "N.m") for a in "xyz"]
        return pos, vel
    if kind == "slide":
        return [Coordinate(name, kind, "position", "m")], [Coordinate(name, kind, "velocity", "m/s", "N")]
    return [Coordinate(name, kind, "angle", "rad")], [Coordinate(name, kind, "angular velocity", "rad/s", "N.m")]


def read_interface(name: str, xml_path: Path) -> ModelInterface:
    """Loads the MJCF with MuJoCo and describes its generalised coordinates and default state.

    The default initial state is the model's first keyframe if it has one, else qpos0 at rest: the same
    rule the C source applies at fmi2Instantiate.
    """
    try:
        m = mujoco.MjModel.from_xml_path(str(xml_path))
    except ValueError as exc:  # MuJoCo reports XML and compile errors as ValueError
        raise ValueError(f"{xml_path}: MuJoCo cannot load the model: {exc}") from exc
    positions: list[Coordinate] = []
    velocities: list[Coordinate] = []
    groups: list[tuple[int, ...]] = []
    for j in range(m.njnt):
        kind = _JOINT_TYPES[mujoco.mjtJoint(m.jnt_type[j])]
        jname = m.joint(j).name or f"joint{j}"
        pos, vel = _joint_coordinates(kind, jname)
        first = len(positions)
        positions += pos
        velocities += vel
        groups += [tuple(range(first, first + len(pos)))] * len(pos)
    if len(positions) != m.nq or len(velocities) != m.nv:
        raise ValueError(f"{xml_path}: unexpected coordinate layout (nq={m.nq}, nv={m.nv})")
    if m.nkey > 0:
        q0, qd0 = tuple(float(v) for v in m.key_qpos[0]), tuple(float(v) for v in m.key_qvel[0])
    else:
        q0, qd0 = tuple(float(v) for v in m.qpos0), (0.0,) * m.nv
    return ModelInterface(name, m.nq, m.nv, tuple(positions), tuple(velocities), q0, qd0, tuple(groups))


def _variable(name: str, vr: int, causality: str, variability: str, description: str, *, unit: str = "",
              start: float | None = None, initial: str | None = None) -> str:
    attrs = f'name={quoteattr(name)} valueReference="{vr}" causality="{causality}" variability="{variability}"'
    if initial:
        attrs += f' initial="{initial}"'
    attrs += f" description={quoteattr(description)}"
    real = "<Real"
    if unit:
        real += f' unit="{unit}"'
    if start is not None:
        real += f' start="{start!r}"'
    return f"    <ScalarVariable {attrs}>\n      {real}/>\n    </ScalarVariable>"


def render(iface: ModelInterface, guid: str, generation_tool: str) -> str:
    """The modelDescription.xml text for `iface` (deterministic: no date, so the FMU is reproducible)."""
    vr = iface.value_references
    variables: list[str] = [
        _variable("h", vr["h"], "parameter", "fixed",
                  "internal step of MuJoCo's RK4 integrator; a communication step H is split into "
                  "ceil(H/h) equal substeps", unit="s", start=DEFAULT_H, initial="exact")
    ]
    for i, (c, v) in enumerate(zip(iface.positions, iface.q0, strict=True), 1):
        variables.append(_variable(f"q0[{i}]", vr["q0"] + i - 1, "parameter", "fixed",
                                   f"initial value of q[{i}]", unit=c.unit, start=v, initial="exact"))
    for i, (c, v) in enumerate(zip(iface.velocities, iface.qd0, strict=True), 1):
        variables.append(_variable(f"qd0[{i}]", vr["qd0"] + i - 1, "parameter", "fixed",
                                   f"initial value of qd[{i}]", unit=c.unit, start=v, initial="exact"))
    for i, c in enumerate(iface.velocities, 1):
        variables.append(_variable(f"tau[{i}]", vr["tau"] + i - 1, "input", "continuous",
                                   f"generalised force along qd[{i}]: joint '{c.joint}' ({c.joint_type}) "
                                   f"{c.label} (MuJoCo qfrc_applied)", unit=c.force_unit, start=0.0))
    for i, c in enumerate(iface.positions, 1):
        variables.append(_variable(f"q[{i}]", vr["q"] + i - 1, "output", "continuous",
                                   f"joint '{c.joint}' ({c.joint_type}) {c.label} (MuJoCo qpos)",
                                   unit=c.unit, initial="calculated"))
    for i, c in enumerate(iface.velocities, 1):
        variables.append(_variable(f"qd[{i}]", vr["qd"] + i - 1, "output", "continuous",
                                   f"joint '{c.joint}' ({c.joint_type}) {c.label} (MuJoCo qvel)",
                                   unit=c.unit, initial="calculated"))

    def index(group: str, i: int) -> int:  # 1-based index in ModelVariables of group[i] (0-based i)
        return vr[group] + i + 1

    outputs = [index("q", i) for i in range(iface.nq)] + [index("qd", i) for i in range(iface.nv)]
    initial = [
        f'      <Unknown index="{index("q", i)}" dependencies="'
        + " ".join(str(index("q0", k)) for k in iface.joint_groups[i]) + '"/>'
        for i in range(iface.nq)
    ] + [f'      <Unknown index="{index("qd", i)}" dependencies="{index("qd0", i)}"/>' for i in range(iface.nv)]

    used = {"s"} | {c.unit for c in iface.positions + iface.velocities} | {c.force_unit for c in iface.velocities}
    units = []
    for u in (u for u in _UNITS if u in used):
        base = " ".join(f'{k}="{e}"' for k, e in _UNITS[u].items())
        units.append(f'    <Unit name="{u}">\n      <BaseUnit {base}/>\n    </Unit>')

    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiModelDescription fmiVersion="2.0"',
        f'  modelName="{iface.name}"',
        f'  guid="{guid}"',
        f"  description={quoteattr(f'MuJoCo model {iface.name} (nq={iface.nq}, nv={iface.nv}) as FMI 2.0 CS')}",
        f"  generationTool={quoteattr(generation_tool)}",
        '  variableNamingConvention="structured"',
        '  numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{iface.name}" needsExecutionTool="false"'
        ' canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"'
        ' maxOutputDerivativeOrder="0" canRunAsynchronuously="false"'
        ' canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true"'
        ' canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false">',
        "  </CoSimulation>",
        "  <UnitDefinitions>",
        *units,
        "  </UnitDefinitions>",
        "  <LogCategories>",
        '    <Category name="logStatusError" description="errors: rejected calls and inputs, MuJoCo errors"/>',
        '    <Category name="logStatusWarning" description="MuJoCo warnings"/>',
        '    <Category name="logCalls" description="lifecycle calls (only with debug logging on)"/>',
        "  </LogCategories>",
        '  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="0.01"/>',
        "  <ModelVariables>",
        *variables,
        "  </ModelVariables>",
        "  <ModelStructure>",
        "    <Outputs>",
        *[f'      <Unknown index="{i}" dependencies=""/>' for i in outputs],
        "    </Outputs>",
        "    <InitialUnknowns>",
        *initial,
        "    </InitialUnknowns>",
        "  </ModelStructure>",
        "</fmiModelDescription>",
        "",
    ])
