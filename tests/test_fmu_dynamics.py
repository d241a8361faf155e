"""The FMU's physics against the closed-form two-link equations (tests/two_link_reference.py)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from two_link_reference import energy, rhs

from plant_fmu.stepper import FmuStepper

DT = 0.01
Q0 = np.array([0.03, np.pi / 2])
QD0 = np.array([1.5, -1.0])


def torque(t: float) -> np.ndarray:
    """A known time-varying torque, sampled at t_n and held over [t_n, t_n + dt)."""
    return np.array([2.0 * np.sin(3.0 * t) + 0.5, 1.5 * np.cos(2.0 * t) - 0.3 * t])


def reference(ticks: int, dt: float = DT) -> np.ndarray:
    """Closed form integrated by DOP853 interval by interval with zero-order-hold torque."""
    x = np.concatenate([Q0, QD0])
    out = [x]
    for n in range(ticks):
        tau = torque(n * dt)
        sol = solve_ivp(rhs, (n * dt, (n + 1) * dt), x, method="DOP853", rtol=1e-12, atol=1e-12, args=(tau,))
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def fmu_trajectory(fmu, ticks: int, dt: float = DT, **start) -> np.ndarray:
    with FmuStepper(fmu, dt, start_values=start) as plant:
        o = plant.outputs()
        out = [np.concatenate([o["q"], o["qd"]])]
        for n in range(ticks):
            plant.set_inputs(tau=torque(n * dt))
            plant.do_step(n)
            o = plant.outputs()
            out.append(np.concatenate([o["q"], o["qd"]]))
    return np.array(out)


def test_default_initial_state_is_the_papers(two_link_fmu):
    with FmuStepper(two_link_fmu, DT) as plant:
        o = plant.outputs()
    np.testing.assert_array_equal(o["q"], Q0)
    np.testing.assert_array_equal(o["qd"], QD0)


def test_matches_closed_form_under_held_torque(two_link_fmu):
    ticks = 200  # 2 s
    ref = reference(ticks)
    sim = fmu_trajectory(two_link_fmu, ticks)
    err_q = np.abs(sim[:, :2] - ref[:, :2]).max()
    err_qd = np.abs(sim[:, 2:] - ref[:, 2:]).max()
    assert err_q < 1e-9, err_q  # the issue asks 1e-6; measured 3e-12
    assert err_qd < 1e-8, err_qd
    # not trivially true: the arm really moved
    assert np.abs(ref[-1, :2] - ref[0, :2]).max() > 1.0


def test_step_not_a_multiple_of_h_ends_on_time(two_link_fmu):
    """dt = 12.5 ms with h = 1 ms (13 substeps of 0.96 ms) and dt = 0.7 ms < h: same closed form."""
    for dt, ticks in ((0.0125, 80), (0.0007, 300)):
        ref = reference(ticks, dt)
        sim = fmu_trajectory(two_link_fmu, ticks, dt)
        assert np.abs(sim[:, :2] - ref[:, :2]).max() < 1e-6, dt


def test_coarser_internal_step_is_less_accurate(two_link_fmu):
    """The parameter h reaches the integrator: h = 10 ms is measurably worse than 1 ms."""
    ref = reference(100)
    fine = np.abs(fmu_trajectory(two_link_fmu, 100)[:, :2] - ref[:, :2]).max()
    coarse = np.abs(fmu_trajectory(two_link_fmu, 100, h=0.01)[:, :2] - ref[:, :2]).max()
    assert coarse > 100 * fine


def test_zero_torque_conserves_energy(two_link_fmu):
    with FmuStepper(two_link_fmu, DT) as plant:
        o = plant.outputs()
        e0 = energy(o["q"], o["qd"])
        drift = 0.0
        for n in range(1000):  # 10 s
            plant.set_inputs(tau=np.zeros(2))
            plant.do_step(n)
            o = plant.outputs()
            drift = max(drift, abs(energy(o["q"], o["qd"]) - e0) / e0)
    assert drift < 1e-8, drift


def test_initial_state_parameters(two_link_fmu):
    q0, qd0 = [0.4, -0.2], [0.0, 0.1]
    with FmuStepper(two_link_fmu, DT, start_values={"q0": q0, "qd0": qd0}) as plant:
        o = plant.outputs()
        np.testing.assert_array_equal(o["q"], q0)
        np.testing.assert_array_equal(o["qd"], qd0)
        np.testing.assert_array_equal(plant.get("q0"), q0)
