"""The in-process reference loop: outputs, contract columns and keys, and the laws' closed-loop behaviour."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from inproc_helpers import EXAMPLE1, run, run_case

from controller.robot_model import RobotModel
from controller.trajectory import PaperEq31
from mtjsim.engine.errors import RunFailed
from mtjsim.engine.plan import load_scenario
from plant_fmu.build import model_xml

SUMMARY_KEYS = {"law", "ticks", "sim_s", "wall_s", "rms_error_m", "max_error_m", "final_error_m",
                "rms_error_steady_m", "energy_J", "peak_tau", "frames_tx", "frames_rx", "frames_logged",
                "e2e_rejected", "deadline_misses", "bus_load"}


def test_outputs_and_contract(tmp_path):
    summary, ticks = run_case(tmp_path, "timing.duration=3")
    for name in ("ticks.csv", "summary.json", "report.md", "errors.png", "torques.png", "k.png", "scenario.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert set(json.loads((tmp_path / "summary.json").read_text())) >= SUMMARY_KEYS
    assert summary["ticks"] == 300 and summary["sim_s"] == pytest.approx(3.0) and not summary["partial"]
    columns = set(ticks)
    for j in (1, 2):
        assert {f"q[{j}]", f"qd[{j}]", f"q_meas[{j}]", f"qd_meas[{j}]", f"x[{j}]", f"x_des[{j}]", f"e[{j}]",
                f"tau_cmd[{j}]", f"tau[{j}]", f"k[{j}]"} <= columns
    assert {"t", "cmd_age"} <= columns
    assert len(ticks["t"]) == 300
    np.testing.assert_array_equal(ticks["t"], np.arange(300) * 0.01)  # row n is t_n = n·dt
    assert [ticks["q[1]"][0], ticks["q[2]"][0], ticks["qd[1]"][0], ticks["qd[2]"][0]] == [0.03, np.pi / 2, 1.5, -1.0]
    np.testing.assert_allclose([ticks["x_des[1]"][0], ticks["x_des[2]"][0]], [1.0, 1.0], atol=1e-15)
    np.testing.assert_array_equal(ticks["e[1]"], ticks["x_des[1]"] - ticks["x[1]"])
    assert ticks["k[1]"][0] == 0.0 and ticks["k[1]"][1:].min() > 0.99  # k = 0 at the first step, then ≈ 1
    for key in ("frames_tx", "frames_rx", "frames_logged", "e2e_rejected", "deadline_misses", "bus_load"):
        assert summary[key] == 0
    e = np.hypot(ticks["e[1]"], ticks["e[2]"])
    assert summary["max_error_m"] == pytest.approx(e.max())
    assert summary["rms_error_steady_m"] == pytest.approx(np.sqrt(np.mean(e[ticks["t"] >= 2.0] ** 2)))


def test_energy_is_the_papers_integral(tmp_path):
    summary, ticks = run_case(tmp_path, "timing.duration=2")
    p = np.abs(ticks["tau[1]"] * ticks["qd[1]"]) + np.abs(ticks["tau[2]"] * ticks["qd[2]"])
    # trapezoid with τ held over each tick ≈ the rectangle rule on the samples, to O(dt)
    assert summary["energy_J"] == pytest.approx(np.sum(p) * 0.01, rel=0.02)
    assert summary["energy_J"] > 1.0


def test_mtj_with_k_zero_equals_tj_bit_for_bit(tmp_path):
    run_case(tmp_path / "tj", "controller.law=tj", "timing.duration=2")
    run_case(tmp_path / "mtj0", "controller.law=mtj", "controller.k_mode=zero", "timing.duration=2")
    assert (tmp_path / "tj" / "ticks.csv").read_bytes() == (tmp_path / "mtj0" / "ticks.csv").read_bytes()


def test_mtj_k_one_on_a_linear_plant_obeys_eq17(tmp_path):
    """Eq. (17): with k ≡ 1 the error follows Kd ė + Kp e ≈ 0, i.e. e(t) = e0 exp(−Kp t / Kd).

    Tolerance, derived: the PD force is summed each tick, so the loop also has a fast mode of stiffness
    Kd/dt, frequency ω_f = √(Kd / (m dt)); the jump of the slow velocity −(Kp/Kd) e0 at t = 0 excites it
    with position amplitude (Kp/Kd) |e0| / ω_f. Over 1 s we allow twice that (m = 2 kg on the x axis).
    """
    m, kp, kd = 2.0, 30.0, 60.0
    for dt in (0.01, 0.001):
        _, ticks = run_case(tmp_path / str(dt), "plant.fmu=point_mass", "trajectory.kind=hold",
                            "trajectory.point=[0.0, 0.0]", "controller.k_mode=one", "timing.duration=1",
                            f"timing.dt={dt}")
        t, e = ticks["t"], ticks["e[1]"]
        e0 = e[0]
        tol = 2 * (kp / kd) * abs(e0) * np.sqrt(m * dt / kd)
        deviation = np.abs(e - e0 * np.exp(-kp * t / kd)).max()
        assert deviation < tol, (dt, deviation, tol)
        assert abs(e[-1]) < 0.7 * abs(e0)  # it really decayed along eq. (17) (exp(−0.5) = 0.61)


def _ct_deviation(tmp_path, dt: float) -> float:
    """Largest |e − e_analytic| for CT with the exact model, e_analytic from ë + Kd ė + Kp e = 0."""
    kp, kd = 8.0, 4.0
    _, ticks = run_case(tmp_path / f"ct{dt}", "controller.law=ct", f"controller.kp={kp}", f"controller.kd={kd}",
                        "timing.duration=4", f"timing.dt={dt}")
    q0 = np.array([ticks["q[1]"][0], ticks["q[2]"][0]])
    qd0 = np.array([ticks["qd[1]"][0], ticks["qd[2]"][0]])
    ed0 = PaperEq31(1.0).sample(0.0).xd - RobotModel(model_xml("two_link")).evaluate(q0, qd0).xd
    a = np.array([[0.0, 1.0], [-kp, -kd]])
    worst = 0.0
    for j in (0, 1):
        e = ticks[f"e[{j + 1}]"]
        pred = np.array([(scipy.linalg.expm(a * t) @ [e[0], ed0[j]])[0] for t in ticks["t"]])
        worst = max(worst, np.abs(e - pred).max())
    return worst


def test_ct_exact_model_error_follows_the_linear_ode(tmp_path):
    """The held command lags the reference by up to one tick, a disturbance of size dt·|x⃛_des| on
    ë + Kd ė + Kp e = 0, so |e − e_analytic| ≤ dt·max|x⃛_des| / Kp; and it shrinks in proportion to dt."""
    jerk_max = np.sqrt(2) + 0.1 * 125  # |x⃛_des| ≤ R ω³ + 0.1 (5ω)³ at ω = 1
    coarse, fine = _ct_deviation(tmp_path, 0.01), _ct_deviation(tmp_path, 0.001)
    assert coarse < 0.01 * jerk_max / 8.0
    assert fine < 0.001 * jerk_max / 8.0
    assert 5 < coarse / fine < 20  # first order in dt: what is left is the sampling


def test_ct_model_error_makes_tracking_worse(tmp_path):
    """At MB case 1's gains (8, 4) a 10 % mass error shows: the feedback no longer cancels the dynamics.
    (At 30/60 it barely does: there the slow closed-loop pole, −Kp/Kd = −0.5 s⁻¹, dominates the error.)"""
    gains = ("controller.law=ct", "controller.kp=8", "controller.kd=4", "timing.duration=4")
    exact, _ = run_case(tmp_path / "exact", *gains)
    heavy, _ = run_case(tmp_path / "heavy", *gains, "controller.model_error=0.1")
    light, _ = run_case(tmp_path / "light", *gains, "controller.model_error=-0.1")
    assert heavy["rms_error_steady_m"] > 3 * exact["rms_error_steady_m"]
    assert light["rms_error_steady_m"] > 3 * exact["rms_error_steady_m"]


def test_noise_is_seeded(tmp_path):
    noisy = ("noise.q_std=1e-4", "noise.qd_std=1e-3", "timing.duration=1")
    _, a = run_case(tmp_path / "a", *noisy, "noise.seed=5")
    run_case(tmp_path / "b", *noisy, "noise.seed=5")
    _, c = run_case(tmp_path / "c", *noisy, "noise.seed=6")
    assert (tmp_path / "a" / "ticks.csv").read_bytes() == (tmp_path / "b" / "ticks.csv").read_bytes()
    assert not np.array_equal(a["q_meas[1]"], c["q_meas[1]"])
    d = a["q_meas[1]"] - a["q[1]"]
    assert 0.5e-4 < d.std() < 2e-4  # the σ asked for


def test_saturation_applies_to_the_plant_not_the_command(tmp_path):
    summary, ticks = run_case(tmp_path, "actuators.tau_max=[20, 10]", "timing.duration=2")
    assert np.abs(ticks["tau[1]"]).max() <= 20 and np.abs(ticks["tau[2]"]).max() <= 10
    assert np.abs(ticks["tau_cmd[1]"]).max() > 20
    assert summary["peak_tau"] == [20.0, 10.0]


def test_diverging_run_writes_partial_results_and_fails(tmp_path):
    """TJ with Table II's gains at a 10 ms zero-order hold is unstable (Kd·dt/m > 2 along the arm's
    light direction): on an ideal channel (no command range to clip at) the plant diverges, the run
    fails, and what was computed is kept, marked partial."""
    s = load_scenario(EXAMPLE1, ["engine=inproc", "bus.ideal=true", "controller.law=tj", "controller.kp=150",
                                 "controller.kd=300"])
    with pytest.raises(RunFailed, match=r"the plant failed at tick .*diverged"):
        run(s, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["partial"] and 0 < summary["ticks"] < 1000 and "diverged" in summary["failure"]
    assert "Partial run" in (tmp_path / "report.md").read_text()
