"""SocketCAN for real: the co-simulation over the kernel's vcan0, checked with can-utils.

These run on any Linux host with vcan0 (and vcan1) up, and inside the CI's virtme-ng VM
(ci/vcan-vm.sh). Elsewhere they skip with the reason, except where MTJSIM_REQUIRE_VCAN=1 (the VM),
where a missing vcan0 is a failure.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time

import can
import cantools
import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, resent, run, run_case, user_env

from bridge.bus import interface_up
from bridge.dbc import ID_COMMAND
from bridge.e2e import protect
from mtjsim.engine.plan import load_scenario

pytestmark = pytest.mark.vcan
SHORT = ("timing.duration=2",)


def _require(name: str) -> None:
    if interface_up(name):
        return
    reason = (f"no {name} up on this kernel (modprobe vcan && ip link add {name} type vcan && "
              f"ip link set up {name}); CI runs these inside a VM: ci/vcan-vm.sh")
    if os.environ.get("MTJSIM_REQUIRE_VCAN"):
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture
def vcan0():
    _require("vcan0")
    return "vcan0"


@pytest.fixture
def candump():
    if shutil.which("candump") is None:
        if os.environ.get("MTJSIM_REQUIRE_VCAN"):
            pytest.fail("candump (can-utils) is not installed")
        pytest.skip("candump (can-utils) is not installed")


def over_vcan(out, *overrides, channel="vcan0"):
    s = load_scenario(EXAMPLE1, ["bus.interface=socketcan", f"bus.channel={channel}", *SHORT, *overrides])
    return run(s, out, progress=False)


class Capture:
    """candump -L on an interface, alongside a run."""

    def __init__(self, channel: str, path):
        self.path = path
        self.file = path.open("w")
        self.proc = subprocess.Popen(["candump", "-L", channel], stdout=self.file, stderr=subprocess.PIPE)
        time.sleep(0.3)

    def stop(self) -> list[tuple[int, bytes]]:
        time.sleep(0.3)
        self.proc.terminate()
        self.proc.wait(5)
        self.file.close()
        frames = []
        for line in self.path.read_text().splitlines():
            m = re.match(r"\(\d+\.\d+\) \S+ ([0-9A-F]+)#{1,2}([0-9A-F]*)", line)
            if m:
                data = m.group(2)
                if "##" in line:  # CAN FD: the first nibble after ## is the flags
                    data = data[1:]
                frames.append((int(m.group(1), 16), bytes.fromhex(data)))
        return frames


def test_lockstep_over_vcan0_is_identical_to_udp_multicast_and_inproc(tmp_path, vcan0):
    summary = over_vcan(tmp_path / "vcan")
    assert summary["interface"].startswith("socketcan vcan0")
    run_case(tmp_path / "inproc", *SHORT)
    s = load_scenario(EXAMPLE1, ["bus.interface=udp_multicast", *SHORT])
    run(s, tmp_path / "udp", progress=False)
    vcan = (tmp_path / "vcan" / "ticks.csv").read_bytes()
    assert vcan == (tmp_path / "inproc" / "ticks.csv").read_bytes()
    assert vcan == (tmp_path / "udp" / "ticks.csv").read_bytes()
    assert summary["frames_logged"] == summary["frames_tx"] and summary["e2e_rejected"] == 0


def test_auto_finds_vcan0(tmp_path, vcan0):
    s = load_scenario(EXAMPLE1, ["bus.interface=auto", "timing.duration=0.3"])
    assert run(s, tmp_path, progress=False)["interface"].startswith("socketcan vcan0")


def test_candump_sees_what_the_log_holds_and_the_dbc_decodes_it(tmp_path, vcan0, candump):
    cap = Capture("vcan0", tmp_path / "candump.log")
    summary = over_vcan(tmp_path / "run")
    frames = cap.stop()
    logged = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(tmp_path / "run" / "bus.blf"))]
    assert len(frames) == len(logged) == summary["frames_logged"]
    # the same frames, byte for byte, and each node's in the order it sent them (the log is merged from
    # the nodes' own records: two senders' frames close in time may interleave differently)
    assert sorted(frames) == sorted(logged)
    plant_ids = {0x080, 0x700, 0x1F0, 0x702} | {0x100 + k for k in range(1, 32)}  # with its authenticators
    for ids in (plant_ids, None):
        def mine(seq, ids=ids):
            return [f for f in seq if (f[0] in plant_ids) == (ids is not None)]
        assert mine(frames) == mine(logged)
    dbc = subprocess.run([sys.executable, "-m", "mtjsim", "dbc", str(EXAMPLE1)], capture_output=True, text=True,
                         check=True, env=user_env()).stdout
    db = cantools.database.load_string(dbc, "dbc", strict=True)
    decoded = [db.decode_message(fid, data) for fid, data in frames]
    # one SYNC per tick, besides the copies a node sent again (lockstep recovery, counted)
    firsts = [(fid, d) for (fid, data), d, again in zip(frames, decoded, resent(frames), strict=True) if not again]
    assert len(frames) - len(firsts) == summary["frames_retransmitted"]
    ticks = [d["Tick"] for fid, d in firsts if fid == 0x080]
    assert ticks == list(range(200))
    q1 = [d["q1"] for fid, d in firsts if fid == 0x101]
    csv = np.genfromtxt(tmp_path / "run" / "ticks.csv", delimiter=",", names=True)
    np.testing.assert_allclose(q1, csv["q_meas1"], atol=1e-12)


def test_forged_command_frames_from_cansend_are_rejected_and_counted(tmp_path, vcan0):
    if shutil.which("cansend") is None:
        pytest.fail("cansend (can-utils) is not installed")
    s = load_scenario(EXAMPLE1, ["bus.interface=socketcan", "bus.channel=vcan0", "timing.duration=4"])
    from mtjsim.engine import plan as assembly

    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    genuine = codec.commands(3, np.array([1.0, 2.0]))[0]
    bad_crc = bytearray(genuine.data)
    bad_crc[0] ^= 0xFF
    stale = protect(ID_COMMAND + 1, bytes(genuine.data), 0)  # valid CRC, a counter from long ago
    forged = {"bad_crc": bytes(bad_crc).hex().upper(), "stale": bytes(stale).hex().upper()}
    sent = {"bad_crc": 0, "stale": 0}
    done = threading.Event()

    def inject():
        with can.Bus(interface="socketcan", channel="vcan0") as watch:  # wait until the run is going
            while not done.is_set():
                msg = watch.recv(0.5)
                if msg is not None and msg.arbitration_id == 0x080:
                    break
        while not done.is_set() and sum(sent.values()) < 40:
            for kind, data in forged.items():
                subprocess.run(["cansend", "vcan0", f"{ID_COMMAND + 1:03X}#{data}"], check=True)
                sent[kind] += 1
            time.sleep(0.02)

    t = threading.Thread(target=inject)
    t.start()
    try:
        summary = run(s, tmp_path, progress=False)
    finally:
        done.set()
        t.join()
    by = summary["e2e_rejected_by_reason"]
    assert sent["bad_crc"] > 5 and by["crc"] >= sent["bad_crc"]
    # a valid CRC with a counter from long ago: E2E alone would refuse it by its counter; with the default
    # authentication it never gets that far (no authenticator covers it); the same bytes again are repeats
    auth = summary["auth_rejected_by_reason"]
    assert summary["security"]["auth"] == "secoc" and auth["unauthenticated"] >= 1
    assert auth["unauthenticated"] + summary["plant"]["repeats_rx"] >= sent["stale"]
    assert summary["frames_logged"] == summary["frames_tx"] + sum(sent.values())  # the forgeries are in the log
    print("forged", sent, "rejected", by)


def test_can_fd_over_vcan(tmp_path, vcan0, candump):
    cap = Capture("vcan0", tmp_path / "candump.log")
    summary = over_vcan(tmp_path / "run", "bus.fd=true")
    frames = cap.stop()
    run_case(tmp_path / "inproc", *SHORT)
    assert (tmp_path / "run" / "ticks.csv").read_bytes() == (tmp_path / "inproc" / "ticks.csv").read_bytes()
    assert all(m.is_fd for m in can.LogReader(str(tmp_path / "run" / "bus.blf")))
    assert len(frames) == summary["frames_logged"] and any(len(d) > 8 for _, d in frames)
    assert "##" in (tmp_path / "candump.log").read_text()


def test_split_set_up_on_vcan1(tmp_path, vcan0):
    _require("vcan1")
    key = tmp_path / "shared.key"
    subprocess.run([sys.executable, "-m", "mtjsim", "key", str(key)], check=True, env=user_env(), capture_output=True)
    env = user_env(MTJSIM_KEY_FILE=str(key))  # nodes started by hand share a key (mtjsim run makes its own)
    sets = ["--set", "bus.interface=socketcan", "--set", "bus.channel=vcan1", "--set", "timing.duration=1"]
    ctrl = subprocess.Popen([sys.executable, "-m", "mtjsim", "controller", str(EXAMPLE1), *sets,
                             "--node-out", str(tmp_path)], env=env, stderr=subprocess.PIPE, text=True)
    plant = subprocess.run([sys.executable, "-m", "mtjsim", "plant", str(EXAMPLE1), *sets,
                            "--node-out", str(tmp_path)], env=env, capture_output=True, text=True, timeout=120)
    _, ctrl_err = ctrl.communicate(timeout=60)
    assert plant.returncode == 0, plant.stderr
    assert ctrl.returncode == 0, ctrl_err
    figures = json.loads((tmp_path / "plant.json").read_text())
    assert figures["rows"] == 100 and figures["e2e"]["rejected_total"] == 0


@pytest.fixture(scope="module")
def unattacked(tmp_path_factory):
    out = tmp_path_factory.mktemp("unattacked")
    run_case(out, "timing.duration=40")
    return (out / "ticks.csv").read_bytes()


def test_a_rogue_on_vcan0_never_gets_through_and_every_frame_is_counted(tmp_path, vcan0, unattacked):
    """tests/test_security.py's rogue third process (10^4 forged command frames with valid E2E, 10^4
    replays of authentic frames), on the kernel's vcan0: none accepted, ticks.csv unchanged, all counted."""
    from test_security import attack, check_attack

    summary, sent = attack(tmp_path, "socketcan", "vcan0", 0)
    assert summary["interface"].startswith("socketcan vcan0")
    check_attack(summary, sent, (tmp_path / "ticks.csv").read_bytes(), unattacked)
    print("rogue sent", sent, "rejected", summary["auth_rejected_by_reason"], "wall", summary["run_wall_s"])


def test_authenticated_can_fd_over_vcan0_carries_the_mac_in_the_frame(tmp_path, vcan0, candump):
    cap = Capture("vcan0", tmp_path / "candump.log")
    summary = over_vcan(tmp_path / "run", "bus.fd=true")
    frames = cap.stop()
    assert summary["security"]["layout"] == "in-frame trailer (CAN FD)" and summary["auth_rejected"] == 0
    assert not any(fid in (0x1F0, 0x2F0, 0x702, 0x703) for fid, _ in frames)  # no authenticator frames
    assert summary["auth_verified"] >= 3 * 200  # SYNC, one sensor frame, one command frame a tick, each verified
    assert all(len(data) > 8 for _, data in frames)  # the 7-byte trailer makes every frame longer than 8 bytes
    run_case(tmp_path / "inproc", *SHORT)
    assert (tmp_path / "run" / "ticks.csv").read_bytes() == (tmp_path / "inproc" / "ticks.csv").read_bytes()
