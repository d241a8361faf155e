"""mtjsim replay (docs/replay.md): a recorded run replayed open loop, one side again from the other's frames.

Short runs (1 s, 100 ticks) of Example 1 from q0 = (0, π/2), where the task error starts at the frames' resolution
(so a changed gain shows some ticks in, not at once), made once for the module: in process, and over the CAN
engine on every transport there is without vcan (virtual, udp_multicast), authenticated and not, as blf and asc.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

import mtjsim
from bridge import secoc
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.replay import ReplayLogError
from mtjsim.engine.results import read_ticks

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "replay_regression"
Q0 = "plant.q0=[0,1.5707963267948966]"
KP_1PC = ["controller.kp=[30,30.3]"]  # Kp_2 up by 1 %
BASE = {"timing.duration": 1.0, "plant.q0": [0.0, math.pi / 2]}
RUNS = {  # name -> the run's keys beyond BASE (security.key_file: the module's key, filled in below)
    "inproc": {"engine": "inproc"},
    "virtual-secoc-asc": {"bus.interface": "virtual", "bus.log": "asc", "security.key_file": None},
    "virtual-none": {"bus.interface": "virtual", "security.auth": "none"},
    "udp-secoc-noise": {"bus.interface": "udp_multicast", "security.key_file": None, "noise.q_std": 1e-5,
                        "noise.qd_std": 1e-4, "noise.seed": 7},
    "udp-none": {"bus.interface": "udp_multicast", "security.auth": "none"},
    "virtual-fd-secoc": {"bus.interface": "virtual", "bus.fd": True, "security.key_file": None},
    # bus.timing = wire at 250 kbit/s: each command lands 2.7 ms into its tick (the plant's step split there)
    "virtual-wire-secoc": {"bus.interface": "virtual", "bus.timing": "wire", "bus.bitrate": 250000,
                           "security.key_file": None},
    "inproc-wire": {"engine": "inproc", "bus.timing": "wire", "bus.bitrate": 250000},
    # a reading frozen for 20 ticks: the controller sends no command at most of them (its word instead)
    "virtual-none-stuck": {"bus.interface": "virtual", "security.auth": "none", "faults.stuck_sensor": 1,
                           "faults.stuck_at": 30, "faults.stuck_ticks": 20},
}


def mtjsim_cli(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "-m", "mtjsim", *args], capture_output=True, text=True, timeout=300,
                          env=env, check=False)


@pytest.fixture(scope="module")
def key(tmp_path_factory) -> Path:
    return secoc.new_key_file(tmp_path_factory.mktemp("key") / "run.key")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, key) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name, keys in RUNS.items():
        sets = {**BASE, **{k: (str(key) if k == "security.key_file" else v) for k, v in keys.items()}}
        r = mtjsim.run("example1", set=sets, out=base / name, plots=False)
        assert r.ok and r.summary["ticks"] == 100, r.failure
        out[name] = base / name
    return out


def first_moved_command(run: Path, sets: list[str]) -> tuple[int, str]:
    """Independently of the replay: the first tick at which the changed law, fed the recorded readings (ticks.csv's
    q_meas, qd_meas), gives a command that differs from the unchanged law's by more than its resolution once both are
    quantised to the command frames' scale; and the signal that moved most there, in steps of its resolution. The
    unchanged law is checked to give the recorded commands (tau_cmd) on the way."""
    base = make_plan(load_scenario(run / "scenario.json"))
    changed = make_plan(load_scenario(run / "scenario.json", sets))
    t = read_ticks(run / "ticks.csv")
    nq, nv, dt = base.spec.nq, base.spec.nv, base.dt
    scale = np.array([base.codec.layout.tau_scale(i) for i in range(nv)])
    m0, m1 = base.law.initial_memory(), changed.law.initial_memory()
    for n in range(base.ticks):
        q = np.array([t[f"q_meas[{i + 1}]"][n] for i in range(nq)])
        qd = np.array([t[f"qd_meas[{i + 1}]"][n] for i in range(nv)])
        ref = base.reference.sample(n * dt)
        o0, m0 = base.law.compute(n * dt, q, qd, ref, m0)
        o1, m1 = changed.law.compute(n * dt, q, qd, ref, m1)
        tau0, tau1 = np.round(o0.tau / scale) * scale, np.round(o1.tau / scale) * scale
        recorded = np.array([t[f"tau_cmd[{i + 1}]"][n] for i in range(nv)])
        np.testing.assert_allclose(tau0, recorded, rtol=0, atol=1e-9)
        steps = np.abs(tau1 - tau0) / scale
        if (steps > 1 + 1e-6).any():
            return n, f"tau{int(np.argmax(steps)) + 1}"
    raise AssertionError("the changed gain never moved a command by more than its resolution")


@pytest.mark.parametrize("name", list(RUNS))
def test_an_unchanged_controller_replays_without_divergence(runs, name):
    r = mtjsim.replay(runs[name], "controller")
    assert r.ok and r.divergence is None, r.lines()
    if "stuck" in name:  # ticks without a command on both sides: as many as the run's controller withheld
        withheld = json.loads((runs[name] / "summary.json").read_text())["no_command_ticks"]
        assert withheld > 0 and r.comparison.presence_mismatch.sum() == 0
        assert np.isnan(r.comparison.recorded).any(axis=1).sum() == withheld
    assert r.data["ticks"] == 100 and set(r.data["max_error"]) == {"tau1", "tau2"}
    assert all(v == 0.0 for v in r.data["max_error"].values())
    if name.startswith("inproc"):  # ticks.csv: no frames to compare
        assert r.log.name == "ticks.csv" and r.frames_identical is None
    else:  # the replayed commands, signed under the run's key where it had one, are the recorded frames
        assert r.log.suffix == (".asc" if "asc" in name else ".blf") and r.frames_identical is True


def test_the_command_line_prints_and_writes_beside_the_log(runs):
    run = runs["udp-secoc-noise"]
    proc = mtjsim_cli("replay", str(run / "bus.blf"), "--role", "controller")
    assert proc.returncode == 0, proc.stderr
    assert "no divergence" in proc.stdout and "max error: tau1 0 N.m, tau2 0 N.m" in proc.stdout
    assert "identical to the recorded ones, byte for byte" in proc.stdout
    folder = run / "replay-controller"
    data = json.loads((folder / "replay.json").read_text())
    assert data["ok"] is True and data["first_divergence"] is None and data["frames_identical"] is True
    assert data["resolution"]["tau1"] == pytest.approx(2000.0 / 2 ** 24)  # the DBC's scale: ±1000 N·m in 24 bits
    assert "No divergence" in (folder / "replay.md").read_text() and (folder / "replay.png").stat().st_size > 0


@pytest.mark.parametrize("name", ["inproc", "udp-secoc-noise", "virtual-secoc-asc"])
def test_a_gain_changed_by_one_percent_diverges_where_it_first_shows(runs, name):
    tick, signal = first_moved_command(runs[name], KP_1PC)
    assert tick > 0  # (the error starts at the resolution: the change shows some ticks in)
    r = mtjsim.replay(runs[name], "controller", set={"controller.kp": [30.0, 30.3]})
    assert not r.ok and r.divergence is not None
    assert (r.divergence.tick, r.divergence.signal) == (tick, signal)
    assert r.divergence.error is not None and r.divergence.error > r.divergence.tolerance
    if name != "inproc":
        assert r.frames_identical is False
    # a tolerance above the largest error takes it as equal
    loose = mtjsim.replay(runs[name], "controller", set={"controller.kp": [30.0, 30.3]},
                          tolerance=2 * max(r.data["max_error"].values()))
    assert loose.ok


def test_the_command_line_exits_1_naming_the_tick_and_the_signal(runs, tmp_path):
    run = runs["udp-none"]
    tick, signal = first_moved_command(run, KP_1PC)
    proc = mtjsim_cli("replay", str(run), "--role", "controller", "--set", KP_1PC[0], "--out", str(tmp_path / "r"))
    assert proc.returncode == 1, proc.stderr
    assert f"first divergence: tick {tick}, signal {signal}:" in proc.stdout
    assert f"replay diverged: tick {tick}, signal {signal}" in proc.stderr and "Traceback" not in proc.stderr
    data = json.loads((tmp_path / "r" / "replay.json").read_text())
    assert data["first_divergence"]["tick"] == tick and data["first_divergence"]["signal"] == signal
    assert f"| {tick} | {signal} |" in (tmp_path / "r" / "replay.md").read_text()


@pytest.mark.parametrize("name", ["inproc", "udp-secoc-noise", "virtual-none", "virtual-fd-secoc",
                                  "virtual-none-stuck", "virtual-wire-secoc", "inproc-wire"])
def test_a_plant_replay_reproduces_the_sensor_frames_exactly(runs, name):
    r = mtjsim.replay(runs[name], "plant")
    assert r.ok, r.lines()
    assert set(r.data["max_error"]) == {"q1", "q2", "qd1", "qd2"} and all(v == 0 for v in r.data["max_error"].values())
    assert r.frames_identical is (None if name.startswith("inproc") else True)


def _copy_run(run: Path, to: Path, frames: list[can.Message], suffix: str = ".blf") -> Path:
    to.mkdir()
    shutil.copy(run / "scenario.json", to / "scenario.json")
    log = to / f"bus{suffix}"
    with can.Logger(str(log)) as writer:
        for m in frames:
            writer.on_message_received(m)
    return log


def _sync_ticks(frames: list[can.Message]) -> list[int]:
    """Per frame, the tick of the last SYNC before it (−1 before the first): SYNC's Tick is byte 2 on."""
    tick, out = -1, []
    for m in frames:
        if m.arbitration_id == 0x080:
            tick = int.from_bytes(bytes(m.data[2:6]), "little")
        out.append(tick)
    return out


def test_a_log_with_frames_missing_is_bad_input_naming_the_tick(runs, tmp_path):
    run = runs["udp-secoc-noise"]
    frames = list(can.LogReader(str(run / "bus.blf")))
    ticks = _sync_ticks(frames)
    # frames cut out of the middle: from tick 40's SYNC to tick 46's
    start, stop = ticks.index(40), ticks.index(46)
    log = _copy_run(run, tmp_path / "gap", frames[:start] + frames[stop:])
    proc = mtjsim_cli("replay", str(log), "--role", "controller")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert str(log) in proc.stderr and "tick 40" in proc.stderr and "missing" in proc.stderr
    # the log cut short in the middle of the run
    half = len(frames) // 2
    cut = _copy_run(run, tmp_path / "cut", frames[:half])
    with pytest.raises(ReplayLogError, match=rf"{cut}: .*(tick {ticks[half - 1]}|tick {ticks[half - 1] + 1}|never "
                                             r"verified).*"):
        mtjsim.replay(cut, "plant")
    # the file itself cut in half
    torn = tmp_path / "torn"
    torn.mkdir()
    shutil.copy(run / "scenario.json", torn / "scenario.json")
    raw = (run / "bus.blf").read_bytes()
    (torn / "bus.blf").write_bytes(raw[: len(raw) // 2])
    proc = mtjsim_cli("replay", str(torn / "bus.blf"), "--role", "controller")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and str(torn / "bus.blf") in proc.stderr


def test_a_log_under_another_key_is_bad_input_naming_the_frame(runs, tmp_path):
    other = secoc.new_key_file(tmp_path / "other.key")
    proc = mtjsim_cli("replay", str(runs["udp-secoc-noise"]), "--role", "controller", "--set",
                      f'security.key_file="{other}"')
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "bus.blf: tick 0 " in proc.stderr and "frame 1 (ID 0x" in proc.stderr
    assert "authentication bad_mac" in proc.stderr
    assert secoc.read_key_file(other, "aes-cmac").key_id in proc.stderr
    # an authenticated log replayed as if it were not: frames on IDs the scenario does not have
    with pytest.raises(ReplayLogError, match=r"frame 1 \(ID 0x[0-9a-f]+, before tick 0\): a frame on an ID this "
                                             r"scenario's DBC does not have"):
        mtjsim.replay(runs["udp-secoc-noise"], "controller", set={"security.auth": "none"})


def test_a_log_of_another_scenario_is_bad_input_naming_the_frame(runs, tmp_path):
    r = mtjsim.run("example2", set={"timing.duration": 0.05, "bus.interface": "virtual", "security.auth": "none"},
                   out=tmp_path / "ff", plots=False)
    assert r.ok
    proc = mtjsim_cli("replay", str(tmp_path / "ff" / "bus.blf"), "--role", "controller", "--scenario",
                      str(runs["virtual-none"] / "scenario.json"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert str(tmp_path / "ff" / "bus.blf") in proc.stderr and "(ID 0x" in proc.stderr
    assert "refused" in proc.stderr or "does not have" in proc.stderr


def test_an_ephemeral_key_log_and_a_realtime_run_are_bad_input(tmp_path):
    r = mtjsim.run("example1", set={"timing.duration": 0.2, "bus.interface": "virtual"}, out=tmp_path / "e",
                   plots=False)
    assert r.ok and r.summary["security"]["key"] == "ephemeral per run"
    with pytest.raises(ReplayLogError, match="ephemeral"):
        mtjsim.replay(tmp_path / "e", "controller")
    with pytest.raises(ReplayLogError, match=r"timing\.mode = realtime"):
        mtjsim.replay(tmp_path / "e", "controller", set={"timing.mode": "realtime"})


def test_bad_arguments_exit_2(runs, tmp_path):
    run = runs["inproc"]
    for args, words in ((["--role", "controller", "--tolerance", "tau9=1"], "no such signal"),
                        (["--role", "controller", "--tolerance", "x"], "not a number"),
                        (["--role", "controller", "--set", "controller.law=pid"], "controller.law")):
        proc = mtjsim_cli("replay", str(run), *args)
        assert proc.returncode == 2 and words in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    proc = mtjsim_cli("replay", str(tmp_path / "nothing.blf"), "--role", "plant")
    assert proc.returncode == 2 and "no such file" in proc.stderr


def test_the_shipped_regression_example_passes_and_its_canary_fails_as_meant():
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLES)],
                          capture_output=True, text=True, timeout=300, check=False,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, cwd=EXAMPLES)
    assert proc.returncode == 0 and "2 passed" in proc.stdout, proc.stdout + proc.stderr


def test_a_heartbeat_of_another_interface_version_is_bad_input(runs, tmp_path):
    from bridge.dbc import ID_PLANT_STATUS, NodeFault, NodeState

    run = runs["virtual-none"]  # E2E only: a heartbeat made again by the codec passes its CRC
    codec = make_plan(load_scenario(run / "scenario.json")).codec
    frames = list(can.LogReader(str(run / "bus.blf")))
    i = next(k for k, m in enumerate(frames) if m.arbitration_id == ID_PLANT_STATUS)
    d = codec.decode(frames[i])
    assert d is not None and d.version == 1
    frames[i] = codec.status("plant", NodeState(d.values["State"]), NodeFault(d.values["Fault"]), d.tick, d.counter,
                             version=2)
    log = _copy_run(run, tmp_path / "v2", frames)
    with pytest.raises(ReplayLogError, match=rf"{log}: frame {i + 1} \(ID 0x700, .*interface version 2; this "
                                             r"mtjsim's is 1"):
        mtjsim.replay(log, "controller")


def test_the_report_never_replaces_the_run_s_folder(runs):
    with pytest.raises(mtjsim.BadInput, match="the folder of the log itself"):
        mtjsim.replay(runs["udp-none"] / "bus.blf", "controller", out=runs["udp-none"])
    assert (runs["udp-none"] / "bus.blf").is_file()
