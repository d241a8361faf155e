"""The faults the rig must survive (faults.*): bursts of drops, delays, reordering, bus-off, a stuck sensor,
a paused controller — each injected, detected and counted, and (lockstep) deterministic for a seed."""

from __future__ import annotations

import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, mtjsim, run, run_case

from mtjsim.engine.plan import load_scenario

SHORT = ("timing.duration=3",)
WATCHDOG = 5  # timing.watchdog_ticks' default


def cosim(out, *overrides, interface="udp_multicast"):
    s = load_scenario(EXAMPLE1, [f"bus.interface={interface}", *SHORT, *overrides])
    return run(s, out, plots=False)


def ticks(out) -> np.ndarray:
    return np.genfromtxt(out / "ticks.csv", delimiter=",", names=True)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    run_case(out, *SHORT)
    return (out / "ticks.csv").read_bytes()


def same_on_virtual(tmp_path, summary_dir, *faults):
    cosim(tmp_path / "virtual", *faults, interface="virtual")
    return (summary_dir / "ticks.csv").read_bytes() == (tmp_path / "virtual" / "ticks.csv").read_bytes()


def test_bursts_of_drops_are_ticks_without_a_set_and_deterministic(tmp_path):
    faults = ("faults.seed=3", "faults.command_burst=0.03", "faults.sensor_burst=0.03", "faults.burst_ticks=4")
    s = cosim(tmp_path / "udp", *faults)
    plant, ctrl = s["faults_injected"]["plant"], s["faults_injected"]["controller"]
    assert plant["burst"] > 0 and ctrl["burst"] > 0 and not s["partial"]
    # a burst loses whole sets: SYNC + 2 sensor frames + their 2 tag frames and authenticator frame, or a command +
    # its tag and authenticator frames
    assert plant["burst_dropped"] == 6 * s["sensor_sets_lost"]
    assert ctrl["burst_dropped"] == 3 * s["no_command_ticks"]
    assert s["no_command_ticks"] + s["sensor_sets_lost"] <= 4 * (plant["burst"] + ctrl["burst"])
    assert s["longest_command_gap_ticks"] >= 4
    assert same_on_virtual(tmp_path, tmp_path / "udp", *faults)


def test_delayed_sets_arrive_too_late_are_refused_and_counted(tmp_path):
    faults = ("faults.seed=4", "faults.command_delay=0.05", "faults.sensor_delay=0.05", "faults.delay_ticks=3")
    s = cosim(tmp_path / "udp", *faults)
    plant, ctrl = s["plant"], s["controller"]
    delayed_cmd, delayed_sensor = s["faults_injected"]["controller"]["delay"], s["faults_injected"]["plant"]["delay"]
    assert delayed_cmd > 0 and delayed_sensor > 0 and not s["partial"]
    # in lockstep a set that comes delay_ticks late is lost for its tick (the hold policy applies) ...
    assert s["no_command_ticks"] == delayed_cmd and s["sensor_sets_lost"] == delayed_sensor
    # ... and when it does come (the last one may still have been in the injector when the run ended), authentic
    # but old: a command set's freshness is not the plant's tick, the plant refuses its tag and authenticator
    # frames (and so its command frame); a sensor set is within the controller's hold span, and E2E's counter
    # supervision refuses it
    assert plant["auth"]["rejected"]["stale_freshness"] >= 2 * (delayed_cmd - 1)
    assert plant["auth"]["rejected"]["unauthenticated"] >= delayed_cmd - 1
    assert ctrl["e2e"]["rejected_total"] >= delayed_sensor - 1
    by = s["auth_rejected_by_reason"]
    assert by["bad_mac"] == 0 and by["replay"] == 0  # authentic, and never seen before
    assert same_on_virtual(tmp_path, tmp_path / "udp", *faults)


def test_reordered_frames_change_nothing_and_are_counted(tmp_path, clean):
    s = cosim(tmp_path, "faults.seed=5", "faults.command_reorder=0.3", "faults.sensor_reorder=0.3")
    injected = s["faults_injected"]["plant"]["reorder"] + s["faults_injected"]["controller"]["reorder"]
    assert injected > 50
    # reversed: the authenticator comes before its frames; the set verifies when its last frame arrives
    assert s["reordered_sets_rx"] == injected
    assert (tmp_path / "ticks.csv").read_bytes() == clean  # sets are matched by counter: no harm done
    assert s["auth_rejected"] == 0 and s["e2e_rejected"] == 0


def test_controller_bus_off_zero_torque_after_the_watchdog_then_recovery(tmp_path):
    faults = ("faults.bus_off_node=controller", "faults.bus_off_at=100", "faults.bus_off_ticks=30")
    s = cosim(tmp_path / "udp", *faults)
    t = ticks(tmp_path / "udp")
    # the controller was off the bus for 30 ticks (it neither sent nor took a set of them: how many of those it
    # saw go by depends on how fast the plant went meanwhile), and the plant knew the span
    assert s["controller_bus_off_ticks"] == 30 and s["controller"]["bus_off_sets_ignored"] <= 30
    assert s["watchdog_trips"] == 1 and not s["partial"]
    age = t["cmd_age"].astype(int)
    assert list(age[100:130]) == list(range(1, 31))  # nothing from the controller for the span
    # held while younger than the watchdog (cmd_age 1..4), zero torque from cmd_age 5 on
    assert np.all(t["tau1"][100:100 + WATCHDOG - 1] == t["tau1"][99])
    assert np.all(t["tau1"][100 + WATCHDOG - 1:130] == 0) and np.all(t["tau2"][100 + WATCHDOG - 1:130] == 0)
    assert age[130] == 0 and np.all(age[130:] == 0)  # back on the bus: a command every tick again
    assert same_on_virtual(tmp_path, tmp_path / "udp", *faults)


def test_plant_bus_off_is_a_span_of_lost_sensor_sets(tmp_path):
    faults = ("faults.bus_off_node=plant", "faults.bus_off_at=100", "faults.bus_off_ticks=30")
    s = cosim(tmp_path / "udp", *faults)
    assert s["sensor_sets_lost"] == 30 and s["faults_injected"]["plant"]["bus_off_dropped"] >= 4 * 30
    assert s["watchdog_trips"] == 1 and not s["partial"]
    age = ticks(tmp_path / "udp")["cmd_age"].astype(int)
    assert list(age[100:130]) == list(range(1, 31)) and np.all(age[130:] == 0)
    assert same_on_virtual(tmp_path, tmp_path / "udp", *faults)


def test_a_stuck_sensor_is_detected_and_the_arm_stopped_until_it_moves_again(tmp_path):
    s = cosim(tmp_path, "faults.stuck_sensor=1", "faults.stuck_at=100", "faults.stuck_ticks=50")
    t = ticks(tmp_path)
    assert np.all(t["q_meas1"][100:150] == t["q_meas1"][100]) and t["q1"][149] != t["q1"][100]
    # detected on its third identical reading; from then on no command: hold, then zero torque
    assert s["stuck_sensor_detected_at"] == 102 and s["stuck_sensor_ticks"] == 48
    assert np.all(t["tau1"][102 + WATCHDOG:150] == 0)
    assert np.all(t["cmd_age"][151:] == 0) and not s["partial"]  # the reading moves again: commands resume


def test_a_sensor_stuck_for_good_ends_in_a_safe_stop(tmp_path):
    s = cosim(tmp_path, "faults.stuck_sensor=2", "faults.stuck_at=100")
    t = ticks(tmp_path)
    assert s["stuck_sensor_detected_at"] == 102 and s["stuck_sensor_ticks"] == 300 - 102
    assert np.all(t["tau1"][102 + WATCHDOG:] == 0) and np.all(t["tau2"][102 + WATCHDOG:] == 0)
    assert s["watchdog_trips"] == 1 and not s["partial"]


def test_a_paused_controller_in_lockstep_costs_time_not_results(tmp_path, clean):
    s = cosim(tmp_path, "faults.pause_controller_at=100", "faults.pause_s=1.0")
    assert s["controller_paused"]["s"] >= 1.0 and s["lockstep_resends"] > 0
    assert (tmp_path / "ticks.csv").read_bytes() == clean


def test_a_paused_controller_in_realtime_zero_torque_within_the_watchdog_then_recovery(tmp_path):
    s = cosim(tmp_path, "timing.mode=realtime", "timing.duration=5", "faults.pause_controller_at=150",
              "faults.pause_s=1.0")
    t = ticks(tmp_path)
    at = s["controller_paused"]["at_tick"]
    assert s["controller_paused"]["s"] >= 1.0 and s["watchdog_trips"] >= 1 and s["degraded"]
    age = t["cmd_age"].astype(int)
    # the pause: a gap of about pause_s / dt ticks starting within a tick or two of the SIGSTOP
    gaps = [n for n in range(at - 2, at + 4) if age[n] == 0 and age[n + 1] == 1]
    assert gaps, age[at - 2: at + 8]
    start = gaps[-1]
    length = int(np.argmax(age[start + 1:] == 0))
    assert 80 <= length <= 200, length
    # zero torque from the watchdog's tick on, for the whole pause, and commands again after it
    assert np.all(t["tau1"][start + WATCHDOG + 1:start + length] == 0)
    assert np.all(t["tau2"][start + WATCHDOG + 1:start + length] == 0)
    assert age[start + length + 1] == 0 and s["ticks"] == 500  # recovered; the run completed


@pytest.mark.parametrize(("sets", "key"), [
    (["faults.delay_ticks=9"], "faults.delay_ticks"),
    (["faults.bus_off_at=10"], "faults.bus_off_node"),
    (["faults.stuck_sensor=3", "faults.stuck_at=1"], "faults.stuck_sensor"),
    (["faults.pause_controller_at=5", "bus.interface=virtual"], "faults.pause_controller_at"),
    (["faults.command_burst=1.5"], "faults.command_burst"),
    (["faults.command_burst=0.1", "engine=inproc"], "faults"),
])
def test_bad_fault_settings_are_bad_input_naming_the_key(sets, key):
    args = [a for s in sets for a in ("--set", s)]
    r = mtjsim("run", str(EXAMPLE1), *args, timeout=120)
    assert r.returncode == 2 and key in r.stderr, r.stderr
