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
