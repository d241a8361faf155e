"""The Python API (docs/python-api.md): results as objects, the same runs and errors as the CLI, and the
document's examples run as they are written."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

import mtjsim
from mtjsim.engine.scenario import ScenarioError, parse_override, toml_literal

DOC = Path(__file__).resolve().parents[1] / "docs" / "python-api.md"
TICKS_COLUMNS = ["t", "q[1]", "q[2]", "qd[1]", "qd[2]", "q_meas[1]", "q_meas[2]", "qd_meas[1]", "qd_meas[2]",
                 "x[1]", "x[2]", "x_des[1]", "x_des[2]", "e[1]", "e[2]", "tau_cmd[1]", "tau_cmd[2]", "tau[1]",
                 "tau[2]", "k[1]", "k[2]", "cmd_age"]


def test_run_returns_the_summary_and_the_ticks_and_the_bus_run_equals_it(tmp_path):
    inproc = mtjsim.run("example1", set={"engine": "inproc", "timing.duration": 1.0})
    assert isinstance(inproc.ticks, pd.DataFrame) and len(inproc.ticks) == 100
    assert list(inproc.ticks.columns) == TICKS_COLUMNS
    assert inproc.ok and inproc.summary["ticks"] == 100 and inproc.summary["engine"] == "inproc"
    assert (inproc.out / "ticks.csv").is_file()  # the temporary folder lives as long as the result
    bus = mtjsim.run("example1", set={"timing.duration": 1.0}, out=tmp_path / "bus")
    assert bus.out == tmp_path / "bus" and bus.summary["engine"] == "can" and bus.summary["frames_tx"] > 0
    pd.testing.assert_frame_equal(bus.ticks, inproc.ticks)
    assert (tmp_path / "bus" / "errors.png").is_file()  # plots when out is given
    on_disk = pd.read_csv(tmp_path / "bus" / "ticks.csv")
    pd.testing.assert_frame_equal(on_disk, bus.ticks)


def test_bad_input_raises_the_cli_s_scenario_error_before_anything_runs(tmp_path):
    with pytest.raises(ScenarioError, match=r"controller\.law: 'pid' is not one of") as err:
        mtjsim.run("example1", set={"controller.law": "pid"}, out=tmp_path / "x")
    assert isinstance(err.value, mtjsim.BadInput) and isinstance(err.value, mtjsim.MtjsimError)
    assert err.value.key == "controller.law" and not (tmp_path / "x").exists()
    with pytest.raises(ScenarioError, match="no such file"):
        mtjsim.run(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="not a scenario value"):
        mtjsim.run("example1", set={"timing.duration": object()})


def test_a_failed_run_raises_run_failed_with_its_partial_result():
    sets = {"engine": "inproc", "timing.duration": 1.0, "plant.h": 0.5, "timing.dt": 1.0}
    # a step of 0.5 s at the paper's gains diverges: the FMU reports it, the run stops part-way
    with pytest.raises(mtjsim.RunFailed) as err:
        mtjsim.run("example1", set={**sets, "timing.duration": 50.0, "controller.kp": [1e6, 1e6]})
    partial = err.value.result
    assert not partial.ok and partial.failure and len(partial.ticks) < 50
    assert partial.summary["partial"] is True


def test_a_resolved_scenario_is_run_as_it_is_with_more_keys_set():
    s = mtjsim.load("example1", {"engine": "inproc", "timing.duration": 0.5})
    assert s.ticks == 50
    r = mtjsim.run(s, set={"controller.law": "tj"})
    assert r.summary["law"] == "tj" and len(r.ticks) == 50


@pytest.mark.parametrize("value", [1, -2.5, 1e-300, float("inf"), True, "tj", "a b \"c\"", [1.0, 2.0],
                                   {"fd": True, "n": 3}, [0, 1]])
def test_a_python_value_survives_the_toml_literal(value):
    assert parse_override(f"k={toml_literal(value)}")[1] == value


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_documents_examples_run_as_written(capsys):
    blocks = _blocks()
    assert len(blocks) >= 5
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(DOC), "exec"), namespace)  # each block, in order, in one namespace
    printed = capsys.readouterr().out
    assert "controller.law - 'pid' is not one of" in printed
    assert re.search(r"spectral radius \d\.\d{4} (stable|unstable)", printed)


def test_paper_and_sweep_return_their_documents(tmp_path):
    p = mtjsim.paper("example2", quick=True, duration=0.5, interface="inproc")
    assert (p.out / "example2.md").is_file() and (p.out / "example2.html").is_file()
    assert p.data["duration_s"] == 0.5 and set(p.data["claims_matrix"]["readings"]) == {"10ms"}
    with pytest.raises(mtjsim.BadInput, match="no study 'example3'"):
        mtjsim.paper("example3")
    spec = tmp_path / "two.toml"
    spec.write_text('scenario = "example1"\nset = ["engine=inproc", "timing.duration=0.2"]\n'
                    '[grid]\n"controller.kp" = [20, 30]\n')
    s = mtjsim.sweep(spec, out=tmp_path / "sweep", serial=True, set={"noise.seed": 3})
    assert s.out == tmp_path / "sweep" and (s.out / "results.parquet").is_file()
    assert s.data["counts"]["ok"] == 2
    assert [[x for x in p["set"] if x.startswith("controller.kp")] for p in s.data["points"]] == [
        ["controller.kp=20"], ["controller.kp=30"]]
    assert all("noise.seed=3" in p["set"] for p in s.data["points"])  # set= applies to every point
    with pytest.raises(mtjsim.BadInput):
        mtjsim.sweep(tmp_path / "missing.toml", serial=True)
