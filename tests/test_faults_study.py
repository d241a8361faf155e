"""``mtjsim faults``: the fault matrix as a study — its report, its target, and rows that reproduce."""

from __future__ import annotations

import json

import pytest
from inproc_helpers import EXAMPLE1, assert_tables_consistent, mtjsim

pytestmark = pytest.mark.slow  # about 2 minutes: 16 runs of 4 s over the bus


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults")
    r = mtjsim("faults", str(EXAMPLE1), "--quick", "--set", "timing.duration=4", "--out", str(out), timeout=1200)
    assert r.returncode == 0, r.stderr
    return out, r.stdout, json.loads((out / "faults.json").read_text())


def test_the_matrix_has_every_fault_its_outcome_and_counts(matrix):
    out, _, data = matrix
    rows = data["laws"]["mtj"]["rows"]
    faults = {r["fault"] for r in rows}
    assert {"none", "command_drop", "sensor_drop", "command_corrupt", "command_replay", "command_duplicate",
            "command_burst", "command_delay", "sensor_delay", "reorder", "bus_off controller", "bus_off plant",
            "stuck sensor", "controller paused", "controller crash"} <= faults
    by = {r["fault"]: r for r in rows}
    assert by["none"]["ratio"] == 1.0 and by["none"]["outcome"] == "completed"
    assert by["controller crash"]["outcome"] == "stopped safely"
    assert by["bus_off controller"]["outcome"] == "completed, safe state"
    for r in rows:
        if r["fault"] not in ("none", "controller crash"):
            assert r["outcome"].startswith("completed"), r
            assert r["injected"] > 0 and r["detected"] > 0, r  # every fault injected was seen
    # the faults that cannot change a lockstep run do not: the same steady error as the fault-free run
    for name in ("command_duplicate", "command_replay", "reorder", "controller paused"):
        assert by[name]["steady_m"] == by["none"]["steady_m"], name
    assert (out / "faults.png").stat().st_size > 1000
    assert "data:image/png;base64," in (out / "faults.html").read_text()


def test_the_target_is_computed_and_reported_as_it_is(matrix):
    out, stdout, data = matrix
    t = data["target"]["mtj"]
    target_row = next(r for r in data["laws"]["mtj"]["rows"] if "5 % of sets" in r["case"])
    assert t["ratio"] == target_row["ratio"] and t["holds"] == (t["ratio"] <= 2.0)
    verdict = "holds" if t["holds"] else "does NOT hold"
    assert verdict in stdout and verdict in (out / "faults.md").read_text()
    assert_tables_consistent((out / "faults.md").read_text())
    # the context the report gives for it: the linearised loop with and without a tick of delay
    analysis = data["laws"]["mtj"]["delay_analysis"]
    assert analysis["with_delay"] > analysis["without_delay"] > 0


def test_a_row_reproduces_with_mtjsim_run_and_its_overrides(matrix, tmp_path):
    _, _, data = matrix
    row = next(r for r in data["laws"]["mtj"]["rows"] if r["fault"] == "command_burst")
    sets = [a for s in ["timing.duration=4", "faults.seed=1", *row["set"]] for a in ("--set", s)]
    r = mtjsim("run", str(EXAMPLE1), *sets, "--out", str(tmp_path), "--no-plots", timeout=600)
    assert r.returncode == 0, r.stderr
    again = json.loads((tmp_path / "summary.json").read_text())
    assert again["rms_error_steady_m"] == row["steady_m"]
