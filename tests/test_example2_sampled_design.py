"""The 10 ms free-flyer design (mtjsim/studies/paper_example2/sampled_design.py): its loops stable at every
analysed point of the manoeuvre, the shipped scenario equal to what the design derives, and a bus run of it
with no command at the frames' encoding ceiling and a bounded tracking error."""

from __future__ import annotations

import json

import numpy as np
import pytest
from inproc_helpers import mtjsim

from bridge.bus import fresh_multicast
from controller.node import LawStep, coordinates_of_dofs
from controller.robot_model import RobotModel
from mtjsim.engine.plan import initial_q, load_scenario, make_plan, plant_spec
from mtjsim.engine.results import read_ticks
from mtjsim.studies.paper_example2 import sampled_design as sd
from mtjsim.studies.paper_example2.along import reference_states
from mtjsim.studies.paper_example2.metrics import manoeuvre, metrics

BUS_SECONDS = 3.0
E1_BOUND_M = 1e-3  # the design tracks to ≈ 0.03 mm; Table III's gains at 10 ms leave it metres away


@pytest.fixture(scope="module")
def design() -> sd.Design:
    return sd.design()


def test_the_gains_follow_the_rule(design):
    s = load_scenario(sd.BASE)
    kd0 = np.array(s.controller.kd)
    for name, b in sd.blocks(s):
        lam = design.lambda_max[name]
        assert np.all(sd.DT * design.kd[b] * lam <= sd.KD_DT_LAMBDA * 1.001), name
        lowered = sd.DT * kd0[b] * lam > sd.KD_DT_LAMBDA
        assert np.all(design.kd[b][~lowered] == kd0[b][~lowered]), name  # Table III's where stable
    assert 0 < design.k < design.k_boundary < 1
    assert design.mb_kd * sd.DT < 2
    assert sd.accel_radius(design) > 1  # why the design has no acceleration term


def test_the_shipped_scenario_is_the_design(design):
    s = load_scenario(sd.SCENARIO)
    c = s.controller
    assert c.law == "mtj" and c.k_mode == "one" and not c.accel_term
    assert c.kp == pytest.approx(design.kp.tolist(), rel=0, abs=0)
    assert c.kd == pytest.approx(design.kd.tolist(), rel=0, abs=0)
    assert c.k_scale == design.k
    base = load_scenario(sd.BASE)
    for part in ("trajectory", "timing", "actuators"):  # only the controller differs from example2.toml
        assert getattr(s, part) == getattr(base, part), part


def test_every_loop_is_stable_along_the_manoeuvre(design, tmp_path):
    start = sd.start_radii(design)
    assert all(r < 1 for r in start.values()), start
    times, qs = reference_states(out=tmp_path / "reference")
    assert times[-1] >= load_scenario(sd.BASE).timing.duration - 1 and len(times) > 100  # the arms' move included
    rows = sd.check_along(design, times, qs)
    for law, r in rows.items():
        rho = np.array([row["spectral_radius"] for row in r])
        assert len(rho) == len(times) and np.all(rho < 1), (law, float(rho.max()), r[int(rho.argmax())]["t"])
        assert rho[0] == pytest.approx(start[law], rel=1e-9)


def test_table_iii_gains_are_not_stable_with_the_same_check(design):
    """The check can fail: Table III's MTJ at the start (the paper's gains) is unstable at 10 ms."""
    d = sd.Design(**{**design.__dict__, "kp": np.array(load_scenario(sd.BASE).controller.kp, dtype=float),
                     "kd": np.array(load_scenario(sd.BASE).controller.kd, dtype=float)})
    assert sd.start_radii(d)["mtj"] > 1


def test_the_frozen_sensor_check_pairs_a_free_base_rate_with_its_own_coordinates():
    s = load_scenario(sd.SCENARIO)
    m = RobotModel(plant_spec(s, build=False).mjcf, task=s.controller.task).model
    coords = coordinates_of_dofs(m)
    assert [list(p) for p, _ in coords[:3]] == [[0], [1], [2]]
    assert all(list(p) == [3, 4, 5, 6] for p, _ in coords[3:6])  # the base's rotation: its whole quaternion
    assert [list(p) for p, _ in coords[6:]] == [[i] for i in range(7, m.nq)]


def test_a_slowly_turning_base_is_not_a_frozen_sensor_and_a_frozen_quaternion_is():
    """The base turning at 0.02 rad/s, read through the frames' quantisation: the quaternion's components change
    by ~1e-4 a tick, w hardly at all (the old pairing of q[4] = w with q̇[4] = ω_x flagged this at tick 42 and
    stopped the run); frozen while ω says it turns, it is flagged."""
    plan = make_plan(load_scenario(sd.SCENARIO, ["engine=inproc"]))
    step = LawStep(plan.codec, plan.law, plan.reference, sd.DT, plan.plant_node.actuation)
    q0 = initial_q(plan.scenario, plan.spec)
    omega = np.array([0.0, 0.0, 0.02])
    qd = np.zeros(plan.spec.nv)
    qd[3:6] = omega
    for n in range(60):
        q = q0.copy()
        angle = 0.02 * n * sd.DT
        q[3:7] = [np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)]
        q_meas, qd_meas = plan.codec.quantise_sensors(q, qd)
        assert not step(n, q_meas, qd_meas).stuck, n
    frozen = LawStep(plan.codec, plan.law, plan.reference, sd.DT, plan.plant_node.actuation)
    q_meas, qd_meas = plan.codec.quantise_sensors(q0, qd)
    flags = [frozen(n, q_meas, qd_meas).stuck for n in range(5)]
    assert flags == [False, False, True, True, True]


def test_a_bus_run_of_the_shipped_scenario(tmp_path):
    channel, port = fresh_multicast()
    out = tmp_path / "run"
    r = mtjsim("run", "example2-10ms", "--no-plots", "--out", str(out), "--set", "bus.interface=udp_multicast",
               "--set", f"bus.channel={channel}", "--set", f"bus.port={port}",
               "--set", f"timing.duration={BUS_SECONDS}")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "can" and summary["interface"].startswith("udp_multicast")
    assert not summary["partial"] and summary["ticks"] == round(BUS_SECONDS / sd.DT)
    assert summary["cmd_clipped_ticks"] == 0 and summary["no_command_ticks"] == 0
    s = load_scenario(sd.SCENARIO)
    m = metrics(read_ticks(out / "ticks.csv"), **manoeuvre(s, BUS_SECONDS))
    assert m["ee1_max_m"] < E1_BOUND_M and m["base_err_max_m"] < E1_BOUND_M
    limits = np.array(s.actuators.tau_max)
    assert max(m["thrusters"]["peak_cmd"]) < limits[0] and max(m["joints"]["peak_cmd"]) < limits[6]
