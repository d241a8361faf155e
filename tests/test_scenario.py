"""Scenario files and --set overrides: what they accept, and bad input exiting 2 naming file and key."""

from __future__ import annotations

import math

import pytest
from inproc_helpers import EXAMPLE1

from mtjsim.cli import main
from mtjsim.engine.plan import load_scenario
from mtjsim.engine.scenario import parse_override


def test_example1_is_the_fig4_case():
    s = load_scenario(EXAMPLE1)
    assert s.controller.law == "mtj" and s.controller.kp == [30.0, 30.0] and s.controller.kd == [60.0, 60.0]
    assert s.trajectory.kind == "eq31" and s.trajectory.omega == 1.0
    assert s.timing.dt == 0.01 and s.ticks == 1000
    assert s.actuators.tau_max == [math.inf, math.inf]


def test_overrides_are_toml_literals():
    assert parse_override("controller.law=tj") == ("controller.law", "tj")  # a bare word is a string
    assert parse_override("controller.kp=[150, 150]") == ("controller.kp", [150, 150])
    assert parse_override("trajectory.omega=0.05") == ("trajectory.omega", 0.05)
    assert parse_override("controller.accel_term=true") == ("controller.accel_term", True)
    assert parse_override('plant.fmu="my plant.fmu"') == ("plant.fmu", "my plant.fmu")
    s = load_scenario(EXAMPLE1, ["controller.law=tj", "controller.kp=150", "controller.kd=[300, 300]",
                                 "trajectory.omega=2"])
    assert s.controller.law == "tj" and s.controller.kp == [150.0, 150.0] and s.controller.kd == [300.0, 300.0]
    assert s.trajectory.omega == 2.0


def write(tmp_path, text: str):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return str(path)


BAD = [
    # (file text or None for example1.toml, overrides, words the message must contain)
    ("[controler]\nlaw = 'tj'\n", [], ["controler", "unknown section"]),
    ("[controller]\nlaws = 'tj'\n", [], ["controller.laws", "unknown key"]),
    ("[controller]\nlaw = 'pid'\n", [], ["controller.law", "'pid' is not one of ct, mtj, tj"]),
    ("[controller]\nkp = 'high'\n", [], ["controller.kp", "expected a number"]),
    ("[controller]\nkp = [30, 30, 30]\n", [], ["controller.kp", "needs 2 values", "got 3"]),
    ("[controller]\nkd = [60, -1]\n", [], ["controller.kd", "must be ≥ 0"]),
    ("[timing]\ndt = 0\n", [], ["timing.dt", "must be > 0"]),
    ("[timing]\ndt = -0.01\n", [], ["timing.dt", "must be > 0"]),
    ("[plant]\nq0 = [0.1]\nqd0 = [1, 2, 3]\n", [], ["plant.qd0", "needs 2 values"]),
    ("[plant]\nfmu = 'three_link'\n", [], ["plant.fmu", "unknown model 'three_link'"]),
    ("[noise]\nseed = 1.5\n", [], ["noise.seed", "expected an integer"]),
    ("[bus]\nfd = 'yes'\n", [], ["bus.fd", "expected true or false"]),
    ("[timing\ndt = 0.01\n", [], ["not valid TOML"]),
    ("controller = 3\n", [], ["controller", "expected a [controller] table"]),
    (None, ["controller.kp=[1,2,3]"], ["--set controller.kp=[1,2,3]", "controller.kp", "needs 2 values"]),
    (None, ["controller.kp"], ["--set controller.kp", "expected key=value"]),
    (None, ["controller.kp=[1,"], ["--set controller.kp=[1,", "not a TOML value"]),
    (None, ["timing.mode=sometimes"], ["timing.mode", "'sometimes' is not one of lockstep, realtime"]),
    (None, ["controller.law=ct", "controller.task_axes=[0]", "controller.kp=1", "controller.kd=1",
            "controller.e_max=1", "controller.edot_max=1", "trajectory.kind=hold", "trajectory.point=1"],
     ["controller.law", "ct needs as many task axes as joints"]),
    (None, ["controller.site=elbow"], ["controller.site", "no site 'elbow'"]),
    (None, ["actuators.tau_max=0"], ["actuators.tau_max", "must be > 0"]),
]


@pytest.mark.parametrize("text,overrides,words", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_input_exits_2_naming_the_key(tmp_path, capsys, text, overrides, words):
    path = write(tmp_path, text) if text is not None else str(EXAMPLE1)
    args = ["run", path, "--out", str(tmp_path / "out"), "--set", "engine=inproc"]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for word in words:
        assert word in err, (word, err)
    if text is not None:
        assert path in err  # names the file
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_missing_scenario_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml: no such file" in capsys.readouterr().err
