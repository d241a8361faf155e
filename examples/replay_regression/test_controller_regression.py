"""A controller regression test for CI: the current controller, fed the plant frames of a stored run, must give
the commands that run recorded (docs/replay.md, "A regression test").

``recorded/`` holds the run's CAN log and its resolved scenario (made by ``record.sh``). The replay builds a fresh
controller from that scenario with the controller code installed now, feeds it the recorded sensor sets tick by
tick, and compares its commands with the recorded ones signal by signal: a change of the law, the trajectory, the
robot model or the codec that moves a command by more than its resolution fails the first test, naming the tick
and the signal. An intended change: run ``record.sh`` again and commit the new log with it.
"""

from pathlib import Path

import mtjsim

RECORDED = Path(__file__).resolve().parent / "recorded"


def test_the_controller_gives_the_recorded_commands():
    r = mtjsim.replay(RECORDED / "bus.blf", "controller")
    assert r.ok, "\n".join(r.lines())  # the first divergence (tick, signal, recorded, replayed) and the max errors
    assert r.frames_identical  # byte for byte too (E2E CRC and counter included)


def test_the_replay_catches_a_gain_moved_by_one_percent():
    # what the first test would say of a controller whose Kp_2 had moved by 1 % (a canary: the check can fail)
    r = mtjsim.replay(RECORDED / "bus.blf", "controller", set={"controller.kp": [30.0, 30.3]})
    assert not r.ok and r.divergence is not None and r.divergence.signal in ("tau1", "tau2")
