"""The linear analysis along the manoeuvre (mtjsim/studies/paper_example2/along.py): its dominant mode is the
sampled loop's (against python-control's closed loop), at t = 0 it gives the start's analysis, and it sees the
arms move after the switch (the loop changes there and not before)."""

from __future__ import annotations

import numpy as np
import pytest

from controller import analysis as an
from controller.law import LinearForm
from controller.tj import TransposeJacobian
from mtjsim.studies.paper_example2 import along as al
from mtjsim.studies.paper_example2.cases import CASES
from mtjsim.studies.paper_example2.evidence import linear_analysis


def test_the_dominant_mode_is_the_closed_loops_and_names_the_axis_that_carries_it():
    minv = np.diag([1.0, 1.0 / 0.2, 0.5])  # the second axis is light: Kd·dt/m is largest there
    law = LinearForm(TransposeJacobian, kp=np.full(3, 40.0), kd=np.full(3, 80.0))
    for dt in (0.001, 0.01, 0.03):
        mode = an.dominant_mode(minv, law, dt)
        assert mode.radius == pytest.approx(an.spectral_radius(an.closed_loop(minv, law, dt)), rel=1e-12)
        assert mode.axis == 1
    unstable = an.dominant_mode(minv, law, 0.03)  # Kd·dt/m = 12 on the light axis: an oscillation at Nyquist
    assert unstable.radius > 1 and unstable.rate_per_s == pytest.approx(np.log(unstable.radius) / 0.03)
    assert unstable.frequency_hz == pytest.approx(1 / (2 * 0.03), rel=1e-9)


@pytest.fixture(scope="module")
def manoeuvre():
    return al.reference_states(duration=66.0)


def test_at_the_start_it_gives_the_start_analysis_and_it_sees_the_arms_move_after_the_switch(manoeuvre):
    times, qs = manoeuvre
    assert times[0] == 0.0 and np.allclose(np.diff(times), al.EVERY) and len(times) == 132
    start = linear_analysis((0.01,))
    for law, sets in CASES.items():
        rows = al.along(sets, 0.01, times, qs)
        rho = np.array([r["spectral_radius"] for r in rows])
        assert rho[0] == pytest.approx(start[law]["10ms"]["spectral_radius"], rel=1e-9), law
        before, after = rho[times < 58.0], rho[times >= 59.0]
        summary = al.summary(rows, 58.0)
        assert summary["stable_everywhere"] is False  # Table III's loops: unstable at 10 ms
        if law == "mb":  # the decoupled loop does not depend on the configuration: Kd·dt = 3 everywhere
            assert np.ptp(rho) < 1e-9
            continue
        # the arms are held before the switch (the base's motion leaves the loop as it is); after it they reach
        assert np.ptp(before) < 1e-4 * before.mean(), law
        assert np.ptp(after) > 1e-2 * after.mean(), law
        assert summary["from_switch"]["max_spectral_radius"] == pytest.approx(after.max())
        assert summary["from_switch"]["axis"] == "angle ee2 arm2_link1 y"  # the light wrist (the stand-in's)
