"""The textbook closed-form dynamics of a planar two-link arm, written independently of MuJoCo.

H(q) q̈ + C(q, q̇) = τ with point-free links of mass m_i, centre of mass at l_ci from joint i and
inertia I_i about it (Craig, Spong): q2 is the elbow angle relative to link 1.
"""

from __future__ import annotations

import numpy as np

# The paper's Example 1 with centres of mass at mid-link (plant_fmu/models/README.md).
M1, M2, L1, L2, LC1, LC2, I1, I2 = 4.0, 3.0, 1.0, 1.0, 0.5, 0.5, 0.333, 0.30


def mass_matrix(q: np.ndarray) -> np.ndarray:
    c2 = np.cos(q[1])
    h11 = M1 * LC1**2 + I1 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2) + I2
    h12 = M2 * (LC2**2 + L1 * LC2 * c2) + I2
    h22 = M2 * LC2**2 + I2
    return np.array([[h11, h12], [h12, h22]])


def bias(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, q̇): Coriolis and centrifugal terms (no gravity in the horizontal plane)."""
    h = M2 * L1 * LC2 * np.sin(q[1])
    return np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])


def rhs(t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    q, qd = x[:2], x[2:]
    qdd = np.linalg.solve(mass_matrix(q), tau - bias(q, qd))
    return np.concatenate([qd, qdd])


def energy(q: np.ndarray, qd: np.ndarray) -> float:
    return 0.5 * float(qd @ mass_matrix(q) @ qd)


def tip(q: np.ndarray) -> np.ndarray:
    return np.array([L1 * np.cos(q[0]) + L2 * np.cos(q[0] + q[1]), L1 * np.sin(q[0]) + L2 * np.sin(q[0] + q[1])])


def jacobian(q: np.ndarray) -> np.ndarray:
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12]])


def jdot_qd(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """J̇ q̇ for the planar arm, differentiated by hand."""
    w1, w12 = qd[0], qd[0] + qd[1]
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    c12, s12 = np.cos(q[0] + q[1]), np.sin(q[0] + q[1])
    return np.array([-L1 * c1 * w1**2 - L2 * c12 * w12**2, -L1 * s1 * w1**2 - L2 * s12 * w12**2])
