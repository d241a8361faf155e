"""SocketCAN for real: the co-simulation over the kernel's vcan0, checked with can-utils.

These run on any Linux host with vcan0 (and vcan1) up, and inside the CI's virtme-ng VM
(ci/vcan-vm.sh). Elsewhere they skip with the reason, except where MTJSIM_REQUIRE_VCAN=1 (the VM),
where a missing vcan0 is a failure.

Under the VM's software emulation every process start and every run costs tens of seconds: each test makes
one run over vcan0 (no plots: rendering them under emulation costs more than the run) and checks all it
can of it; the in-process reference they compare with is made once (``inproc_short``); what the host suite
checks over udp_multicast already (the CLI's DBC, the identity of udp_multicast and in-process runs) is not
checked again here.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter

import can
import cantools
import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, require_interface, resent, run, user_env

from bridge import secoc
from bridge.dbc import ID_COMMAND
from bridge.e2e import protect
from bridge.secoc import new_key_file
from mtjsim.engine.plan import load_scenario

pytestmark = pytest.mark.vcan
SHORT_S = 2
SHORT = (f"timing.duration={SHORT_S}",)


@pytest.fixture
def candump():
    if shutil.which("candump") is None:
        if os.environ.get("MTJSIM_REQUIRE_VCAN"):
            pytest.fail("candump (can-utils) is not installed")
        pytest.skip("candump (can-utils) is not installed")


def over_vcan(out, *overrides, channel="vcan0"):
    s = load_scenario(EXAMPLE1, ["bus.interface=socketcan", f"bus.channel={channel}", *SHORT, *overrides])
    return run(s, out, plots=False)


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


@pytest.fixture(scope="module")
def inproc_short(unattacked_ticks) -> bytes:
    """ticks.csv of the in-process run the vcan runs are compared with, byte for byte (the VM stage's other test
    files compare with the same one)."""
    return unattacked_ticks(SHORT_S)


def test_lockstep_over_vcan0_found_by_auto_is_identical_to_inproc_and_candump_sees_the_log(
        tmp_path, vcan0, candump, inproc_short):
    cap = Capture("vcan0", tmp_path / "candump.log")
    s = load_scenario(EXAMPLE1, ["bus.interface=auto", *SHORT])
    summary = run(s, tmp_path / "run", plots=False)
    frames = cap.stop()
    assert summary["interface"].startswith("socketcan vcan0")
    assert (tmp_path / "run" / "ticks.csv").read_bytes() == inproc_short
    assert summary["frames_logged"] == summary["frames_tx"] and summary["e2e_rejected"] == 0
    logged = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(tmp_path / "run" / "bus.blf"))]
    assert len(frames) == len(logged) == summary["frames_logged"]
    # the same frames, byte for byte, and each node's in the order it sent them (the log is merged from
    # the nodes' own records: two senders' frames close in time may interleave differently)
    assert sorted(frames) == sorted(logged)
    plant_ids = {0x080, 0x700, 0x1F0, 0x07F, 0x702, 0x6FE} | {0x100 + k for k in range(1, 32)}  # with its
    # authenticator and tag frames
    for ids in (plant_ids, None):
        def mine(seq, ids=ids):
            return [f for f in seq if (f[0] in plant_ids) == (ids is not None)]
        assert mine(frames) == mine(logged)
    # the run's DBC (the host suite checks it is what `mtjsim dbc` prints) decodes what candump saw
    db = cantools.database.load_string((tmp_path / "run" / "bus.dbc").read_text(), "dbc", strict=True)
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
    s = load_scenario(EXAMPLE1, ["bus.interface=socketcan", "bus.channel=vcan0", "timing.duration=3"])
    from mtjsim.engine import plan as assembly

    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    genuine = codec.commands(3, np.array([1.0, 2.0]))[0]
    bad_crc = bytearray(genuine.data)
    bad_crc[0] ^= 0xFF
    stale = protect(ID_COMMAND + 1, bytes(genuine.data), 0)  # valid CRC, a counter from long ago
    forged = {"bad_crc": bytes(bad_crc), "stale": bytes(stale)}
    frame = {kind: f"{ID_COMMAND + 1:03X}#{data.hex().upper()}" for kind, data in forged.items()}
    # can-utils alone, in a process of its own (a thread here would have the engine spawn its nodes rather
    # than fork them: minutes under the VM's emulation): once the run's first SYNC is on the bus, 20 pairs
    inject = subprocess.Popen(["bash", "-c", f"candump -n 1 vcan0,{0x080:03X}:7FF >/dev/null && for i in $(seq 20); "
                               f"do cansend vcan0 {frame['bad_crc']} && cansend vcan0 {frame['stale']} && sleep 0.02; "
                               "done"], stderr=subprocess.PIPE, text=True)
    try:
        summary = run(s, tmp_path, plots=False)
    finally:
        inject.kill()
        inject.wait()
    # what reached the plant while it ran is what it recorded: the forgeries in the log
    log = can.LogReader(str(tmp_path / "bus.blf"))
    logged = Counter(bytes(m.data) for m in log if m.arbitration_id == ID_COMMAND + 1)
    seen = {kind: logged[data] for kind, data in forged.items()}
    by = summary["e2e_rejected_by_reason"]
    assert seen["bad_crc"] > 5 and by["crc"] >= seen["bad_crc"], (seen, by)
    # a valid CRC with a counter from long ago: E2E alone would refuse it by its counter; with the default
    # authentication it never gets that far (no authenticator covers it); the same bytes again are repeats
    auth = summary["auth_rejected_by_reason"]
    assert summary["security"]["auth"] == "secoc" and auth["unauthenticated"] >= 1
    assert auth["unauthenticated"] + summary["plant"]["repeats_rx"] >= seen["stale"] > 5
    assert summary["frames_logged"] == summary["frames_tx"] + sum(seen.values())  # only the forgeries besides
    print("forged and seen", seen, "rejected", by)


def test_authenticated_can_fd_over_vcan0_carries_the_mac_in_the_frame(tmp_path, vcan0, candump, inproc_short):
    cap = Capture("vcan0", tmp_path / "candump.log")
    summary = over_vcan(tmp_path / "run", "bus.fd=true")
    frames = cap.stop()
    assert (tmp_path / "run" / "ticks.csv").read_bytes() == inproc_short
    assert all(m.is_fd for m in can.LogReader(str(tmp_path / "run" / "bus.blf")))
    assert len(frames) == summary["frames_logged"]
    assert "##" in (tmp_path / "candump.log").read_text()  # candump saw CAN FD frames
    assert summary["security"]["layout"] == "in-frame trailer (CAN FD)" and summary["auth_rejected"] == 0
    assert not any(fid in secoc.AUTH_IDS for fid, _ in frames)  # no authenticator (nor tag) frames
    assert summary["auth_verified"] >= 3 * 200  # SYNC, one sensor frame, one command frame a tick, each verified
    assert all(len(data) > 8 for _, data in frames)  # the 7-byte trailer makes every frame longer than 8 bytes


def test_wire_timing_over_vcan0_is_the_in_process_run_and_its_log_replays_exactly(tmp_path, vcan0):
    """bus.timing = wire over the kernel's vcan0 (250 kbit/s modelled): ticks.csv byte for byte the in-process run's,
    and the recorded bus.blf replays on both sides without a divergence, its frames identical (docs/replay.md)."""
    import mtjsim

    key = new_key_file(tmp_path / "run.key")
    wire = ("bus.timing=wire", "bus.bitrate=250000", "timing.duration=0.5", f"security.key_file={key}")
    summary = over_vcan(tmp_path / "vcan", *wire)
    assert summary["wire"]["late_commands"] == 0 and summary["wire"]["latency_s"]["mean"] > 0.004
    inproc = load_scenario(EXAMPLE1, ["engine=inproc", *wire])
    run(inproc, tmp_path / "inproc", plots=False)
    assert (tmp_path / "vcan" / "ticks.csv").read_bytes() == (tmp_path / "inproc" / "ticks.csv").read_bytes()
    for role in ("controller", "plant"):
        r = mtjsim.replay(tmp_path / "vcan" / "bus.blf", role, set={"security.key_file": str(key)})
        assert r.ok and r.frames_identical, r.lines()


def test_split_set_up_on_vcan1(tmp_path, vcan0):
    require_interface("vcan1")
    key = new_key_file(tmp_path / "shared.key")  # what `mtjsim key` writes (the host suite runs that)
    env = user_env(MTJSIM_KEY_FILE=str(key))  # nodes started by hand share a key (mtjsim run makes its own)
    # two processes each importing everything: minutes under the VM's emulation on a busy host (a plant
    # killed by a 120 s limit here while the controller was still starting), so their start-up may take long
    sets = ["--set", "bus.interface=socketcan", "--set", "bus.channel=vcan1", "--set", "timing.duration=1",
            "--set", "timing.startup_timeout=400"]
    ctrl = subprocess.Popen([sys.executable, "-m", "mtjsim", "controller", str(EXAMPLE1), *sets,
                             "--node-out", str(tmp_path)], env=env, stderr=subprocess.PIPE, text=True)
    try:
        plant = subprocess.run([sys.executable, "-m", "mtjsim", "plant", str(EXAMPLE1), *sets,
                                "--node-out", str(tmp_path)], env=env, capture_output=True, text=True, timeout=500)
    except BaseException:
        ctrl.kill()
        ctrl.wait()
        raise
    _, ctrl_err = ctrl.communicate(timeout=60)
    assert plant.returncode == 0, plant.stderr
    assert ctrl.returncode == 0, ctrl_err
    figures = json.loads((tmp_path / "plant.json").read_text())
    assert figures["rows"] == 100 and figures["e2e"]["rejected_total"] == 0


ROGUE_N = 2_500  # of each kind: the host suite's rogue sends 10^4 of each over 40 s (udp_multicast)
ROGUE_S = 10
ROGUE_SETS = (f"timing.duration={ROGUE_S}",)


@pytest.fixture(scope="module")
def unattacked(unattacked_ticks):
    return unattacked_ticks(ROGUE_S)


def test_a_rogue_on_vcan0_never_gets_through_and_every_frame_is_counted(tmp_path, vcan0, unattacked):
    """tests/test_security.py's rogue third process (forged command frames with valid E2E, replays of
    authentic frames), on the kernel's vcan0: none accepted, ticks.csv unchanged, all counted."""
    from test_security import attack, check_attack

    summary, sent = attack(tmp_path, "socketcan", "vcan0", 0, ROGUE_SETS, n=ROGUE_N)
    assert summary["interface"].startswith("socketcan vcan0")
    check_attack(summary, sent, (tmp_path / "ticks.csv").read_bytes(), unattacked, n=ROGUE_N, ticks_run=1000)
    print("rogue sent", sent, "rejected", summary["auth_rejected_by_reason"], "wall", summary["run_wall_s"])
