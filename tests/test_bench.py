"""python -m bench's own arithmetic and table (the benchmark runs themselves are CI's `--quick`, in
ci/wheel-stage.sh): the headline table's met/missed and before columns, the growth fit, the machine floor."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

MAIN = Path(__file__).resolve().parents[1] / "bench" / "__main__.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("mtjsim_bench", MAIN)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def row(text: str, label: str) -> list[str]:
    line = next(line for line in text.splitlines() if line.startswith(label))
    return line[len(label):].split()


def test_table_says_met_missed_and_dash_for_a_missing_figure(bench):
    figures = {"loop": {"realtime_factor_inproc_2link": 250.0, "realtime_factor_bus_2link": 40.0},
               "realtime": {"idle": {"deadline_misses": 0}}}
    text = bench.table(figures)
    assert row(text, "2-link in-process, × real time") == ["250", "≥", "200", "met"]
    assert row(text, "2-link lockstep over udp_multicast, × real time") == ["40", "≥", "60", "missed"]
    assert row(text, "realtime idle: deadline misses") == ["0", "=", "0", "met"]
    assert row(text, "14-DOF lockstep over udp_multicast, × real time") == ["–", "≥", "15", "–"]
    assert row(text, "14-DOF in-process, × real time") == ["–"]  # no target: no met column


def test_compare_puts_the_old_figures_in_a_before_column(bench):
    old = {"loop": {"realtime_factor_inproc_2link": 138.6}}
    new = {"loop": {"realtime_factor_inproc_2link": 250.0},
           "loop_14dof": {"realtime_factor_bus_14dof": 16.0}}
    text = bench.table(new, old)
    assert text.splitlines()[0].split() == ["figure", "before", "now", "target", "met"]
    assert row(text, "2-link in-process, × real time") == ["138.6", "250", "≥", "200", "met"]
    assert row(text, "14-DOF lockstep over udp_multicast, × real time") == ["–", "16", "≥", "15", "met"]


def test_growth_exponents_of_a_power_law(bench):
    ns = (2, 4, 8, 16, 32, 64)
    fit = bench._exponents({n: 2 * n**3 + 7 * n**2 for n in ns})
    assert 2.8 < fit["fit"] < 3.0 and 2.9 < fit["largest_pair"] < 3.0
    assert bench._exponents({n: 3.0 * n**2 for n in ns})["fit"] == pytest.approx(2.0)


def test_square_task_has_a_row_per_joint(bench, tmp_path):
    from controller.robot_model import RobotModel

    path = tmp_path / "chain8.xml"
    path.write_text(bench._chain_xml(8))
    model = RobotModel(path, task=bench.square_task(8))
    assert model.ntask == model.nv == 8


def test_machine_floor_reports_a_short_run(bench):
    floor = bench.machine_floor(5, 0.01)
    assert floor["seconds"] == pytest.approx(0.05)
    assert 0 <= floor["sleep_overshoot_p50_ms"] <= floor["sleep_overshoot_p99_ms"] <= floor["sleep_overshoot_max_ms"]
    assert 0 <= floor["busy_gap_p99_ms"] <= floor["busy_gap_max_ms"]
    assert floor["busy_gaps_over_0_5ms"] >= 0 and floor["sleep_deadline_misses"] >= 0


@pytest.mark.parametrize("args", [["--compare", "/nonexistent/old.json"], ["--only", "nosuch"]])
def test_bad_arguments_stop_before_any_run(args, tmp_path):
    done = subprocess.run([sys.executable, str(MAIN), *args], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    assert done.returncode == 2, done.stderr
    assert "error" in done.stderr and not done.stdout
