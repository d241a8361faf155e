"""The paper's Example 2 plant and task: the 14-DOF free-flyer FMU (validation, momentum, a second
importer), the 14-task's kinematics and Jacobian, the body-frame base forces, quaternion noise, the
manoeuvre, the frames, and a shortened Example 2 run over the bus against the in-process loop."""

from __future__ import annotations

import json
from collections import Counter

import can
import mujoco
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from free_flyer_reference import Tree
from inproc_helpers import mtjsim, run

from bridge.actuation import Actuation, quat_to_mat
from bridge.impairments import SensorNoise
from controller.capture import ANGLES, BASE_ATT, BASE_POS, EE1, EE2
from controller.robot_model import RobotModel
from controller.task import rotvec_from_quat
from mtjsim import scenarios
from mtjsim.engine.plan import initial_q, load_scenario, make_plan, make_reference, plant_spec
from plant_fmu.build import build_fmu, model_xml
from plant_fmu.stepper import FmuStepper

EXAMPLE2 = scenarios.path("example2")
XML = model_xml("free_flyer")
DT = 0.01
TASK = load_scenario(EXAMPLE2).controller.task


@pytest.fixture(scope="module")
def free_flyer_fmu(tmp_path_factory):
    return build_fmu("free_flyer", tmp_path_factory.mktemp("fmu"))


@pytest.fixture(scope="module")
def tree():
    return Tree(mujoco.MjModel.from_xml_path(str(XML)))


@pytest.fixture(scope="module")
def task_model():
    return RobotModel(XML, task=TASK)


def q_hold() -> np.ndarray:
    s = load_scenario(EXAMPLE2)
    return initial_q(s, plant_spec(s, build=False))


def random_state(rng, q0):
    q = q0.copy()
    q[:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] += rng.uniform(-0.3, 0.3, 8)
    return q, rng.normal(size=14) * 0.5


# -- the FMU ----------------------------------------------------------------------------------------


def test_fmu_validates_with_nq_15_nv_14(free_flyer_fmu):
    assert validate_fmu(str(free_flyer_fmu)) == []
    variables = {v.name: v for v in read_model_description(str(free_flyer_fmu)).modelVariables}
    names = list(variables)
    # MuJoCo's conventions for the free joint, stated in the FMU's own description
    assert "world frame" in variables["q[1]"].description and "quaternion w" in variables["q[4]"].description
    assert "linear velocity x (world frame)" in variables["qd[1]"].description
    assert "angular velocity x (body frame)" in variables["qd[4]"].description
    assert sum(n.startswith("q[") for n in names) == 15
    assert sum(n.startswith("qd[") for n in names) == 14
    assert sum(n.startswith("tau[") for n in names) == 14
    with FmuStepper(free_flyer_fmu, DT) as plant:
        o = plant.outputs()
    np.testing.assert_array_equal(o["q"], q_hold())  # the keyframe "hold" is the default start
    np.testing.assert_array_equal(o["qd"], np.zeros(14))


def arm_torques(n: int) -> np.ndarray:
    t = n * DT
    tau = np.zeros(14)  # the base unactuated: no thrust, no wheel torque
    tau[6:] = [2.0 * np.sin(1.3 * t + k) for k in range(8)]
    return tau


def test_momentum_is_conserved_with_only_arm_torques(free_flyer_fmu, tree):
    """Internal torques conserve P and L exactly; what drifts is RK4's truncation error, of order h⁴:
    measured 2.8e-7, 1.6e-8, 1.0e-9 (P) at h = 1, 0.5, 0.25 ms for these torques, so h = 0.1 ms here."""
    qd0 = np.zeros(14)
    qd0[:6] = [0.05, -0.02, 0.01, 0.02, -0.01, 0.03]  # the base drifting and tumbling: P, L ≠ 0
    with FmuStepper(free_flyer_fmu, DT, start_values={"qd0": qd0.tolist(), "h": 1e-4}) as plant:
        o = plant.outputs()
        p0, l0 = tree.momentum(o["q"], o["qd"])
        drift_p = drift_l = 0.0
        for n in range(1000):  # 10 s
            plant.set_inputs(tau=arm_torques(n))
            plant.do_step(n)
            o = plant.outputs()
            p, angular = tree.momentum(o["q"], o["qd"])
            drift_p = max(drift_p, np.linalg.norm(p - p0) / np.linalg.norm(p0))
            drift_l = max(drift_l, np.linalg.norm(angular - l0) / np.linalg.norm(l0))
        moved = np.abs(o["q"][7:] - q_hold()[7:]).max()
    print(f"relative drift over 10 s: P {drift_p:.1e}, L {drift_l:.1e}; joints moved up to {moved:.2f} rad")
    assert moved > 0.5  # the arms really moved, and pushed the base around
    assert drift_p < 1e-9 and drift_l < 1e-9


def test_a_base_force_changes_the_momentum_as_its_impulse(free_flyer_fmu, tree):
    """The momentum test can fail: a force on the base changes P by its impulse (world frame)."""
    force = np.array([0.5, -0.2, 0.1])
    with FmuStepper(free_flyer_fmu, DT) as plant:
        o = plant.outputs()
        p0, _ = tree.momentum(o["q"], o["qd"])
        for n in range(100):
            plant.set_inputs(tau=np.concatenate([force, np.zeros(11)]))
            plant.do_step(n)
        o = plant.outputs()
    p, _ = tree.momentum(o["q"], o["qd"])
    np.testing.assert_allclose(p - p0, force * 1.0, rtol=1e-9, atol=1e-12)


def test_libcosim_matches_fmpy(free_flyer_fmu):
    pytest.importorskip("libcosimpy", reason="libcosimpy is part of the test extra")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    vr = {v.name: v.valueReference for v in read_model_description(str(free_flyer_fmu)).modelVariables}
    inputs = [vr[f"tau[{i}]"] for i in range(1, 15)]
    outputs = [vr[f"q[{i}]"] for i in range(1, 16)] + [vr[f"qd[{i}]"] for i in range(1, 15)]

    def torque(n):
        tau = arm_torques(n)
        tau[:6] = [0.3 * np.sin(0.7 * n * DT + k) for k in range(6)]  # the base actuated too
        return tau.tolist()

    execution = CosimExecution.from_step_size(round(DT * 1e9))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(free_flyer_fmu), instance_name="plant"))
    override = CosimManipulator.create_override()
    execution.add_manipulator(override)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    cosim_rows = []
    for n in range(300):
        override.slave_real_values(index, inputs, torque(n))
        assert execution.step(1), execution.status()
        cosim_rows.append(observer.last_real_values(index, outputs))
    with FmuStepper(free_flyer_fmu, DT) as plant:
        fmpy_rows = []
        for n in range(300):
            plant.set_inputs(tau=torque(n))
            plant.do_step(n)
            o = plant.outputs()
            fmpy_rows.append([*o["q"], *o["qd"]])
    cosim, fmpy = np.array(cosim_rows), np.array(fmpy_rows)
    assert np.abs(cosim[-1] - cosim[0]).max() > 0.1
    np.testing.assert_allclose(cosim, fmpy, rtol=0, atol=1e-12)


# -- the 14-task -------------------------------------------------------------------------------------


def test_the_planar_arms_task_as_a_block_gives_the_same_run(tmp_path):
    """The 2-link arm's task (controller.site along controller.task_axes) is a position block: written as one
    explicitly, the run is byte for byte the same."""
    sets = ["engine=inproc", "timing.duration=1", "noise.q_std=1e-4", "noise.qd_std=1e-3", "noise.seed=5"]
    implicit = load_scenario(scenarios.path("example1"), sets)
    explicit = load_scenario(scenarios.path("example1"), [*sets, 'controller.task="position end_effector xy"'])
    for name, s in (("implicit", implicit), ("explicit", explicit)):
        run(s, tmp_path / name, plots=False)
    assert (tmp_path / "implicit" / "ticks.csv").read_bytes() == (tmp_path / "explicit" / "ticks.csv").read_bytes()


def test_task_coordinates_against_independent_kinematics(task_model, tree):
    rng = np.random.default_rng(4)
    for i in range(5):
        q, qd = random_state(rng, q_hold())
        q[3:7] *= 1.0 + 0.01 * i  # a measured quaternion is not quite of unit norm
        position = task_model.position(q)  # the kinematics alone (ticks.csv's x), before evaluate
        x = task_model.evaluate(q, qd).x
        np.testing.assert_array_equal(position, x)  # every block kind: bit for bit
        np.testing.assert_allclose(x[BASE_POS], q[:3], atol=1e-12)
        np.testing.assert_allclose(x[BASE_ATT], rotvec_from_quat(q[3:7]), atol=1e-12)
        np.testing.assert_allclose(x[EE1], tree.site("ee1", q), atol=1e-12)
        np.testing.assert_allclose(x[EE2], tree.site("ee2", q), atol=1e-12)
        # the end effector's pitch relative to the yaw link: the sum of the three pitch joints
        pitch = [q[8] + q[9] + q[10], q[12] + q[13] + q[14]]
        np.testing.assert_allclose(x[ANGLES], np.angle(np.exp(1j * np.array(pitch))), atol=1e-12)


def test_jacobian_and_bias_against_finite_differences(task_model):
    m = task_model.model
    rng = np.random.default_rng(5)
    h = 1e-6

    def moved(q, v, dt):
        out = q.copy()
        mujoco.mj_integratePos(m, out, v, dt)
        return out

    for _ in range(5):
        q, v = random_state(rng, q_hold())
        ev = task_model.evaluate(q, v)
        plus, minus = task_model.evaluate(moved(q, v, h), v), task_model.evaluate(moved(q, v, -h), v)
        # the rate of each block: positions and angles differentiated, the attitude through its error
        rate = task_model.task_error(plus.x, minus.x) / (2 * h)
        np.testing.assert_allclose(ev.J @ v, rate, atol=1e-7)
        np.testing.assert_allclose(ev.Jdot_qd, (plus.J - minus.J) @ v / (2 * h), atol=1e-7)
        assert np.abs(ev.Jdot_qd).max() > 0.1  # not trivially zero


def test_attitude_error_is_the_minimal_rotation(task_model):
    """e = log(R_des Rᵀ): a rotation by 170° about an axis gives 170° about it, not an Euler-angle mess."""
    task = task_model.task
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    x = np.zeros(14)
    x_des = np.zeros(14)
    x_des[BASE_ATT] = np.radians(170) * axis
    np.testing.assert_allclose(task.error(x_des, x)[BASE_ATT], np.radians(170) * axis, atol=1e-12)
    x[BASE_ATT] = np.radians(100) * axis  # from 100° to −100° about the same axis: 160° the short way
    x_des[BASE_ATT] = -np.radians(100) * axis
    np.testing.assert_allclose(task.error(x_des, x)[BASE_ATT], np.radians(160) * axis, atol=1e-12)


def test_jacobian_is_well_conditioned_along_the_shipped_manoeuvre(task_model):
    """The reference is followed exactly by inverse kinematics (Newton on the square task) every 0.5 s:
    it stays reachable and J stays far from singular."""
    s = load_scenario(EXAMPLE2)
    spec = plant_spec(s, build=False)
    ref = make_reference(s, spec)
    q = initial_q(s, spec)
    m = task_model.model
    worst = 0.0
    for t in np.arange(0.0, s.timing.duration + 1e-9, 0.5):
        x_des = ref.sample(t).x
        for _ in range(20):
            ev = task_model.evaluate(q, np.zeros(14))
            e = task_model.task_error(x_des, ev.x)
            if np.abs(e).max() < 1e-11:
                break
            mujoco.mj_integratePos(m, q, np.linalg.solve(ev.J, e), 1.0)
        assert np.abs(e).max() < 1e-11, f"the reference is out of reach at t = {t}"
        worst = max(worst, np.linalg.cond(ev.J))
    print(f"largest cond(J) along the manoeuvre: {worst:.1f}")
    assert worst < 60


# -- the manoeuvre -----------------------------------------------------------------------------------


def test_manoeuvre_switches_when_the_object_enters_the_workspace():
    s = load_scenario(EXAMPLE2)
    ref = make_reference(s)
    assert 57.0 < ref.t_switch < 59.0  # the paper's t ≈ 58 s
    x0 = ref.x0
    before = ref.sample(ref.t_switch - 1e-3)
    h1 = ref.hold(ref.t_switch)[0][0]  # arm 1 held: its end effector rides with the base
    np.testing.assert_allclose(before.x[EE1], ref.hold(ref.t_switch - 1e-3)[0][0], atol=1e-12)
    gaps = [np.linalg.norm(g - h[0]) for g, h in zip(ref.grasp_points(ref.t_switch), ref.hold(ref.t_switch),
                                                     strict=True)]
    assert max(gaps) == pytest.approx(s.trajectory.capture_radius, abs=1e-6)
    after = ref.sample(ref.t_switch + s.trajectory.reach_time + 1.0)  # reached: on the object's handle
    np.testing.assert_allclose(after.x[EE1], ref.grasp_points(ref.t_switch + s.trajectory.reach_time + 1.0)[0],
                               atol=1e-12)
    np.testing.assert_allclose(after.xd[EE1], s.trajectory.object_velocity, atol=1e-12)
    assert np.linalg.norm(h1 - x0[EE1]) > 1.0  # the base moved the held arm a long way
    np.testing.assert_array_equal(ref.sample(70.0).x[ANGLES], x0[ANGLES])
    # smooth: the reference's rates are the derivatives of its positions (C² across the switch)
    for t in (1.0, 30.0, ref.t_switch + 0.5, ref.t_switch + 9.0, 75.0):
        a, b, c = ref.sample(t - 1e-5), ref.sample(t + 1e-5), ref.sample(t)
        np.testing.assert_allclose((b.x - a.x) / 2e-5, c.xd, atol=1e-8)
        np.testing.assert_allclose((b.xd - a.xd) / 2e-5, c.xdd, atol=1e-8)


# -- the base's actuators and the sensors --------------------------------------------------------------


def test_body_frame_thrust_is_rotated_into_the_world(free_flyer_fmu):
    """A thruster along the base's x, with the base turned 90° about z, pushes the system along world y."""
    q0 = q_hold()
    q0[3:7] = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
    act = Actuation(((0, 0),))
    u = np.zeros(14)
    u[0] = 1.0
    tau = act.to_generalised(q0, u)
    np.testing.assert_allclose(tau[:3], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(act.to_actuators(q0, tau), u, atol=1e-15)  # the controller's side inverts it
    with FmuStepper(free_flyer_fmu, DT, start_values={"q0": q0.tolist()}) as plant:
        plant.set_inputs(tau=tau)
        plant.do_step(0)
        o = plant.outputs()
    assert o["qd"][1] > 0 and abs(o["qd"][0]) < 1e-3 * o["qd"][1]


def test_quaternion_noise_stays_a_unit_quaternion_and_has_the_stated_sigma():
    q = q_hold()
    q[3:7] = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    sigma = 1e-3
    noise = SensorNoise(np.full(15, sigma), np.zeros(14), seed=3, quaternions=(3,))
    plain = SensorNoise(np.full(15, sigma), np.zeros(14), seed=3)
    angles = []
    for _ in range(4000):
        meas, _ = noise.apply(q, np.zeros(14))
        other, _ = plain.apply(q, np.zeros(14))
        assert abs(np.linalg.norm(meas[3:7]) - 1.0) < 1e-15
        np.testing.assert_array_equal(np.delete(meas, range(3, 7)), np.delete(other, range(3, 7)))  # same draws
        angles.append(rotvec_from_quat(_relative(q[3:7], meas[3:7])))
    angles = np.array(angles)
    np.testing.assert_allclose(angles.std(axis=0), sigma, rtol=0.05)  # σ per body axis, as documented
    np.testing.assert_allclose(angles.mean(axis=0), 0.0, atol=5 * sigma / np.sqrt(len(angles)))


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ⊗ b (the rotation from a to b in a's frame), as a quaternion."""
    ra, rb = quat_to_mat(a), quat_to_mat(b)
    rel = ra.T @ rb
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rel.reshape(9))
    return quat


# -- the frames and the run ----------------------------------------------------------------------------


def test_dbc_of_the_free_flyer():
    r = mtjsim("dbc", "free_flyer")
    assert r.returncode == 0, r.stderr
    text = r.stdout
    for name in [f"q{i}" for i in range(1, 16)] + [f"qd{i}" for i in range(1, 15)] + [f"tau{i}" for i in range(1, 15)]:
        assert f" SG_ {name} :" in text
    def messages(dbc: str) -> int:
        return sum(line.startswith("BO_ ") for line in dbc.splitlines())

    # SYNC, 15 sensor frames, 7 command frames, 2 heartbeats, and (authentication on by default) the
    # authenticator and tag frames: one of each per sender's data and per heartbeat (bridge.secoc)
    assert messages(text) == 1 + 15 + 7 + 2 + 4 + 4
    plain = mtjsim("dbc", "free_flyer", "--set", "security.auth=none")
    assert messages(plain.stdout) == 1 + 15 + 7 + 2
    fd = mtjsim("dbc", "example2", "--set", "bus.fd=true")
    assert fd.returncode == 0, fd.stderr
    assert messages(fd.stdout) == 1 + 2 + 1 + 2  # CAN FD: 10 coordinates or 20 torques a frame (the MAC inside)
    assert 'SG_ tau1 : 16|24@1- (4.768372150465506e-07,0) [-4.000000476837215|4.0] "N"' in fd.stdout  # 2 × 2 N


def test_bad_task_is_bad_input():
    r = mtjsim("run", "example2", "--set", 'controller.task="position base; twist ee1"', "--set", "engine=inproc")
    assert r.returncode == 2
    assert "controller.task" in r.stderr and "unknown task block 'twist'" in r.stderr
    r = mtjsim("run", "example2", "--set", 'controller.task="position base; angle ee1 arm1_link1 z"',
               "--set", "engine=inproc", "--set", "controller.kp=1", "--set", "controller.kd=1",
               "--set", "controller.e_max=1", "--set", "controller.edot_max=1")
    assert r.returncode == 2 and "does not turn about that axis" in r.stderr, r.stderr


SHORT = ("timing.duration=1.5", "noise.q_std=2e-5", "noise.qd_std=2e-4", "noise.seed=7")


@pytest.mark.parametrize("law", ["mtj", "ct"])
def test_short_example2_over_the_bus_is_identical_to_inproc(tmp_path, law):
    inproc = run(load_scenario(EXAMPLE2, ["engine=inproc", f"controller.law={law}", *SHORT]), tmp_path / "inproc",
                 plots=False)
    bus = run(load_scenario(EXAMPLE2, ["bus.interface=udp_multicast", f"controller.law={law}", *SHORT]),
              tmp_path / "bus", plots=False)
    assert (tmp_path / "inproc" / "ticks.csv").read_bytes() == (tmp_path / "bus" / "ticks.csv").read_bytes()
    assert bus["frames_logged"] == bus["frames_tx"] > 0 and bus["log_complete"]
    assert bus["e2e_rejected"] == 0
    # 37 classical frames a tick at 1 Mbit/s, measured from the log (44.7 %): 23 data frames, a tag frame per 2 of
    # a set's frames (8 + 4) and an authenticator frame per set (2), ≈ 118 bits each
    assert 0.40 < bus["bus_load"] <= 0.48
    assert inproc["ticks"] == bus["ticks"] == 150
    t = np.genfromtxt(tmp_path / "bus" / "ticks.csv", delimiter=",", names=True)
    quat = np.column_stack([t[f"q_meas{i}"] for i in range(4, 8)])
    assert np.abs(np.linalg.norm(quat, axis=1) - 1).max() < 5e-6  # unit, to the frames' 1e-6 resolution
    assert np.abs(t["tau1"]).max() <= 2.0  # thrusters saturated at their limit
    scenario = json.loads((tmp_path / "bus" / "scenario.json").read_text())
    assert scenario["actuators"]["base_frame"] == "body"


def test_example2_on_can_fd(tmp_path):
    s = load_scenario(EXAMPLE2, ["bus.interface=udp_multicast", "bus.fd=true", "timing.duration=0.5"])
    summary = run(s, tmp_path, plots=False)
    plan = make_plan(s)
    assert len(plan.codec.sensor_msgs) == 2 and len(plan.codec.command_msgs) == 1
    ids = Counter(f.arbitration_id for f in can.LogReader(str(tmp_path / "bus.blf")))
    assert ids[0x080] == ids[0x101] == ids[0x102] == ids[0x201] == 50  # SYNC, 2 sensor, 1 command frame a tick
    assert set(ids) == {0x080, 0x101, 0x102, 0x201, 0x700, 0x701} and summary["frames_logged"] == sum(ids.values())
