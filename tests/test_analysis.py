"""The linear analysis: against analytic characteristic polynomials and an independent eigenvalue
computation, CT's designed poles, and the report with its checks against the co-simulation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from inproc_helpers import EXAMPLE1

from controller import analysis as an
from controller.law import LinearForm
from controller.laws import LAWS
from mtjsim.engine.plan import load_scenario, plant_spec
from mtjsim.studies.analyze import analyse, linearise, operating_point

DT = 0.01



def form(law: str, kp, kd, k=None, m_hat=None) -> LinearForm:
    """A law's linear form as the law module defines it (gains per task axis)."""
    cls = LAWS[law]
    if law == "mtj" and k is None:
        k = 1.0
    return LinearForm(cls, np.asarray(kp, dtype=float), np.asarray(kd, dtype=float), cls.Options(), k=k, m_hat=m_hat)

def test_tj_on_a_double_integrator_has_the_sampled_pd_polynomial():
    m, kp, kd = 2.0, 30.0, 60.0
    model = an.closed_loop(np.array([[1 / m]]), form("tj", np.array([kp]), np.array([kd])), DT)
    # ZOH double integrator x⁺ = x + dt v + dt²/(2m) F, v⁺ = v + dt/m F with F = −Kp x − Kd v:
    # z² − (2 − Kp dt²/(2m) − Kd dt/m) z + (1 − Kd dt/m + Kp dt²/(2m))
    a1 = -(2 - kp * DT**2 / (2 * m) - kd * DT / m)
    a0 = 1 - kd * DT / m + kp * DT**2 / (2 * m)
    np.testing.assert_allclose(np.poly(model.closed.A), [1.0, a1, a0], atol=1e-12)


def independent_mtj_radius(m: float, kp: float, kd: float, k: float, dt: float) -> float:
    """The 1-DOF MTJ loop written out by hand: state [x, v, F_{n−1}], F_n = k F_{n−1} − Kp x_n − Kd v_n."""
    a = np.array([
        [1 - kp * dt**2 / (2 * m), dt - kd * dt**2 / (2 * m), k * dt**2 / (2 * m)],
        [-kp * dt / m, 1 - kd * dt / m, k * dt / m],
        [-kp, -kd, k],
    ])
    return float(np.max(np.abs(np.linalg.eigvals(a))))


@pytest.mark.parametrize("m,kp,kd", [(2.0, 30.0, 60.0), (0.5, 100.0, 40.0), (5.0, 8.0, 4.0)])
def test_mtj_k_boundary_against_an_independent_eigenvalue_computation(m, kp, kd):
    law = form("mtj", np.array([kp]), np.array([kd]), k=1.0)
    kb = an.k_boundary(np.array([[1 / m]]), law, DT)
    assert independent_mtj_radius(m, kp, kd, kb - 1e-6, DT) < 1 < independent_mtj_radius(m, kp, kd, kb + 1e-6, DT)
    for k in (0.0, 0.5, 0.9, 1.0):
        model = an.closed_loop(np.array([[1 / m]]), form("mtj", np.array([kp]), np.array([kd]), k), DT)
        assert an.spectral_radius(model) == pytest.approx(independent_mtj_radius(m, kp, kd, k, DT), abs=1e-12)


def test_mtj_k_one_is_unstable_on_a_mass_whatever_the_mass():
    """ρ = 1 + Δt·Kp/(2Kd) to first order: the paper's k·Δt·Kp/Kd < 2 holds (0.005) and yet."""
    for m in (0.3, 2.0, 30.0):
        rho = independent_mtj_radius(m, 30.0, 60.0, 1.0, DT)
        assert rho == pytest.approx(1 + DT * 30.0 / (2 * 60.0), rel=1e-4)


def test_ct_with_the_exact_model_puts_the_poles_where_they_were_designed():
    s = load_scenario(EXAMPLE1, ["controller.law=ct", "controller.kp=8", "controller.kd=4"])
    spec = plant_spec(s, build=False)
    kp, kd = np.array([8.0, 8.0]), np.array([4.0, 4.0])
    unit = an.closed_loop(np.eye(2), form("ct", kp, kd, m_hat=np.eye(2)), DT)
    target = np.sort_complex(np.linalg.eigvals(unit.closed.A))
    for q0 in (operating_point(s, spec), np.array([0.7, 2.1])):
        minv, m_hat, _, _ = linearise(s, spec, q0)
        model = an.closed_loop(minv, form("ct", kp, kd, m_hat=m_hat), DT)
        poles = np.linalg.eigvals(model.closed.A)
        assert len(poles) == len(target)
        for p in poles:  # the same set as the unit double integrator's: the arm's inertia is cancelled
            assert np.min(np.abs(target - p)) < 1e-9
    designed = np.exp(np.roots([1.0, 4.0, 8.0]) * DT)  # s² + Kd s + Kp = 0, mapped by z = exp(s dt)
    for p in designed:
        assert np.min(np.abs(target - p)) < 2 * DT**2 * 8.0  # the hold's O(dt²) displacement


def test_noise_gain_of_tj_against_a_simulation_of_the_linear_loop():
    m, kp, kd, sq, sqd = 2.0, 30.0, 60.0, 1e-4, 1e-3
    model = an.closed_loop(np.array([[1 / m]]), form("tj", np.array([kp]), np.array([kd])), DT)
    gains = an.noise_gains(model, np.array([[sq**2]]), np.array([[sqd**2]]), np.eye(1))
    rng = np.random.default_rng(0)
    x, v, forces = 0.0, 0.0, []
    for _ in range(200_000):
        f = -kp * (x + sq * rng.standard_normal()) - kd * (v + sqd * rng.standard_normal())
        x, v = x + DT * v + DT**2 / (2 * m) * f, v + DT / m * f
        forces.append(f)
    assert np.std(forces[1000:]) == pytest.approx(gains["force_rms"][0], rel=0.02)


def test_analyze_writes_the_report_and_its_checks_hold(tmp_path, capsys):
    s = load_scenario(EXAMPLE1, ["controller.law=tj", "controller.kp=60", "controller.kd=120"])
    r = analyse(s, tmp_path, progress=True)
    # off a terminal, a line per step: what runs, then the count done and the elapsed time
    lines = capsys.readouterr().err.splitlines()
    done = [line for line in lines if " steps done, " in line and "..." not in line]
    assert [line.split(": ")[1].split(" steps")[0] for line in done] == ["1/4", "2/4", "3/4", "4/4"], lines
    assert "check 1: small perturbation" in lines[4] and "check 2: torque RMS" in done[-1], lines
    data = json.loads((tmp_path / "analysis.json").read_text())
    for key in ("law", "dt", "poles", "spectral_radius", "stable", "margins", "noise_gains"):
        assert key in data
    assert data["stable"] and r["checks"]["perturbation"]["within_10_percent"]
    assert r["checks"]["noise"]["within_15_percent"]
    for name in ("analysis.md", "analysis.html", "poles.png", "bode.png", "step.png", "check_perturbation.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_analyze_mtj_finds_the_papers_case_unstable_with_the_condition_holding(tmp_path, capsys):
    s = load_scenario(EXAMPLE1)
    r = analyse(s, tmp_path, progress=True)
    assert "5/5 steps done" in capsys.readouterr().err  # the stability maps are a step of their own
    assert not r["stable"] and r["paper_condition"]["holds"]
    assert 0.99 < r["k_boundary"] < 1.0
    assert r["checks"]["perturbation"]["within_10_percent"]  # the nonlinear run grows at the predicted rate
    assert (tmp_path / "mtj_stability_maps.png").stat().st_size > 0
    assert "does not guarantee stability" in (tmp_path / "analysis.md").read_text()


@pytest.mark.parametrize("delay", [False, True])
def test_fast_spectral_radius_and_k_boundary_equal_the_full_ones(delay):
    """The sweep report's fast ρ (state matrix only) is the ρ of python-control's closed loop, for every
    law, and its k boundary is the analysis' (and, on a 1-DOF mass, the hand-written loop's)."""
    minv = np.array([[0.95, 0.02], [0.02, 0.23]])
    cases = [form("tj", [30, 30], [60, 60]), form("mtj", [30, 30], [60, 60], k=0.9),
             form("ct", [30, 30], [60, 60], m_hat=np.linalg.inv(minv) * 1.1)]
    for law in cases:
        assert an.loop_spectral_radius(minv, law, DT, delay) == pytest.approx(
            an.spectral_radius(an.closed_loop(minv, law, DT, delay)), abs=1e-12)
    mtj = cases[1]
    assert an.k_boundary_fast(minv, mtj, DT, delay) == pytest.approx(an.k_boundary(minv, mtj, DT, delay), abs=1e-9)
    if not delay:
        kb = an.k_boundary_fast(np.array([[0.5]]), form("mtj", [30], [60], k=0.5), DT)
        below, above = (independent_mtj_radius(2.0, 30, 60, kb + d, DT) for d in (-1e-6, 1e-6))
        assert below < 1 < above


# -- an input delay τ within (or beyond) the period: the command lands at τ (bridge/wiretime's bus) -------------


def _hand_stepped(minv: np.ndarray, x0: np.ndarray, commands: list[np.ndarray], tau: float, dt: float) -> list:
    """The double integrator ÿ = M⁻¹ u stepped by hand, in closed form: over each period the command computed d
    periods before acts from t_n + f (the one before it until then), τ = d·dt + f; piecewise-constant
    acceleration, x ← x + v s + a s²/2, v ← v + a s. States at t_1, t_2, …"""
    n = minv.shape[0]
    d = int(np.floor(tau / dt + 1e-9))
    f = tau - d * dt
    y, v = x0[:n].copy(), x0[n:].copy()
    zero = np.zeros(n)
    out = []
    for i in range(len(commands)):
        old = commands[i - d - 1] if i - d - 1 >= 0 else zero
        new = commands[i - d] if i - d >= 0 else zero
        for u, s in ((old, f), (new, dt - f)):
            a = minv @ u
            y, v = y + v * s + a * s * s / 2, v + a * s
        out.append(np.concatenate([y, v]))
    return out


@pytest.mark.parametrize("tau", [0.0, 0.0013, 0.0047, 0.0099, 0.01, 0.0172, 0.025])
def test_the_plant_with_an_input_delay_is_the_double_integrator_stepped_by_hand(tau):
    minv = np.array([[0.95, 0.02], [0.02, 0.23]])
    ap, bp, cp = an._plant(minv, DT, tau)
    rng = np.random.default_rng(3)
    commands = [rng.normal(size=2) * 10 for _ in range(12)]
    x0 = np.array([0.1, -0.2, 0.3, 0.05])
    z = np.concatenate([x0, np.zeros(ap.shape[0] - 4)])  # no command before t_0: the memory states hold zeros
    expected = _hand_stepped(minv, x0, commands, tau, DT)
    for u, want in zip(commands, expected, strict=True):
        z = ap @ z + bp @ u
        np.testing.assert_allclose(cp @ z, want, rtol=1e-11, atol=1e-13)


def test_a_delay_of_none_or_one_tick_is_exactly_todays_model_and_a_fraction_lies_between():
    minv = np.array([[0.95, 0.02], [0.02, 0.23]])
    for law in (form("tj", [30, 30], [60, 60]), form("mtj", [30, 30], [60, 60], k=0.9),
                form("ct", [30, 30], [60, 60], m_hat=np.linalg.inv(minv))):
        for tau, delay in ((0.0, False), (DT, True)):
            a_new, a_old = an.closed_loop(minv, law, DT, tau=tau), an.closed_loop(minv, law, DT, delay)
            np.testing.assert_array_equal(a_new.closed.A, a_old.closed.A)
            np.testing.assert_array_equal(a_new.closed.C, a_old.closed.C)
        # continuous in τ at both ends (the fraction's memory state adds a pole at 0 that τ → 0 shrinks onto)
        r0, r1 = (an.loop_spectral_radius(minv, law, DT, tau=t) for t in (0.0, DT))
        assert an.loop_spectral_radius(minv, law, DT, tau=1e-7) == pytest.approx(r0, abs=1e-4)
        assert an.loop_spectral_radius(minv, law, DT, tau=DT - 1e-7) == pytest.approx(r1, abs=1e-4)
        assert an.loop_spectral_radius(minv, law, DT, tau=0.3 * DT) == pytest.approx(
            an.spectral_radius(an.closed_loop(minv, law, DT, tau=0.3 * DT)), abs=1e-12)


def test_the_delayed_loops_decay_is_a_simulation_of_the_loop_with_the_command_landing_at_tau():
    """TJ on a 1-DOF mass, the command computed from the sample at t_n acting from t_n + τ (τ = 0.37 dt): the
    error simulated by hand decays at the analysis' spectral radius."""
    m, kp, kd, tau = 2.0, 400.0, 300.0, 0.37 * DT
    minv = np.array([[1 / m]])
    rho = an.spectral_radius(an.closed_loop(minv, form("tj", [kp], [kd]), DT, tau=tau))
    y, v, old = 1.0, 0.0, 0.0
    errors = []
    for _ in range(400):
        new = -kp * y - kd * v  # r = 0: e = −y, ė = −v
        for u, s in ((old, tau), (new, DT - tau)):
            y, v = y + v * s + u / m * s * s / 2, v + u / m * s
        old = new
        errors.append(np.hypot(y, v))
    late = np.array(errors[200:])
    measured = np.exp(np.polyfit(np.arange(late.size), np.log(late), 1)[0])  # the decay per period
    assert measured == pytest.approx(rho, rel=2e-3)
    assert rho > an.spectral_radius(an.closed_loop(minv, form("tj", [kp], [kd]), DT))  # the delay costs margin


def test_an_input_delay_that_is_no_time_is_refused():
    for bad in (-1e-3, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="input delay"):
            an.closed_loop(np.array([[0.5]]), form("tj", [30], [60]), DT, tau=bad)
