"""The paper's Example 2 cases: TJ, MB and MTJ on ``mtjsim/scenarios/example2.toml`` (Table III's gains),
the readings (the paper's 10 ms over the bus, evidence runs at 1 ms), and the actuator groups."""

from __future__ import annotations

from mtjsim import scenarios
from mtjsim.engine.plan import load_scenario
from mtjsim.studies.kit.ladder import continuous_sets

SCENARIO = scenarios.path("example2")
TJ_KP = [300.0] * 3 + [200.0] * 9 + [100.0] * 2  # Table III
CASES: dict[str, tuple[str, ...]] = {
    "tj": ("controller.law=tj", f"controller.kp={TJ_KP}", f"controller.kd={[2 * k for k in TJ_KP]}"),
    "mb": ("controller.law=ct",),  # the scenario's Table III MB/MTJ gains and 5 % model error
    "mtj": ("controller.law=mtj",),
}
LABELS = {"tj": "TJ", "mb": "MB", "mtj": "MTJ"}
PANELS = {"tj": "(a) TJ", "mb": "(b) MB", "mtj": "(c) MTJ"}  # the paper's Figs. 6 and 7
# The readings: the paper's 10 ms over the bus (the runs the claims are about), and evidence runs at
# 1 ms in-process, through the same channel, on an ideal channel (no quantisation), and also without
# actuator limits: each removes one thing the 10 ms runs have, so that a claim's failure can be traced.
# Sampled at 1 ms, MTJ's memory is the last tick's, 1 ms old (the labels say so); the paper's Δt_n is 10 ms:
# "1ms_memory10" is the 1 ms controller with MTJ reading F 10 ms back (TJ and MB have no memory: their runs are
# the "1ms" reading's). Under the continuous reading (CONTINUOUS) the laws are evaluated every substep, MTJ's
# memory F(t − 10 ms): the reading that reproduced Example 1.
MEMORY_DELAY = 0.01  # s: the paper's Δt_n
EVIDENCE = {
    "1ms": ("dt = 1 ms, in-process (MTJ memory 1 ms)", ("engine=inproc",)),
    "1ms_ideal": ("dt = 1 ms, ideal channel (MTJ memory 1 ms)", ("engine=inproc", "bus.ideal=true")),
    "1ms_ideal_unlimited": ("dt = 1 ms, ideal channel, no limits (MTJ memory 1 ms)",
                            ("engine=inproc", "bus.ideal=true", "actuators.tau_max=inf")),
    "1ms_memory10": ("dt = 1 ms, in-process, MTJ memory 10 ms",
                     ("engine=inproc", f"timing.memory_delay={MEMORY_DELAY}")),
}
MEMORY_ONLY = {"1ms_memory10": "1ms"}  # a reading whose laws without a memory are another reading's runs
CONTINUOUS = continuous_sets(MEMORY_DELAY)
# The continuous reading's ladder of substeps (s), coarse to fine, each dividing the 10 ms memory delay.
CONTINUOUS_STEPS = (5e-4, 2.5e-4, 1.25e-4)
THRUSTERS, TORQUES, JOINTS = slice(0, 3), slice(3, 6), slice(6, 14)
COND_EVERY = 10  # cond(J) from every 10th tick's true state





def scenario(sets: tuple[str, ...] = ()):
    return load_scenario(SCENARIO, list(sets))
