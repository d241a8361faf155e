"""The co-simulation over CAN: transparency against the in-process loop, the log, real time, faults,
supervision (a node that dies), seeds."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import can
import cantools
import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, resent, run, run_case, running_plants, user_env, wait_for

from mtjsim.engine.errors import RunFailed
from mtjsim.engine.plan import load_scenario

SHORT = ("timing.duration=2",)


def cosim(out, *overrides, interface="udp_multicast"):
    s = load_scenario(EXAMPLE1, [f"bus.interface={interface}", *SHORT, *overrides])
    return run(s, out, progress=False)


@pytest.fixture(scope="module")
def inproc_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("inproc")
    run_case(out, *SHORT)
    return out / "ticks.csv"


@pytest.mark.parametrize("interface", ["udp_multicast", "virtual"])
def test_lockstep_over_the_bus_is_identical_to_inproc(tmp_path, inproc_reference, interface):
    summary = cosim(tmp_path, interface=interface)
    assert (tmp_path / "ticks.csv").read_bytes() == inproc_reference.read_bytes()
    assert summary["frames_logged"] == summary["frames_tx"] > 0  # every frame on the bus is in the log
    assert summary["e2e_rejected"] == 0 and summary["frames_lost"] == 0
    assert 0 < summary["bus_load"] < 0.2
    assert summary["interface"].startswith(interface)


def test_can_log_reads_back_and_decodes_with_the_exported_dbc(tmp_path):
    summary = cosim(tmp_path)
    dbc = subprocess.run([sys.executable, "-m", "mtjsim", "dbc", str(EXAMPLE1)], capture_output=True, text=True,
                         check=True, env=user_env()).stdout
    assert dbc == (tmp_path / "bus.dbc").read_text()
    db = cantools.database.load_string(dbc, "dbc", strict=True)
    frames = list(can.LogReader(str(tmp_path / "bus.blf")))
    assert len(frames) == summary["frames_logged"]
    again = resent([(f.arbitration_id, bytes(f.data)) for f in frames])
    assert sum(again) == summary["frames_retransmitted"]  # a slow peer's tick sent again (lockstep recovery)
    frames = [f for f, a in zip(frames, again, strict=True) if not a]
    ticks = [db.decode_message(f.arbitration_id, f.data)["Tick"] for f in frames if f.arbitration_id == 0x080]
    assert ticks == list(range(200))
    taus = [db.decode_message(f.arbitration_id, f.data) for f in frames if f.arbitration_id == 0x201]
    ticks_csv = np.genfromtxt(tmp_path / "ticks.csv", delimiter=",", names=True)
    np.testing.assert_allclose([t["tau1"] for t in taus], ticks_csv["tau_cmd1"], atol=1e-12)


def test_asc_log_is_selectable(tmp_path):
    summary = cosim(tmp_path, "bus.log=asc", "timing.duration=0.5")
    assert (tmp_path / "bus.asc").exists()
    assert len(list(can.LogReader(str(tmp_path / "bus.asc")))) == summary["frames_logged"]


def test_fd_frames(tmp_path, inproc_reference):
    summary = cosim(tmp_path, "bus.fd=true")
    assert (tmp_path / "ticks.csv").read_bytes() == inproc_reference.read_bytes()
    assert all(f.is_fd for f in can.LogReader(str(tmp_path / "bus.blf")))
    assert summary["frames_tx"] < 3.5 * 200  # SYNC + one sensor frame + one command frame per tick


def test_realtime_run_accounts_for_its_timing(tmp_path):
    summary = cosim(tmp_path, "timing.mode=realtime")
    assert summary["ticks"] == 200 and not summary["partial"]
    plant = np.genfromtxt(tmp_path / "nodes" / "plant_ticks.csv", delimiter=",", names=True)
    # a tick whose answer was late ran on the newest earlier command: the count and the rows agree
    late_rows = int(np.sum(plant["cmd_tick"] < np.arange(200)))
    assert summary["late_commands"] == late_rows
    assert summary["deadline_misses"] == summary["plant"]["deadline_misses"] + summary["controller"]["deadline_misses"]
    timing = summary["timing"]
    for key in ("latency_us", "plant_tick_lateness_us", "controller_wake_lateness_us", "sample_age_us"):
        p = timing[key]
        assert 0 <= p["p50"] <= p["p99"] <= p["max"], key
    assert len(summary["plant"]["tick_lateness_us"]) and summary["plant"]["rows"] == 200
    # degraded exactly when the documented thresholds say so (the figures depend on the machine's load)
    expect = (summary["deadline_misses"] > 2 or late_rows > 10 or summary["watchdog_trips"] > 0
              or timing["controller_skipped_ticks"] > 10)
    assert summary["degraded"] == expect, summary["degraded_reasons"]
    print({k: timing[k].get("p99") for k in ("latency_us", "plant_tick_lateness_us", "sample_age_us")},
          "misses", summary["deadline_misses"], "late", late_rows)


def test_seeds(tmp_path):
    noisy = ("noise.q_std=1e-4", "noise.qd_std=1e-3", "timing.duration=0.5")
    cosim(tmp_path / "a", *noisy, "noise.seed=5")
    cosim(tmp_path / "b", *noisy, "noise.seed=5")
    cosim(tmp_path / "c", *noisy, "noise.seed=6")
    a, c = ((tmp_path / x / "ticks.csv").read_bytes() for x in "ac")
    assert a == (tmp_path / "b" / "ticks.csv").read_bytes() and a != c
    run_case(tmp_path / "i", *noisy, "noise.seed=5")  # and the same noise as the in-process loop
    assert a == (tmp_path / "i" / "ticks.csv").read_bytes()


def test_injected_frame_faults_are_rejected_counted_and_deterministic(tmp_path):
    # E2E's accounting, on its own (with authentication, tests/test_security.py counts the same faults)
    faults = ("security.auth=none", "faults.seed=2", "faults.command_corrupt=0.03", "faults.command_duplicate=0.03",
              "faults.command_replay=0.03", "faults.sensor_drop=0.02")
    summary = cosim(tmp_path / "udp", *faults)
    plant, ctrl = summary["plant"], summary["controller"]
    injected = ctrl["faults_injected"]
    by = summary["e2e_rejected_by_reason"]
    assert injected["corrupt"] > 0 and injected["duplicate"] > 0 and injected["replay"] > 0
    # every corrupted frame is rejected (crc, its copy too); every second copy of a good one is a repeat,
    # not new data (the controller's own answers sent again are repeats as well)
    repeats = plant["repeats_rx"] - ctrl["retransmitted_tx"]
    assert by["crc"] + repeats == injected["corrupt"] + injected["duplicate"]
    assert by["crc"] >= injected["corrupt"] and 0 < repeats <= injected["duplicate"]
    # every replayed old frame is rejected
    assert by["wrong_sequence"] >= injected["replay"]
    # a command set the modelled bus damaged, or a sensor set it lost, is a tick without a command
    assert plant["faults_injected"]["drop"] > 0 and summary["sensor_sets_lost"] > 0
    assert summary["no_command_ticks"] > 0 and summary["watchdog_trips"] == 0
    assert summary["e2e_rejected"] == sum(by.values()) and not summary["partial"]
    assert summary["frames_logged"] == summary["frames_tx"] and summary["log_complete"]
    # lockstep: the same faults give the same run on another transport
    cosim(tmp_path / "virtual", *faults, interface="virtual")
    assert (tmp_path / "udp" / "ticks.csv").read_bytes() == (tmp_path / "virtual" / "ticks.csv").read_bytes()


def test_killed_controller_ends_a_lockstep_run_without_a_stale_step(tmp_path):
    with pytest.raises(RunFailed, match=r"controller node killed by SIGKILL"):
        cosim(tmp_path, "faults.kill_controller_at=100")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["partial"] and summary["watchdog_trips"] == 0
    ticks = np.genfromtxt(tmp_path / "ticks.csv", delimiter=",", names=True)
    assert len(ticks) == 100 and np.all(ticks["cmd_age"] == 0)  # ticks 0..99, each with its own command
    assert _children(os.getpid()) == []  # nothing left running


def test_killed_controller_in_realtime_trips_the_watchdog(tmp_path):
    with pytest.raises(RunFailed, match=r"controller node killed by SIGKILL"):
        cosim(tmp_path, "faults.kill_controller_at=100", "timing.mode=realtime", "timing.duration=10")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["partial"] and summary["watchdog_trips"] >= 1
    if summary["watchdog_trips"] > 1:  # a trip before the kill is the machine's (a stall of 5 ticks): it says so
        assert summary["late_commands"] > 0 and summary["degraded"]
    ticks = np.genfromtxt(tmp_path / "ticks.csv", delimiter=",", names=True)
    after = ticks[100:]  # killed at tick 100
    zero = after["cmd_age"] >= 5  # watchdog_ticks = 5
    assert zero.sum() > 20 and np.all(after["tau1"][zero] == 0.0) and np.all(after["tau2"][zero] == 0.0)
    first = int(np.argmax(zero))
    assert first <= 10 and np.all(zero[first:])  # tripped within the watchdog's ticks of the kill, for good
    assert np.all(np.diff(after["cmd_age"][first:]) == 1)  # from the kill on, never a command
    assert _children(os.getpid()) == []


def test_killed_plant_stops_the_controller(tmp_path):
    with pytest.raises(RunFailed, match=r"plant node killed by SIGKILL") as err:
        cosim(tmp_path, "faults.kill_plant_at=80", "timing.cmd_timeout=0.5")
    assert "sensors stale" in str(err.value)  # the controller stopped by itself
    assert _children(os.getpid()) == []


def _alive(pid: int) -> bool:
    try:
        stat = open(f"/proc/{pid}/stat").read()  # noqa: SIM115
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _children(pid: int) -> list[int]:
    """Living (not zombie) child processes of `pid`, from /proc."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = open(f"/proc/{entry}/stat").read()  # noqa: SIM115
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(entry))
    return found


def plant_ticks_done(out) -> int:
    """The plant's ticks done while it runs, from its progress board in the run's staging folder beside `out`
    (mtjsim.engine.outdir); -1 before it runs."""
    return max(running_plants(out.parent.glob(f".mtjsim-staging-{out.name}-*/nodes/plant.progress")), default=-1)


def test_ctrl_c_stops_both_nodes_and_leaves_nothing_running(tmp_path):
    env = user_env()
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "mtjsim", "run", str(EXAMPLE1), "--out", str(out),
                             "--set", "bus.interface=udp_multicast", "--set", "timing.mode=realtime",
                             "--set", "timing.duration=60"], env=env, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: len(_children(proc.pid)) >= 2, what="the two nodes")
        nodes = _children(proc.pid)
        assert len(nodes) == 2
        wait_for(lambda: plant_ticks_done(out) >= 10, what="the plant's tenth tick")  # the run is going
        seen = plant_ticks_done(out)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert not any(_alive(pid) for pid in nodes)  # no orphan, wherever it might have been reparented
    summary = json.loads((out / "summary.json").read_text())
    # what ran before the interrupt is kept, marked partial: at least the ticks the plant had done, not all
    assert summary["partial"] and seen <= summary["ticks"] < 6000
