"""python -m bench: what it could get wrong, on constructed measurements (the benchmark runs themselves are
CI's `--quick`, in ci/wheel-stage.sh; nothing here measures or asserts a speed): a ratio is taken from the two
figures measured side by side in one run, interleaved, in the units its name says; every figure the headline
table names is one the sections write, and the --json file has it; --compare puts the old file's figure of the
same path in the before column and judges the target on the new one; the machine floor's counts and windows;
the growth fit."""

from __future__ import annotations

import importlib.util
import json
import statistics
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


class ScriptedClock:
    """A WallClock whose ticks wake `late[n]` s late, and a perf_counter that returns `times` in turn."""

    def __init__(self, late, times=()):
        self.late, self.times = list(late), iter(times)

    def wait(self, n):
        return self.late[n]

    def __call__(self):
        return next(self.times)


def test_machine_floor_counts_misses_gaps_and_windows(bench):
    dt = 0.01
    late = [0.001, 0.002, 0.0105, 0.003, 0.02]  # two ticks a whole period late or more: deadline misses
    # the busy loop: reads 5 µs apart (no gap), then gaps ending in windows 0, 0, 1, 1, 2, 3, 4 and, past the
    # end (5 ticks = 50 ms), a last one counted in the last window
    times = [0.0, 0.000005, 0.00001, 0.0025, 0.0045, 0.0147, 0.015, 0.028, 0.035, 0.049, 0.0505]
    floor = bench.machine_floor(5, dt, wall_clock=ScriptedClock(late), clock=ScriptedClock((), times))
    assert floor["seconds"] == pytest.approx(0.05)
    assert floor["sleep_deadline_misses"] == 2
    assert floor["sleep_overshoot_max_ms"] == pytest.approx(20.0)
    assert floor["sleep_overshoot_p50_ms"] == pytest.approx(3.0)
    # gaps above 10 µs: 2.49 ms, 2.0, 10.2, 0.3, 13.0, 7.0, 14.0, 1.5 ms; over 0.5 ms: all but the 0.3 ms one
    assert floor["busy_gaps_over_0_5ms"] == 7
    # per 10 ms window the largest gap, in ms: window 4 holds the 14 ms gap ending at 49 ms
    assert floor["busy_gap_max_ms"] == pytest.approx(14.0)


def _loop_bench(bench, monkeypatch, walls: dict[str, list[float]]):
    """bench.loop on constructed runs: each kind's r-th run reports walls[kind][r]; the calls in order."""
    calls = []

    def fake_run(scenario, out, *sets):
        kind = "inproc" if "engine=inproc" in sets else next(s.split("=")[1] for s in sets if s.startswith("bus.inter"))
        r = sum(k == kind for k, _ in calls)
        calls.append((kind, sets))
        summary = {"wall_s": walls[kind][r]}
        if kind == "udp_multicast":
            summary.update({n: {"cost_us_per_tick": {"fmu": 100.0 * (r + 1), "codec": 10.0 + r},
                                "max_rss_kb": 1000 * (r + 1) + (n == "plant")} for n in bench.NODES})
        return summary

    monkeypatch.setattr(bench, "_run", fake_run)
    return calls


def test_a_loop_ratio_comes_from_the_runs_side_by_side_in_one_run(bench, monkeypatch, tmp_path):
    # per-run ratios bus/inproc 30, 2, 0.5 (median 2); means 4.33 and 13: the ratio of the medians is 2.5
    walls = {"inproc": [1.0, 2.0, 10.0], "udp_multicast": [30.0, 4.0, 5.0], "virtual": [3.0, 1.0, 2.0]}
    calls = _loop_bench(bench, monkeypatch, walls)
    fig = bench.loop(tmp_path, "2link", 200, 3)
    # interleaved: every repetition runs each kind once, in the same order, on the same simulated time
    assert [k for k, _ in calls] == ["inproc", "udp_multicast", "virtual"] * 3
    assert all("timing.duration=2.0" in sets for _, sets in calls)
    sim = 200 * 0.01
    assert fig["realtime_factor_inproc_2link"] == pytest.approx(sim / 2.0)
    assert fig["realtime_factor_bus_2link"] == pytest.approx(sim / 5.0)
    assert fig["realtime_factor_virtual_2link"] == pytest.approx(sim / 2.0)
    assert fig["bus_over_inproc_2link"] == pytest.approx(5.0 / 2.0)
    assert fig["us_per_tick"] == pytest.approx({"inproc": 1e4, "udp_multicast": 2.5e4, "virtual": 1e4})  # µs
    # the nodes' costs: the median over the bus runs, part by part; their sum; the largest RSS
    assert fig["per_tick"]["plant"] == pytest.approx({"fmu": 200.0, "codec": 11.0})
    assert fig["per_tick_accounted_us"]["controller"] == pytest.approx(211.0)
    assert fig["rss_kb"] == {"plant": 3001, "controller": 3000}


def test_the_14dof_fd_loop_runs_both_sides_with_bus_fd(bench, monkeypatch, tmp_path):
    """The FD ratio is measured with bus.fd = true in-process and over the bus alike, side by side."""
    calls = _loop_bench(bench, monkeypatch, {"inproc": [1.0, 1.0], "udp_multicast": [1.5, 3.0]})
    fig = bench.loop(tmp_path, "14dof_fd", 100, 2)
    assert [k for k, _ in calls] == ["inproc", "udp_multicast"] * 2
    assert all("bus.fd=true" in sets for _, sets in calls)
    assert fig["bus_over_inproc_14dof_fd"] == pytest.approx(2.25)


def _wire_bench(bench, monkeypatch, walls: dict[tuple[str, str], float]) -> list:
    """bench.wire on constructed runs: a run's wall time by (kind, bus.timing); the calls in order."""
    calls = []

    def fake_run(scenario, out, *sets):
        kind = "inproc" if "engine=inproc" in sets else next(s.split("=")[1] for s in sets if s.startswith("bus.inter"))
        timing = next(s.split("=")[1] for s in sets if s.startswith("bus.timing="))
        calls.append((scenario, kind, timing))
        return {"wall_s": walls[kind, timing]}

    monkeypatch.setattr(bench, "_run", fake_run)
    return calls


def test_the_wire_cost_is_the_wire_run_over_the_ideal_one_side_by_side(bench, monkeypatch, tmp_path):
    calls = _wire_bench(bench, monkeypatch, {("inproc", "ideal"): 1.0, ("inproc", "wire"): 1.5,
                                             ("udp_multicast", "ideal"): 4.0, ("udp_multicast", "wire"): 4.2})
    fig = bench.wire(tmp_path, 100, 2)
    assert fig["wire_over_ideal_inproc_2link"] == pytest.approx(1.5)
    assert fig["wire_over_ideal_bus_14dof"] == pytest.approx(1.05)
    # interleaved: ideal then wire, run after run, for each scenario and kind
    assert calls[:4] == [("example1", "inproc", t) for t in ("ideal", "wire", "ideal", "wire")]
    assert {c[0] for c in calls} == {"example1", "example2"} and len(calls) == 16


def _sections(bench, monkeypatch, tmp_path):
    """Every section's figures, from constructed measurements (controller_cost on tiny sizes, for real)."""
    walls = {k: [1.0, 1.0, 1.0] for k in ("inproc", "udp_multicast", "virtual")}  # three loop sections
    _loop_bench(bench, monkeypatch, walls)

    def fake_mtjsim(argv):
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True)
        (out / "summary.json").write_text(json.dumps({"wall_s": 0.25}))
        return 1.0, 5000

    class Result:
        def __init__(self):
            self.summary = {"ticks": 10, "deadline_misses": 3, "late_commands": 1, "degraded": True,
                            "timing": {"plant_tick_lateness_us": {"p50": 100.0, "p99": 2000.0, "max": 9000.0},
                                       "latency_us": {"p50": 300.0, "p99": 800.0}}}

    monkeypatch.setattr(bench, "_mtjsim", fake_mtjsim)
    monkeypatch.setattr(bench, "run", lambda plan, out, plots=False: Result())
    monkeypatch.setattr(bench, "machine_floor", lambda ticks, dt: {"sleep_overshoot_p99_ms": 1.5,
                                                                    "sleep_deadline_misses": 0, "busy_gap_max_ms": 4.0})
    monkeypatch.setattr(bench, "_spin", lambda: None)
    figures = {"loop": bench.loop(tmp_path, "2link", 10, 1), "loop_14dof": bench.loop(tmp_path, "14dof", 10, 1),
               "loop_14dof_fd": bench.loop(tmp_path, "14dof_fd", 10, 1),
               "around_loop": bench.around_loop(tmp_path, 10), "realtime": bench.realtime(tmp_path, 10),
               "controller_cost": bench.controller_cost(tmp_path, (2, 8, 16), 1)}
    _wire_bench(bench, monkeypatch, {(k, t): 1.0 for k in ("inproc", "udp_multicast") for t in ("ideal", "wire")})
    figures["wire"] = bench.wire(tmp_path, 10, 1)
    return figures


def test_every_headline_is_a_figure_a_section_writes_in_its_units(bench, monkeypatch, tmp_path):
    figures = _sections(bench, monkeypatch, tmp_path)
    missing = [label for label, path, _ in bench.HEADLINES if bench._at(figures, path) is None]
    assert missing == []  # a renamed figure would show "–" in the table for ever
    around = figures["around_loop"]
    assert around["around_loop_s_inproc"] == pytest.approx(0.75)  # the whole command minus its own tick loop, s
    assert around["total_s_bus_plots"] == 1.0 and around["peak_rss_kb_inproc"] == 5000
    idle = figures["realtime"]["idle"]
    assert idle["tick_jitter_p99_ms"] == pytest.approx(2.0) and idle["latency_p50_ms"] == pytest.approx(0.3)  # µs → ms
    assert idle["deadline_misses"] == 3 and idle["machine"]["sleep_overshoot_p99_ms"] == 1.5
    cost = figures["controller_cost"]["square_task"]
    assert sorted(cost["law_us"]["ct"]) == ["16", "2", "8"] and cost["fit_over"] == [8, 16]
    assert all(v > 0 for v in cost["arithmetic_us"]["mtj"].values())


def test_json_and_compare_on_constructed_figures(bench, monkeypatch, tmp_path, capsys):
    """main(): the --json file holds what the table shows; --compare's before column is the old file's figure
    at the same path, and a target met before and missed now says "missed" (a regression shows)."""
    now = {"realtime_factor_inproc_2link": 150.0, "realtime_factor_bus_2link": 70.0, "bus_over_inproc_2link": 3.0}
    monkeypatch.setattr(bench, "loop", lambda tmp, label, ticks, repeat: dict(now) if label == "2link" else {})
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"loop": {"realtime_factor_inproc_2link": 250.0, "bus_over_inproc_2link": 1.5}}))
    new = tmp_path / "new.json"
    monkeypatch.setattr(sys, "argv", ["bench", "--quick", "--only", "loop", "--json", str(new), "--compare", str(old)])
    bench.main()
    text = capsys.readouterr().out
    table = text[text.index("figure"):]
    assert row(table, "2-link in-process, × real time") == ["250", "150", "≥", "200", "missed"]  # regressed
    assert row(table, "2-link lockstep over udp_multicast, × real time") == ["–", "70", "≥", "60", "met"]
    assert row(table, "2-link bus wall time / in-process") == ["1.5", "3", "≤", "2", "missed"]
    written = json.loads(new.read_text())
    assert {k: written["loop"][k] for k in now} == now and written["quick"] is True
    assert "loop_14dof" not in written  # --only: the other sections not run, not faked either
    assert row(table, "14-DOF lockstep over udp_multicast, × real time") == ["–", "–", "≥", "15", "–"]


def test_a_median_of_the_runs_not_a_mean(bench, monkeypatch, tmp_path):
    """One run disturbed (another process took the CPU) moves a mean, not the median the bench reports."""
    walls = {"inproc": [1.0, 1.0, 50.0], "udp_multicast": [2.0, 2.0, 2.0], "virtual": [1.0, 1.0, 1.0]}
    _loop_bench(bench, monkeypatch, walls)
    fig = bench.loop(tmp_path, "2link", 100, 3)
    assert fig["bus_over_inproc_2link"] == pytest.approx(2.0) != pytest.approx(2.0 / statistics.mean(walls["inproc"]))


@pytest.mark.parametrize("args", [["--compare", "/nonexistent/old.json"], ["--only", "nosuch"]])
def test_bad_arguments_stop_before_any_run(args, tmp_path):
    done = subprocess.run([sys.executable, str(MAIN), *args], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    assert done.returncode == 2, done.stderr
    assert "error" in done.stderr and not done.stdout
