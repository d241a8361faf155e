"""TJ, MTJ and CT against hand-computed values and against what the paper says they do."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from two_link_reference import bias, jacobian, jdot_qd, mass_matrix, tip

from bridge.params import NoOptions
from controller.ct import CtOptions
from controller.errors import ConfigError
from controller.law import LawConfig
from controller.laws import LAWS, make_law
from controller.mtj import MtjOptions, regulating_factor
from controller.robot_model import RobotModel
from controller.trajectory import Hold, PaperEq31, Reference
from plant_fmu.build import model_xml

ARM = model_xml("two_link")
Q = np.array([0.3, 1.1])
QD = np.array([0.7, -0.4])
REF = Reference(x=np.array([1.2, 1.1]), xd=np.array([-0.3, 0.4]), xdd=np.array([0.5, -0.2]))
KP, KD = np.array([30.0, 20.0]), np.array([60.0, 45.0])


def config(**kw) -> LawConfig:
    """A law's configuration: gains, dt, and the keyword options of the law they belong to."""
    kp, kd, dt = kw.pop("kp", KP), kw.pop("kd", KD), kw.pop("dt", 0.01)
    options = NoOptions()
    for cls in (MtjOptions, CtOptions):
        if kw and set(kw) <= {f.name for f in dataclasses.fields(cls)}:
            options = cls(**{k: list(v) if isinstance(v, np.ndarray) else v for k, v in kw.items()})
    return LawConfig(kp=kp, kd=kd, dt=dt, options=options)


@pytest.fixture(scope="module")
def arm() -> RobotModel:
    return RobotModel(ARM)


def hand_error(q=Q, qd=QD, ref=REF):
    return ref.x - tip(q), ref.xd - jacobian(q) @ qd


def test_registry_lists_valid_names(arm):
    assert set(LAWS) == {"tj", "mtj", "ct"}
    with pytest.raises(ConfigError, match=r"controller\.law: unknown control law 'pid'; valid: ct, mtj, tj"):
        make_law("pid", arm, config())


def test_tj_by_hand(arm):
    e, ed = hand_error()
    expected = jacobian(Q).T @ (KP * e + KD * ed)
    out, memory = make_law("tj", arm, config()).compute(0.0, Q, QD, REF, None)
    np.testing.assert_allclose(out.tau, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out.e, e, atol=1e-14)
    assert memory is None and not out.k.any()


def test_mtj_by_hand_two_steps(arm):
    law = make_law("mtj", arm, config(k_mode="exp", e_max=np.array([0.5, 0.2]), edot_max=np.array([2.0, 1.0])))
    e1, ed1 = hand_error()
    out1, mem = law.compute(0.0, Q, QD, REF, law.initial_memory())
    f1 = KP * e1 + KD * ed1  # first step: k = 0, the TJ command
    np.testing.assert_allclose(out1.tau, jacobian(Q).T @ f1, rtol=1e-12)
    assert not out1.k.any()
    q2, qd2 = Q + 0.01 * QD, QD + np.array([0.05, -0.02])
    e2, ed2 = hand_error(q2, qd2)
    k = np.exp(-(np.abs(e2) / [0.5, 0.2] + np.abs(ed2) / [2.0, 1.0]))  # eq. (15b)
    f2 = KP * e2 + KD * ed2 + k * f1  # eq. (16)
    out2, _ = law.compute(0.01, q2, qd2, REF, mem)
    np.testing.assert_allclose(out2.k, k, rtol=1e-12)
    np.testing.assert_allclose(out2.tau, jacobian(q2).T @ f2, rtol=1e-12)
    assert 0 < k.min() < k.max() < 1


def test_mtj_torque_memory_by_hand(arm):
    law = make_law("mtj", arm, config(k_mode="one", mtj_memory="torque"))
    out1, mem = law.compute(0.0, Q, QD, REF, None)
    q2 = Q + 0.02
    e2, ed2 = hand_error(q2, QD)
    out2, _ = law.compute(0.01, q2, QD, REF, mem)
    np.testing.assert_allclose(out2.tau, jacobian(q2).T @ (KP * e2 + KD * ed2) + out1.tau, rtol=1e-12)


def test_mtj_acceleration_term_by_hand(arm):
    law = make_law("mtj", arm, config(k_mode="zero", accel_term=True, dt=0.01))
    _, mem = law.compute(0.0, Q, QD, REF, None)
    qd2 = QD + np.array([0.1, 0.2])
    e2, ed2 = hand_error(Q, qd2)
    _, ed1 = hand_error()
    out2, _ = law.compute(0.01, Q, qd2, REF, mem)
    bracket = (ed2 - ed1) / 0.01 + KD * ed2 + KP * e2  # eq. (12a) with k = 0
    np.testing.assert_allclose(out2.tau, jacobian(Q).T @ bracket, rtol=1e-12)


def test_regulating_factor_modes():
    e, ed = np.array([0.01, 0.3]), np.array([0.05, 0.0])
    emax, edmax = np.array([0.1, 0.1]), np.array([0.1, 0.1])
    np.testing.assert_allclose(regulating_factor("exp", e, ed, emax, edmax), [math.exp(-0.6), math.exp(-3.0)])
    np.testing.assert_array_equal(regulating_factor("switch", e, ed, emax, edmax), [1.0, 0.0])  # eq. (14)
    np.testing.assert_array_equal(regulating_factor("one", e, ed, emax, edmax), [1.0, 1.0])
    np.testing.assert_array_equal(regulating_factor("zero", e, ed, emax, edmax), [0.0, 0.0])


def test_mtj_with_k_zero_is_tj_bit_for_bit(arm):
    tj = make_law("tj", arm, config())
    mtj = make_law("mtj", arm, config(k_mode="zero"))
    mem = None
    rng = np.random.default_rng(3)
    for n in range(50):
        q, qd = Q + rng.normal(0, 0.3, 2), QD + rng.normal(0, 0.3, 2)
        a, _ = tj.compute(n * 0.01, q, qd, REF, None)
        b, mem = mtj.compute(n * 0.01, q, qd, REF, mem)
        assert np.array_equal(a.tau, b.tau)


def test_ct_by_hand(arm):
    e, ed = hand_error()
    u = REF.xdd + KD * ed + KP * e
    qdd = np.linalg.solve(jacobian(Q), u - jdot_qd(Q, QD))
    expected = mass_matrix(Q) @ qdd + bias(Q, QD)
    out, _ = make_law("ct", arm, config()).compute(0.0, Q, QD, REF, None)
    np.testing.assert_allclose(out.tau, expected, rtol=1e-10)
    assert not out.ill_conditioned


def test_ct_exact_model_linearises_the_error(arm):
    """With the exact model, the task acceleration the command produces is ẍ_des + Kd ė + Kp e, so the
    error obeys ë + Kd ė + Kp e = 0 at every sample (checked through the closed-form dynamics)."""
    law = make_law("ct", arm, config())
    rng = np.random.default_rng(7)
    for _ in range(20):
        q, qd = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2)
        if abs(np.sin(q[1])) < 0.2:
            continue  # near the elbow singularity
        out, _ = law.compute(0.0, q, qd, REF, None)
        qdd = np.linalg.solve(mass_matrix(q), out.tau - bias(q, qd))
        xdd = jacobian(q) @ qdd + jdot_qd(q, qd)
        e, ed = hand_error(q, qd)
        np.testing.assert_allclose(REF.xdd - xdd + KD * ed + KP * e, 0.0, atol=1e-9)


def test_ct_model_error_scales_the_mass_terms():
    wrong = make_law("ct", RobotModel(ARM, mass_error=0.1), config())
    exact = make_law("ct", RobotModel(ARM), config())
    a, _ = wrong.compute(0.0, Q, QD, REF, None)
    b, _ = exact.compute(0.0, Q, QD, REF, None)
    # every body's mass and inertia +10 % with centres of mass fixed: H and C scale by exactly 1.1
    np.testing.assert_allclose(a.tau, 1.1 * b.tau, rtol=1e-12)


def test_ct_reports_singularity_instead_of_garbage(arm):
    q = np.array([0.4, 0.0])  # arm stretched: J is singular
    out, _ = make_law("ct", arm, config()).compute(0.0, q, QD, REF, None)
    assert out.ill_conditioned
    assert np.all(np.isfinite(out.tau)) and np.abs(out.tau).max() < 1e6
    tj, _ = make_law("tj", arm, config()).compute(0.0, q, QD, REF, None)  # TJ never fails computationally
    assert np.all(np.isfinite(tj.tau))


def test_gain_validation(arm):
    with pytest.raises(ValueError, match=r"controller\.kp: needs 2 values"):
        make_law("tj", arm, config(kp=np.array([1.0, 2.0, 3.0])))
    with pytest.raises(ValueError, match=r"controller\.kd: must be ≥ 0"):
        make_law("tj", arm, config(kd=np.array([1.0, -2.0])))
    with pytest.raises(ValueError, match="unknown k_mode 'half'"):
        make_law("mtj", arm, config(k_mode="half"))


def test_kinematics_against_finite_differences(arm):
    rng = np.random.default_rng(11)
    for _ in range(10):
        q, qd = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        ev = arm.evaluate(q, qd, dynamics=True)
        np.testing.assert_allclose(ev.x, tip(q), atol=1e-12)
        h = 1e-6
        fd = np.column_stack([(arm.evaluate(q + h * np.eye(2)[i], qd).x - arm.evaluate(q - h * np.eye(2)[i], qd).x)
                              / (2 * h) for i in range(2)])
        np.testing.assert_allclose(ev.J, fd, atol=1e-8)
        # J̇q̇ = d/dt (J(q(t))) q̇ along q(t) = q + t q̇
        fd_jdot = (arm.evaluate(q + h * qd, qd).J - arm.evaluate(q - h * qd, qd).J) / (2 * h) @ qd
        np.testing.assert_allclose(ev.Jdot_qd, fd_jdot, atol=1e-7)
        np.testing.assert_allclose(ev.H, mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(ev.C, bias(q, qd), atol=1e-12)


def test_eq31_against_its_formula():
    w = 1.7
    traj = PaperEq31(omega=w)
    r = math.sqrt(2)
    for t in np.linspace(0, 7, 15):
        ref = traj.sample(t)
        np.testing.assert_allclose(ref.x, [r * math.cos(w * t + math.pi / 4) + 0.1 * math.sin(5 * w * t),
                                           r * math.sin(w * t + math.pi / 4) + 0.1 * math.sin(5 * w * t)], atol=1e-15)
        h = 1e-5
        np.testing.assert_allclose(ref.xd, (traj.sample(t + h).x - traj.sample(t - h).x) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(ref.xdd, (traj.sample(t + h).xd - traj.sample(t - h).xd) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(traj.sample(0.0).x, [1.0, 1.0], atol=1e-15)  # the tip at q = (0, π/2)
    np.testing.assert_array_equal(Hold((0.5, 0.2)).sample(3.0).xd, [0.0, 0.0])


def test_mtj_constant_k_by_hand_and_in_its_linear_form(arm):
    """k_mode = const: F_n = Kp e + Kd ė + k_const F_{n−1} (k = 0 at the first step); the linear form
    carries the same k (the analysis' constant k), and k_const = 1 is k_mode = one bit for bit."""
    law = make_law("mtj", arm, config(k_mode="const", k_const=0.7))
    out1, mem = law.compute(0.0, Q, QD, REF, None)
    assert not out1.k.any()
    q2 = Q + 0.02
    e2, ed2 = hand_error(q2, QD)
    out2, _ = law.compute(0.01, q2, QD, REF, mem)
    np.testing.assert_allclose(out2.tau, jacobian(q2).T @ (KP * e2 + KD * ed2 + 0.7 * out1.force), rtol=1e-12)
    np.testing.assert_array_equal(out2.k, [0.7, 0.7])
    assert law.linear_form(None).k == 0.7
    one, const = make_law("mtj", arm, config(k_mode="one")), make_law("mtj", arm, config(k_mode="const", k_const=1.0))
    ma = mb = None
    for n in range(20):
        a, ma = one.compute(n * 0.01, Q + 0.01 * n, QD, REF, ma)
        b, mb = const.compute(n * 0.01, Q + 0.01 * n, QD, REF, mb)
        assert np.array_equal(a.tau, b.tau)
