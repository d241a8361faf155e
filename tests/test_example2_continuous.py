"""Example 2 under the continuous reading (the law every substep h, MTJ's memory F(t − 10 ms)): the engine's
loop against an independent one written here — MuJoCo's own RK4 step (no FMU, no engine), the law called
directly, the memory a ring of D = 10 ms / h past evaluations, the base's body-frame forces rotated by hand —
equal at every h, and converging as h halves."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from mtjsim import scenarios
from mtjsim.engine.execute import run
from mtjsim.engine.plan import initial_q, load_scenario, make_law, make_plan, make_reference, plant_spec
from mtjsim.engine.results import read_ticks
from mtjsim.studies.paper_example2.cases import CASES, CONTINUOUS
from plant_fmu.build import model_xml

DURATION = 1.0
STEPS = (1e-3, 5e-4, 2.5e-4)


def sets(h: float) -> list[str]:
    # no limits: the loop alone (the actuation map then cancels: what the law asks is what the plant gets)
    return [*CONTINUOUS, f"timing.substep={h}", "timing.substep_check=false", "actuators.tau_max=inf",
            f"timing.duration={DURATION}",
            *CASES["mtj"]]


def independent(h: float) -> tuple[np.ndarray, np.ndarray]:
    """(q, the actuator commands) at every 10 ms tick of the continuous MTJ loop, stepped here."""
    s = load_scenario(scenarios.path("example2"), sets(h))
    spec = plant_spec(s, build=False)
    law, reference = make_law(s, spec), make_reference(s)
    m = mujoco.MjModel.from_xml_path(str(model_xml("free_flyer")))
    m.opt.timestep, m.opt.integrator = h, mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    d.qpos[:] = initial_q(s, spec)
    delay = round(0.01 / h)  # the memory is the law's own output `delay` evaluations ago; a tick is as many
    ring = [law.initial_memory()] * delay
    qs, commands = [], []
    for i in range(round(DURATION / h)):
        t = i * h
        cmd, ring[i % delay] = law.compute(t, d.qpos.copy(), d.qvel.copy(), reference.sample(t), ring[i % delay])
        if i % delay == 0:
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, d.qpos[3:7])
            u = np.array(cmd.tau)
            u[:3] = rot.reshape(3, 3).T @ u[:3]  # thrusters along the base's body axes (torques already are)
            qs.append(d.qpos.copy())
            commands.append(u)
        d.qfrc_applied[:] = cmd.tau
        mujoco.mj_step(m, d)
    return np.array(qs), np.array(commands)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for h in STEPS:
        folder = tmp_path_factory.mktemp(f"h{h * 1e3:g}ms")
        r = run(make_plan(load_scenario(scenarios.path("example2"), sets(h))), folder, plots=False)
        assert r.ok, r.failure
        t = read_ticks(folder / "ticks.csv")
        out[h] = (np.column_stack([t[f"q[{i}]"] for i in range(1, 16)]),
                  np.column_stack([t[f"tau_cmd[{i}]"] for i in range(1, 15)]))
    return out


def test_the_engines_continuous_loop_is_the_independent_one_at_every_step(runs):
    for h in STEPS:
        q, cmd = independent(h)
        q_engine, cmd_engine = runs[h]
        assert q_engine.shape == q.shape == (100, 15)
        np.testing.assert_allclose(q_engine, q, rtol=0, atol=1e-10, err_msg=f"h = {h}")
        # (round-off of 1e-12 in q grows with the loop, which MTJ with this memory does: about 1e-9 N by 1 s)
        np.testing.assert_allclose(cmd_engine, cmd, rtol=1e-6, atol=1e-9, err_msg=f"h = {h}")


def test_the_continuous_reading_converges_as_the_step_halves(runs):
    diffs = [np.abs(runs[a][0] - runs[b][0]).max() for a, b in itertools.pairwise(STEPS)]
    assert diffs[0] > 0
    assert diffs[1] < diffs[0] / 1.5, diffs  # the hold's first-order error: about halves with h
    commands = [np.abs(runs[a][1] - runs[b][1]).max() for a, b in itertools.pairwise(STEPS)]
    assert commands[1] < commands[0] / 1.5, commands
