"""Plant variants (plant.edits, plant_fmu/edits.py): the edited model is what the FMU steps, what the true task
positions come from and what the controller knows; an unedited scenario is today's, bit for bit; a bad edit is
bad input naming the key, the edit and what is wrong."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from inproc_helpers import mtjsim, run

from mtjsim import scenarios
from mtjsim.engine.engine_can import node_scenario
from mtjsim.engine.plan import controller_model, load_scenario, make_plan, plant_spec
from mtjsim.engine.scenario import ScenarioError
from plant_fmu.build import content_hash, fmu_path, model_xml
from plant_fmu.edits import EditError, edited_xml
from plant_fmu.stepper import FmuStepper

EXAMPLE2 = scenarios.path("example2")
XML = model_xml("free_flyer")
WRIST = ["arm1_link4 inertial mass=8 diaginertia=0.2 0.2 0.2", "arm1_link4 length=0.7",
         "arm2_mount pos=0.375 -0.35 0"]


def edits_set(edits: list[str]) -> str:
    return "plant.edits=[" + ", ".join(f"'{e}'" for e in edits) + "]"


@pytest.fixture(autouse=True)
def own_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("MTJSIM_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


def test_the_edits_change_what_they_name_and_nothing_else():
    root = ET.fromstring(edited_xml(XML.read_text(), WRIST))
    body = {b.get("name"): b for b in root.iter("body")}
    link = body["arm1_link4"]
    assert link.find("inertial").get("mass") == "8.0"
    assert link.find("inertial").get("diaginertia") == "0.2 0.2 0.2"
    # length=0.7: the span, the centre of mass and the site scaled by 0.7 / 0.5
    assert [float(v) for v in link.find("geom").get("fromto").split()] == pytest.approx([0, 0, 0, 0.7, 0, 0])
    assert [float(v) for v in link.find("inertial").get("pos").split()] == pytest.approx([0.35, 0, 0])
    assert [float(v) for v in link.find("site").get("pos").split()] == pytest.approx([0.7, 0, 0])
    assert body["arm2_mount"].get("pos") == "0.375 -0.35 0.0"
    m0 = mujoco.MjModel.from_xml_path(str(XML))
    m1 = mujoco.MjModel.from_xml_string(edited_xml(XML.read_text(), WRIST))
    i1, i2 = (mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("arm1_link4", "arm2_mount"))
    changed = {i for i in range(m0.nbody) if not (np.array_equal(m0.body_mass[i], m1.body_mass[i])
               and np.array_equal(m0.body_inertia[i], m1.body_inertia[i])
               and np.array_equal(m0.body_pos[i], m1.body_pos[i]) and np.array_equal(m0.body_ipos[i], m1.body_ipos[i]))}
    assert changed == {i1, i2}


def test_the_variant_fmu_steps_as_mujoco_does_on_the_edited_model():
    """One 10 ms step of the variant's FMU (RK4 at h = 1 ms) against mujoco.mj_step on the same edited MJCF, with
    arm torques and a drifting, tumbling base; and its mass matrix differs from the nominal's."""
    s = load_scenario(EXAMPLE2, [edits_set(WRIST)])
    spec = plant_spec(s)
    assert spec.fmu.parent.name == content_hash("free_flyer", spec.mjcf)[:20]
    assert spec.fmu != fmu_path("free_flyer")
    m = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    m.opt.timestep, m.opt.integrator = 1e-3, mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    qd0 = np.zeros(14)
    qd0[:6] = [0.05, -0.02, 0.01, 0.02, -0.01, 0.03]
    d.qvel[:] = qd0
    tau = np.array([0.3, -0.1, 0.2, 0.05, -0.02, 0.01, *[2.0 * np.sin(k) for k in range(8)]])
    with FmuStepper(spec.fmu, 0.01, start_values={"qd0": qd0.tolist(), "h": 1e-3}) as plant:
        np.testing.assert_array_equal(plant.outputs()["q"], d.qpos)
        plant.set_inputs(tau=tau)
        plant.do_step(0)
        o = plant.outputs()
    d.qfrc_applied[:] = tau
    for _ in range(10):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(o["q"], d.qpos, rtol=0, atol=1e-13)
    np.testing.assert_allclose(o["qd"], d.qvel, rtol=0, atol=1e-12)
    moved = np.abs(d.qvel[6:] - 0).max()
    assert moved > 1e-3  # the torques did move the arms: the check had something to see
    h0, h1 = np.zeros((14, 14)), np.zeros((14, 14))
    for model, h in ((mujoco.MjModel.from_xml_path(str(XML)), h0), (m, h1)):
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, h)
    assert np.abs(h1 - h0).max() > 1.0


def test_the_true_task_positions_and_the_controller_know_the_variant():
    s = load_scenario(EXAMPLE2, [edits_set(["arm1_link4 length=0.7", "arm1_link4 inertial mass=8"])])
    plan = make_plan(s)
    assert plan.truth.path == plan.spec.mjcf and plan.spec.mjcf != XML
    exact = controller_model(s, plan.spec, exact=True)
    assert exact.path == plan.spec.mjcf
    assert exact.model.body_mass.sum() == pytest.approx(mujoco.MjModel.from_xml_path(str(XML)).body_mass.sum() + 3)
    # the 5 % model error applies on top of the variant
    assert plan.law.model.model.body_mass.sum() == pytest.approx(1.05 * exact.model.body_mass.sum())
    # the nodes run from the built FMU and the edited model, not edited again
    d = node_scenario(plan, plan.bus)
    assert d["plant"]["edits"] == [] and d["plant"]["model"] == str(plan.spec.mjcf)
    assert d["plant"]["fmu"] == str(plan.spec.fmu)


def test_no_edits_is_todays_plant_and_todays_run(tmp_path):
    s0 = load_scenario(EXAMPLE2, ["engine=inproc", "timing.duration=0.2"])
    s1 = load_scenario(EXAMPLE2, ["engine=inproc", "timing.duration=0.2", "plant.edits=[]"])
    a, b = plant_spec(s0), plant_spec(s1)
    assert a == b and a.mjcf == XML and a.fmu == fmu_path("free_flyer")
    assert content_hash("free_flyer") == content_hash("free_flyer", None)
    run(s0, tmp_path / "a", plots=False)
    run(s1, tmp_path / "b", plots=False)
    assert (tmp_path / "a" / "ticks.csv").read_bytes() == (tmp_path / "b" / "ticks.csv").read_bytes()
    # an edit that restates the model's own value: another FMU (its model's text differs), the same run
    s2 = load_scenario(EXAMPLE2, ["engine=inproc", "timing.duration=0.2", edits_set(["arm1_link4 inertial mass=5"])])
    assert plant_spec(s2).fmu != a.fmu
    run(s2, tmp_path / "c", plots=False)
    assert (tmp_path / "a" / "ticks.csv").read_bytes() == (tmp_path / "c" / "ticks.csv").read_bytes()


BAD = [
    ("nobody inertial mass=1", "unknown body 'nobody'"),
    ("arm1_link4 inertia mass=1", "unknown element 'inertia'"),
    ("arm1_link4 inertial mas=1", "unknown attribute 'mas' of <inertial>"),
    ("arm1_link4 colour=1", "unknown attribute 'colour' of <body>"),
    ("arm1_link4 inertial mass=heavy", "mass='heavy' is not a list of numbers"),
    ("arm1_link4 inertial mass=-1", "mass must be > 0"),
    ("arm1_link4 inertial mass=inf", "must be finite"),
    ("arm1_link4 inertial diaginertia=1 2", "diaginertia takes 3 numbers, got 2"),
    ("arm1_link4 inertial diaginertia=1 1 5", "MuJoCo does not accept the edited model"),
    ("arm1_link4", "no ATTR=VALUE given"),
    ("arm1_link4 inertial 8", "'8' is not ATTR=VALUE"),
    ("base length=2", "length needs the body to have exactly one geom with fromto"),
    ("arm1_link3 site pos=0 0 0", "has 0 <site> elements of its own"),
]


@pytest.mark.parametrize(("edit", "words"), BAD, ids=[e for e, _ in BAD])
def test_a_bad_edit_names_the_key_the_edit_and_what_is_wrong(edit, words):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(EXAMPLE2, [edits_set(["arm1_link4 inertial mass=8", edit])])
    assert exc.value.key == "plant.edits", str(exc.value)
    assert repr(edit) in exc.value.reason and words in exc.value.reason, str(exc.value)
    assert "\n" not in str(exc.value)


def test_edits_need_a_model_name_and_strings():
    with pytest.raises(ScenarioError, match=r"plant\.edits: expected a list of strings"):
        load_scenario(EXAMPLE2, ["plant.edits=[1, 2]"])
    fmu = fmu_path("free_flyer")
    with pytest.raises(ScenarioError, match=r"plant\.edits: needs plant\.fmu to be a model name"):
        load_scenario(EXAMPLE2, [f"plant.fmu={fmu}", f"plant.model={XML}", edits_set(["arm1_link4 inertial mass=8"])])
    with pytest.raises(EditError):
        edited_xml(XML.read_text(), ["arm1_link4 inertial mass="])


def test_the_cli_exits_2_on_a_bad_edit(tmp_path):
    out = tmp_path / "out"
    r = mtjsim("run", "example2", "--out", str(out), "--set", "plant.edits=['arm1_link4 inertial mass=x']",
               timeout=120)
    assert r.returncode == 2, r.stderr
    assert "plant.edits: " in r.stderr and "'arm1_link4 inertial mass=x'" in r.stderr and "not a list of numbers" \
        in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
