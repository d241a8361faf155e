"""mtjsim sweep: sweep files (expansion, checks before anything runs), execution on dask (a LocalCluster,
an existing cluster), equality with serial ``mtjsim run`` of the points, failures, resume, isolation of
parallel points over the bus, Ctrl-C, and the report's comparison with the linear analysis."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from inproc_helpers import MTJSIM, assert_tables_consistent, mtjsim, running_plants, user_env, wait_for

from mtjsim import scenarios
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.scenario import parse_override, toml_literal
from mtjsim.studies.sweep_analysis import Linearisation, verdict
from mtjsim.studies.sweep_figures import overlay_kp_kd
from mtjsim.studies.sweep_point import point_metrics, shared_bus
from mtjsim.studies.sweep_spec import SweepError, load_sweep
from mtjsim.studies.sweep_table import read_table

BASE = "example1"
INPROC_SUMMARY_WALL = {"wall_s", "real_time_factor", "setup_s", "runner_max_rss_kb"}  # (and the process's memory)
# over CAN, what does not depend on wall-clock time: the run's figures (ticks.csv is compared whole)
CAN_SUMMARY = ("law", "ticks", "sim_s", "rms_error_m", "max_error_m", "final_error_m", "rms_error_steady_m",
               "energy_J", "peak_tau", "peak_tau_cmd", "k_min", "k_mean", "partial", "frames_foreign",
               "e2e_rejected", "log_complete", "scenario", "overrides")
HOLD = ["trajectory.kind=hold", "trajectory.point=[0.9695545335464919, 1.029545533951483]",
        "plant.q0=[0.031, 1.5717963267948966]", "plant.qd0=[0.0, 0.0]"]


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def sweep_json(out: Path) -> dict:
    return json.loads((out / "sweep.json").read_text())


def point_record(out: Path, i: int) -> dict:
    return json.loads((out / f"points/{i:04d}/point.json").read_text())


# -- the sweep file -------------------------------------------------------------------------------------


def test_expansion_order_values_and_exact_round_trip(tmp_path):
    f = write(tmp_path / "s.toml", """
scenario = "example1"
set = ["engine=inproc"]
[[block]]
name = "g"
[block.grid]
"controller.kp" = [10, 20]
"trajectory.omega" = { linspace = [0.5, 1.5, 3] }
[[block]]
name = "r"
n = 4
seed = 3
[block.cases]
a = ["controller.law=tj"]
b = ["controller.law=ct"]
[block.random]
"controller.model_error" = { uniform = [-0.1, 0.1] }
"noise.seed" = { integers = [0, 1000] }
""")
    s = load_sweep(f, ["timing.duration=1"])
    assert [p.block for p in s.points] == ["g"] * 6 + ["r"] * 8
    assert [p.values["trajectory.omega"] for p in s.points[:3]] == [0.5, 1.0, 1.5]  # the last axis fastest
    assert [p.values["controller.kp"] for p in s.points[:6]] == [10, 10, 10, 20, 20, 20]
    assert [p.case for p in s.points[6:]] == ["a", "b"] * 4  # draws outermost: a pair shares a draw
    r = s.points[6:]
    assert all(r[2 * i].values == r[2 * i + 1].values for i in range(4))
    assert len({p.values["controller.model_error"] for p in r}) == 4
    assert all(-0.1 <= p.values["controller.model_error"] <= 0.1 for p in r)
    assert s.points[0].sets == ["engine=inproc", "controller.kp=10", "trajectory.omega=0.5", "timing.duration=1"]
    # seeded: the same file gives the same draws; the overrides read back to the exact floats
    again = load_sweep(f, ["timing.duration=1"])
    assert [p.sets for p in again.points] == [p.sets for p in s.points]
    for p in r:
        sets = dict(parse_override(t) for t in p.sets)
        assert sets["controller.model_error"] == p.values["controller.model_error"]
        assert p.scenario.controller.model_error == p.values["controller.model_error"]
    assert toml_literal([0.1, float("inf"), "a b", True]) == '[0.1, inf, "a b", true]'


def test_shipped_sweeps_load_and_check(tmp_path):
    assert set(scenarios.shipped_sweeps()) >= {"mtj_stability", "mc_laws"}
    mc = load_sweep("mc_laws")
    assert len(mc.points) >= 200
    assert {p.scenario.controller.law for p in mc.points} == {"tj", "mtj", "ct"}
    errors = [p.values["controller.model_error"] for p in mc.points]
    assert min(errors) >= -0.1 and max(errors) <= 0.1 and np.std(errors) > 0.04
    st = load_sweep("mtj_stability")
    assert {b.name for b in st.blocks} == {"k_ratio", "kp_kd", "e_max_tracking"}
    k_ratio = [p for p in st.points if p.block == "k_ratio"]
    assert {p.scenario.controller.k_mode for p in k_ratio} == {"const"}
    assert all(p.scenario.trajectory.kind == "hold" for p in k_ratio)


BAD = [
    ('"controller.kpp" = [1, 2]', "grid: unknown scenario key 'controller.kpp'"),
    ('"controller.kp" = []', "grid 'controller.kp': empty axis"),
    ('"controller.kp" = ["x"]',
     "grid axis 'controller.kp': 'controller.kp=\"x\"': controller.kp: expected a number, got 'x'"),
    ('"controller.kp" = { logspace = [1, 2, 3] }', "grid 'controller.kp': expected a list of values or one of"),
    ('"controller.kp" = { geomspace = [0, 2, 3] }', "geomspace: both ends must be > 0"),
    ('"controller.law" = ["tj", "pid"]', "controller.law: 'pid' is not one of"),
    ('"engine" = ["inproc", "sim"]', "engine: 'sim' is not one of can, inproc"),
]


@pytest.mark.parametrize(("axis", "message"), BAD)
def test_bad_axes_exit_2_naming_file_block_axis_before_anything_runs(tmp_path, axis, message):
    f = write(tmp_path / "bad.toml", f'scenario = "example1"\n[[block]]\nname = "blk"\n[block.grid]\n{axis}\n')
    out = tmp_path / "out"
    r = mtjsim("sweep", str(f), "--out", str(out), timeout=120)
    assert r.returncode == 2, r.stderr
    assert str(f) in r.stderr and "block 'blk'" in r.stderr and message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()  # nothing ran, nothing was written


def test_other_bad_sweeps(tmp_path):
    def err(text: str, *sets: str) -> str:
        with pytest.raises(SweepError) as exc:
            load_sweep(write(tmp_path / "x.toml", text), sets)
        return str(exc.value)

    assert "scenario: missing" in err('[grid]\n"controller.kp" = [1]\n')
    assert "no shipped scenario" in err('scenario = "nope"\n[grid]\n"controller.kp" = [1]\n')
    assert "no axes" in err('scenario = "example1"\n[[block]]\nname = "a"\n')
    assert "unknown key 'grids'" in err('scenario = "example1"\n[grids]\n"controller.kp" = [1]\n')
    assert "n: draws without [random] axes" in err('scenario = "example1"\nn = 3\n[grid]\n"controller.kp" = [1]\n')
    assert "uniform expects [low, high] with low < high" in err(
        'scenario = "example1"\nn = 2\n[random]\n"controller.model_error" = { uniform = [0.1, -0.1] }\n')
    clash = err('scenario = "example1"\n[grid]\n"controller.kp" = [1, 2]\n', "controller.kp=5")
    assert clash.startswith("--set controller.kp=5: controller.kp is an axis of block 'main'")
    # a bad value from a case: attributed to the case
    bad_case = err('scenario = "example1"\n[cases]\nx = ["controller.kd=-1"]\n')
    assert "case 'x'" in bad_case and "controller.kd" in bad_case
    # the plan's own checks run too (as mtjsim run would)
    assert "faults act on CAN frames" in err('scenario = "example1"\nset = ["engine=inproc"]\n'
                                             '[grid]\n"faults.command_drop" = [0.0, 0.1]\n')


# -- pieces a worker runs ------------------------------------------------------------------------------


class FakeLog:
    def __init__(self, err: np.ndarray, dt: float = 0.01):
        self.rows, self.dt = len(err), dt
        self.data = {"e": np.stack([err, np.zeros_like(err)], axis=1)}


def test_the_kp_kd_boundary_is_drawn_on_linear_axes_that_reach_below_zero(tmp_path):
    """Two gains per axis make linear heatmap axes whose cell edges reach below zero: the ρ = 1 contour is
    computed over the positive gains there (no NaN gains from a geometric range through zero)."""
    import matplotlib.pyplot as plt

    f = write(tmp_path / "kpkd.toml", """
scenario = "example1"
set = ["engine=inproc", "controller.law=mtj", "controller.k_mode=const", "controller.k_const=0.99"]
[[block]]
name = "b"
compare_analysis = true
heatmap = { x = "set.controller.kd", y = "set.controller.kp", values = ["growth_rate_per_s"], overlay = "kp_kd" }
[block.grid]
"controller.kp" = [3, 300]
"controller.kd" = [3, 300]
""")
    fig, ax = plt.subplots()
    drawn = overlay_kp_kd(ax, load_sweep(f), "b", Linearisation(), (-145.5, 448.5), (-145.5, 448.5))
    plt.close(fig)
    assert min(drawn["kd"]) > 0 and min(drawn["kp"]) > 0 and max(drawn["kd"]) == pytest.approx(448.5)
    assert 0 < drawn["stable_cells"] < 45 * 45  # the contour crosses the map


def test_the_report_escapes_a_pipe_in_a_cell_and_formats_numbers_once(tmp_path):
    """A failed point's error with a | and a line break stays in its cell (escaped, as md_row does), in
    Markdown and in the HTML's table; numbers as fmt_value writes them."""
    from mtjsim.studies.sweep_report import write_outputs

    f = write(tmp_path / "s.toml", """
scenario = "example1"
set = ["engine=inproc", "controller.law=tj"]
[grid]
"controller.kd" = [60.123456, 120]
""")
    sweep = load_sweep(f)
    out = tmp_path / "sweep"
    out.mkdir()
    records = [{"status": "failed", "error": "bad | worse\nand more", "metrics": {}}, None]
    write_outputs(sweep, out, records, {"counts": {"points": 2, "failed": 1, "pending": 1}, "state": "done"})
    md = (out / "report.md").read_text()
    assert_tables_consistent(md)
    assert "| 0 | main |  | failed | bad \\| worse and more |" in md
    assert "controller.kd ∈ {60.12, 120}" in md
    html = (out / "report.html").read_text()
    assert "<td>bad | worse and more</td>" in html and "<th>error</th>" in html
    assert [row["status"] for row in read_table(out / "results.parquet")] == ["failed", "pending"]


def test_point_metrics_growth_against_known_envelopes():
    n = np.arange(3000)
    for rho in (0.999, 0.9995, 1.0007, 1.002):  # within the linear range all run: the late fit is exact
        m = point_metrics(FakeLog(1e-3 * rho**n * (1 + 0.3 * np.cos(0.9 * n))))
        assert m["growth_per_tick"] == pytest.approx(rho, abs=2e-5)
    fast = point_metrics(FakeLog(np.maximum(1e-3 * 0.9**n, 1e-8)))  # down to a floor within a window
    assert fast["growth_per_tick"] < 0.97
    saturating = point_metrics(FakeLog(np.minimum(1e-3 * 1.05**n, 3.4)))  # grows, then sits at the reach
    assert saturating["growth_per_tick"] > 1.02
    hidden = point_metrics(FakeLog(1e-3 * 0.99**n + 1e-6 * 1.002**n))  # a slow growing mode under a decay
    assert hidden["growth_per_tick"] == pytest.approx(1.002, abs=1e-4)
    assert verdict(1.002, hidden["growth_per_tick"], hidden["span_ticks"]) == "agree"
    assert verdict(0.98, 1.002, 1350) == "disagree"
    assert verdict(1.0001, 0.99, 1350) == "marginal"  # the analysis' ρ is too close to 1 for the run


def test_shared_bus_isolation_keys(monkeypatch):
    def plan(*sets):
        return make_plan(load_scenario(BASE, list(sets)), build=False)

    assert shared_bus(plan("engine=inproc")) is None
    assert shared_bus(plan("bus.interface=udp_multicast")) is None  # a fresh group and port per run
    assert shared_bus(plan("bus.interface=udp_multicast", "bus.channel=ff11::4d54:4a53:0:9")) is None  # fresh port
    fixed = plan("bus.interface=udp_multicast", "bus.channel=ff11::4d54:4a53:0:9", "bus.port=45000")
    assert shared_bus(fixed) == "udp_multicast:ff11::4d54:4a53:0:9:45000"
    assert shared_bus(plan("bus.interface=virtual")) is None
    assert shared_bus(plan("bus.interface=socketcan", "bus.channel=vcan1")) == "socketcan:vcan1"
    monkeypatch.setattr("bridge.bus.interface_up", lambda name: False)
    assert shared_bus(plan("bus.interface=auto")) is None
    monkeypatch.setattr("bridge.bus.interface_up", lambda name: name == "vcan0")
    assert shared_bus(plan("bus.interface=auto")) == "socketcan:vcan0"


# -- on dask ------------------------------------------------------------------------------------------------

SMALL = """
scenario = "example1"
set = ["timing.duration=2"]
[[block]]
name = "inproc"
set = ["engine=inproc", "noise.q_std=1e-5", "noise.qd_std=1e-3"]
[block.grid]
"controller.law" = ["tj", "mtj"]
"noise.seed" = [1, 2]
[[block]]
name = "can"
set = ["engine=can", "bus.interface=udp_multicast", "controller.law=mtj"]
[block.grid]
"controller.kp" = [20, 30]
"""


def _summary(path: Path) -> dict:
    return json.loads(path.read_text())


def test_small_sweep_on_a_2_worker_local_cluster_equals_serial_mtjsim_run(tmp_path):
    f = write(tmp_path / "small.toml", SMALL)
    out = tmp_path / "sweep"
    r = mtjsim("sweep", str(f), "--out", str(out), "--workers", "2", timeout=600)
    assert r.returncode == 0, r.stderr
    assert "6 of 6 points ok" in r.stdout and "LocalCluster (2 worker processes" in r.stdout
    done = [line for line in r.stderr.splitlines() if line.startswith("sweep small: ") and " points done, " in line
            and "..." not in line]  # off a terminal: a line per finished point
    assert [line.split(": ")[1].split(" points")[0] for line in done] == [f"{i}/6" for i in range(1, 7)], r.stderr
    sj = sweep_json(out)
    assert sj["scenario"] == str(scenarios.path("example1"))
    assert len(sj["points"]) == 6 and all(p["status"] == "ok" for p in sj["points"])
    hosts_pids = {point_record(out, i)["pid"] for i in range(6)}
    assert os.getpid() not in hosts_pids  # ran in the cluster's worker processes
    rows = read_table(out / "results.parquet")
    assert [row["point"] for row in rows] == list(range(6))
    csv_header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert csv_header == list(rows[0].keys())
    for i, p in enumerate(sj["points"]):
        serial = tmp_path / f"serial{i}"
        args = [x for s in p["set"] for x in ("--set", s)]
        rr = mtjsim("run", sj["scenario"], "--out", str(serial), "--no-plots", *args, timeout=300)
        assert rr.returncode == 0, rr.stderr
        mine = out / p["folder"]
        assert (mine / "ticks.csv").read_bytes() == (serial / "ticks.csv").read_bytes(), f"point {i}"
        assert (mine / "scenario.json").read_bytes() == (serial / "scenario.json").read_bytes()
        a, b = _summary(mine / "summary.json"), _summary(serial / "summary.json")
        if p["block"] == "inproc":
            assert {k: v for k, v in a.items() if k not in INPROC_SUMMARY_WALL} == \
                   {k: v for k, v in b.items() if k not in INPROC_SUMMARY_WALL}
        else:
            assert {k: a[k] for k in CAN_SUMMARY} == {k: b[k] for k in CAN_SUMMARY}
            assert (mine / "bus.blf").is_file()
        assert rows[i]["rms_error_m"] == b["rms_error_m"] and rows[i]["set.noise.seed"] == p["values"].get("noise.seed")


def test_two_udp_multicast_points_at_once_do_not_see_each_others_frames(tmp_path):
    f = write(tmp_path / "pair.toml", """
scenario = "example1"
set = ["engine=can", "bus.interface=udp_multicast", "timing.duration=20", "noise.q_std=1e-5", "noise.seed=4"]
[grid]
"controller.kp" = [25, 35]
""")
    out = tmp_path / "sweep"
    r = mtjsim("sweep", str(f), "--out", str(out), "--workers", "2", timeout=600)
    assert r.returncode == 0, r.stderr
    a, b = point_record(out, 0), point_record(out, 1)
    assert a["pid"] != b["pid"] and a["started"] < b["ended"] and b["started"] < a["ended"]  # really at once
    sa, sb = _summary(out / "points/0000/summary.json"), _summary(out / "points/0001/summary.json")
    assert sa["interface"] != sb["interface"] and "ff11:" in sa["interface"]  # a group and port each
    for i, s in enumerate((sa, sb)):
        assert s["frames_foreign"] == 0 and s["e2e_rejected"] == 0 and s["log_complete"]
        assert s["frames_rx"] > 0
        # and what they computed is what the bus-free loop computes: no foreign frame reached either
        ref = tmp_path / f"inproc{i}"
        sets = [*sweep_json(out)["points"][i]["set"], "engine=inproc"]
        rr = mtjsim("run", BASE, "--out", str(ref), "--no-plots", *[x for t in sets for x in ("--set", t)])
        assert rr.returncode == 0, rr.stderr
        assert (out / f"points/{i:04d}/ticks.csv").read_bytes() == (ref / "ticks.csv").read_bytes()


def test_points_that_would_share_a_fixed_group_and_port_run_one_at_a_time(tmp_path):
    """A fixed udp_multicast group and port is one bus for both points: the cluster-wide lock of that bus
    serialises them, and each run sees only its own frames. (A SocketCAN interface is such a bus too: its
    lock is the one this takes, named by test_shared_bus_isolation_keys; a sweep on vcan0 is not run in
    the VM stage: each point runs in a Dask worker, whose threads make the engine spawn its nodes, minutes
    each under the VM's emulation, for what this test shows already.)"""
    _two_points_on_one_bus(tmp_path, '"bus.interface=udp_multicast", "bus.channel=ff11::4d54:4a53:0:77", '
                                     '"bus.port=45177"', "udp_multicast:ff11::4d54:4a53:0:77:45177", "45177")


def _two_points_on_one_bus(tmp_path, bus_sets: str, lock: str, interface_has: str) -> None:
    """A sweep of two points on one fixed bus: they hold the same lock, run one after the other, and each
    sees only its own frames."""
    f = write(tmp_path / "one_bus.toml", f"""
scenario = "example1"
set = ["engine=can", {bus_sets}, "timing.duration=4"]
[grid]
"controller.kp" = [25, 35]
""")
    out = tmp_path / "sweep"
    r = mtjsim("sweep", str(f), "--out", str(out), "--workers", "2", timeout=600)
    assert r.returncode == 0, r.stderr
    a, b = point_record(out, 0), point_record(out, 1)
    assert a["bus_lock"] == b["bus_lock"] == lock
    assert a["run_ended"] <= b["run_started"] or b["run_ended"] <= a["run_started"]  # one after the other
    for i in (0, 1):
        s = _summary(out / f"points/{i:04d}/summary.json")
        assert s["frames_foreign"] == 0 and s["e2e_rejected"] == 0 and interface_has in s["interface"]


def test_failing_point_is_recorded_the_rest_complete_and_a_resume_skips_finished(tmp_path):
    # kd = 300 with TJ on an ideal channel diverges (the plant fails at tick 18); the others complete
    f = write(tmp_path / "fail.toml", """
scenario = "example1"
set = ["engine=inproc", "bus.ideal=true", "controller.law=tj", "timing.duration=2", "controller.kp=[150, 150]"]
[grid]
"controller.kd" = [60, 300, 120]
""")
    out = tmp_path / "sweep"
    r = mtjsim("sweep", str(f), "--out", str(out), "--workers", "2", timeout=600)
    assert r.returncode == 1, r.stderr
    assert "1 of 3 points failed" in r.stderr and "point 1" in r.stderr and "Traceback" not in r.stderr
    assert "1 failed" in next(line for line in r.stderr.splitlines() if "3/3 points done" in line), r.stderr
    sj = sweep_json(out)
    assert [p["status"] for p in sj["points"]] == ["ok", "failed", "ok"]
    assert "diverged" in sj["points"][1]["error"] or "unstable" in sj["points"][1]["error"]
    rows = read_table(out / "results.parquet")
    assert rows[1]["status"] == "failed" and rows[1]["partial"] is True and rows[1]["ticks"] < 200
    assert rows[1]["growth_per_tick"] > 1  # the partial log still says why
    assert rows[0]["status"] == rows[2]["status"] == "ok" and rows[2]["ticks"] == 200
    assert "## Failed points" in (out / "report.md").read_text()
    assert "| 1 | main |" in (out / "report.md").read_text()
    before = {i: (out / f"points/{i:04d}/ticks.csv").stat().st_mtime_ns for i in (0, 2)}
    # the same sweep again into the same folder: the finished points are skipped, the failed one retried
    r2 = mtjsim("sweep", str(f), "--out", str(out), "--workers", "1", timeout=600)
    assert r2.returncode == 1 and "(2 done before)" in r2.stdout, r2.stdout + r2.stderr
    assert {i: (out / f"points/{i:04d}/ticks.csv").stat().st_mtime_ns for i in (0, 2)} == before
    rows2 = read_table(out / "results.parquet")
    assert [row["resumed"] for row in rows2] == [True, False, True]
    assert [row["rms_error_m"] for row in rows2] == [row["rms_error_m"] for row in rows]
    # a changed point runs again, the unchanged ones stay done
    write(f, f.read_text().replace("[60, 300, 120]", "[60, 300, 90]"))
    r3 = mtjsim("sweep", str(f), "--out", str(out), "--serial", timeout=600)
    assert "(1 done before)" in r3.stdout, r3.stdout + r3.stderr
    assert read_table(out / "results.parquet")[2]["set.controller.kd"] == 90


def test_a_sweep_on_an_existing_cluster(tmp_path):
    """A real `dask scheduler` and two `dask worker` processes on localhost, the sweep by --scheduler."""
    env = user_env()
    sched_file = tmp_path / "scheduler.json"
    logs = [(tmp_path / f"{n}.log").open("w") for n in ("scheduler", "worker1", "worker2")]
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sched_file)], env=env, stdout=logs[0],
                              stderr=subprocess.STDOUT, start_new_session=True)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for log in logs[1:]:
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
                                           "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                                           "--local-directory", str(tmp_path / "dask")], env=env, stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True))
        f = write(tmp_path / "s.toml", 'scenario = "example1"\nset = ["engine=inproc", "timing.duration=1"]\n'
                                       '[grid]\n"controller.kp" = [10, 20, 30, 40]\n')
        out = tmp_path / "sweep"
        r = mtjsim("sweep", str(f), "--out", str(out), "--scheduler", address, timeout=600)
        assert r.returncode == 0, r.stderr + "".join((tmp_path / f"{n}.log").read_text() for n in ("worker1",))
        assert f"dask cluster at {address} (" in r.stdout
        workers = {p.pid for p in procs[1:]}
        ran_on = {point_record(out, i)["pid"] for i in range(4)}
        assert ran_on <= workers, (ran_on, workers)
        assert [row["status"] for row in read_table(out / "results.parquet")] == ["ok"] * 4
        for p in procs[1:]:
            assert p.poll() is None  # the cluster is the user's: still running
        bad = mtjsim("sweep", str(f), "--out", str(out), "--scheduler", address, "--workers", "2")
        assert bad.returncode == 2 and "--workers is for the local cluster" in bad.stderr
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            log.close()
    assert all(p.returncode is not None for p in procs)
    assert _session_processes([p.pid for p in procs]) == []


def _session_processes(sids: list[int]) -> list[str]:
    """Living processes of the given sessions (from /proc): what a test started and might leave behind."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[3]) in sids and fields[0] not in "ZX":
            found.append(f"{entry}: {cmd}")
    return found


def test_ctrl_c_stops_the_local_cluster_and_leaves_no_process_behind(tmp_path):
    # realtime points of 600 s: none can finish before the test interrupts (a realtime run keeps the wall
    # clock), however fast or slow the machine
    f = write(tmp_path / "long.toml", """
scenario = "example1"
set = ["engine=can", "bus.interface=udp_multicast", "timing.mode=realtime", "timing.duration=600"]
[grid]
"controller.kp" = [20, 25, 30, 35]
""")
    out = tmp_path / "sweep"
    points = tmp_path / "tmp"  # where the workers run their points (tempfile), to see their progress boards
    points.mkdir()
    proc = subprocess.Popen([*MTJSIM, "sweep", str(f), "--out", str(out), "--workers", "2"],
                            env=user_env(TMPDIR=str(points)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        # both points running: each one's plant past its tenth tick (its progress board)
        wait_for(lambda: sum(t >= 10 for t in running_plants(points.glob("*/.mtjsim-staging-*/nodes/plant.progress")))
                 >= 2, timeout=180, what="two points' plants running")
        nodes = [p for p in _session_processes([proc.pid]) if " -m mtjsim.engine.node " in p]  # spawned nodes
        assert len(nodes) >= 4, _session_processes([proc.pid])
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole foreground group
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    deadline = time.monotonic() + 10  # PR_SET_PDEATHSIG'd nodes may take a moment to go
    while _session_processes([proc.pid]) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _session_processes([proc.pid]) == []  # no worker, no node, nothing
    sj = sweep_json(out)
    assert sj["state"] == "interrupted" and all(p["status"] == "pending" for p in sj["points"])
    assert [row["status"] for row in read_table(out / "results.parquet")] == ["pending"] * 4


def test_report_compares_simulated_stability_with_the_analysis(tmp_path):
    """A clearly stable and a clearly unstable constant k agree with the analysis; a slowly growing mode
    under a faster decay, run too briefly to show, is listed as a disagreement."""
    hold = ", ".join(json.dumps(s) for s in HOLD)
    f = write(tmp_path / "stab.toml", f"""
scenario = "example1"
set = ["engine=inproc", "controller.law=mtj", "controller.k_mode=const", "controller.kd=[60, 60]", {hold}]
[[block]]
name = "k"
set = ["timing.duration=30"]
compare_analysis = true
heatmap = {{ x = "dt_kp_kd", y = "set.controller.k_const", values = ["growth_rate_per_s"], overlay = "k_ratio" }}
[block.grid]
"controller.k_const" = [0.5, 1.02]
"controller.kp" = [30, 300]
[[block]]
name = "short"
set = ["timing.duration=10", "controller.k_const=1.0"]
compare_analysis = true
[block.grid]
"controller.kp" = [22.7861766277]
""")
    out = tmp_path / "sweep"
    r = mtjsim("sweep", str(f), "--out", str(out), "--serial", timeout=600)
    assert r.returncode == 0, r.stderr
    rows = read_table(out / "results.parquet")
    k = [row for row in rows if row["block"] == "k"]
    assert [row["stable_analysis"] for row in k] == [True, True, False, False]
    assert [row["verdict"] for row in k] == ["agree"] * 4
    assert [row["stable_sim"] for row in k] == [True, True, False, False]
    short = rows[-1]
    assert short["stable_analysis"] is False and short["stable_sim"] is True and short["verdict"] == "disagree"
    md = (out / "report.md").read_text()
    assert_tables_consistent(md)
    assert "4 agree, **0 disagree**" in md and "0 agree, **1 disagree**" in md
    assert "k_heatmap_growth_rate_per_s.png" in md and (out / "k_heatmap_growth_rate_per_s.png").is_file()
    assert (out / "report.html").read_text().count("data:image/png;base64") == 1
    report = json.loads((out / "report.json").read_text())
    assert report["blocks"]["short"]["disagreements"] == [4]
