"""Authentication of the frames (bridge/secoc.py): what gets through and what does not, the counts, the
key's life, and a rogue third process on the bus that never moves the arm."""

from __future__ import annotations

import contextlib
import json
import os
import random
import subprocess
import sys
from pathlib import Path

import adversary
import can
import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, mtjsim, run, run_case, user_env

from bridge import secoc
from bridge.bus import fresh_multicast
from bridge.codec import Codec
from bridge.dbc import ID_COMMAND, ID_CTRL_STATUS, NodeFault, NodeState, dbc_text
from bridge.dbc import Layout as DbcLayout
from bridge.link import Link
from mtjsim.engine.errors import RunFailed
from mtjsim.engine.plan import load_scenario

TESTS = Path(__file__).resolve().parent


# -- the layer on its own: two links on a virtual bus ------------------------------------------------


def make_codec(fd=False, scope="all") -> Codec:
    trailer = 8 * secoc.TRAILER_BYTES if fd else 0
    layout = DbcLayout(2, 2, fd, (1000.0, 1000.0), sensor_trailer_bits=trailer if scope == "all" else 0,
                       command_trailer_bits=trailer)
    streams = secoc.Streams.of(scope, fd, [0x100 + k for k in range(1, len(layout.sensor_frames) + 1)],
                               [ID_COMMAND + k for k in range(1, len(layout.command_frames) + 1)])
    return Codec(layout, dbc_text(layout, ["rad"] * 2, ["rad/s"] * 2, ["N.m"] * 2, auth=streams), auth=streams)


def key(secret=b"k" * 16, algorithm="aes-cmac") -> secoc.Key:
    return secoc.Key(algorithm, secret[: secoc.MACS[algorithm]], "test")


def pair(fd=False, ctrl_key=None, plant_key=None):
    """A controller link and a plant link on one virtual bus, each with its own key (the same by default)."""
    codec = make_codec(fd)
    channel = f"secoc-{random.getrandbits(40)}"
    links = {}
    for role, k in (("ctrl", ctrl_key or key()), ("plant", plant_key or key())):
        accept = codec.ctrl_ids if role == "plant" else codec.plant_ids
        sec = secoc.make_security(k, "test", codec.auth, codec.protection, accept)
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        links[role] = Link(bus, codec, accept, security=sec)
    links["plant"].channel = channel
    return codec, links["ctrl"], links["plant"]


def receive_all(link: Link) -> list:
    out = []
    while (f := link.receive(0.05)) is not None:
        out.append(f)
    return out


def close(*links: Link) -> None:
    for link in links:
        link.bus.shutdown()


@pytest.mark.parametrize("fd", [False, True])
def test_authentic_frames_pass_and_arrive_unchanged(fd):
    codec, ctrl, plant = pair(fd)
    try:
        for n in range(40):
            ctrl.send(codec.commands(n, np.array([n * 0.5, -1.0])))
            got = receive_all(plant)
            assert [f.kind for f in got] == ["command"] and got[0].counter == codec.protection.counter_for(n)
            assert codec.command_values(got) == pytest.approx([n * 0.5, -1.0], abs=1e-3)
        fig = plant.figures()["auth"]
        assert fig["rejected_total"] == 0 and fig["verified"] == 40
        # classical CAN: a tag frame and an authenticator frame per command set; FD: the MAC rides in the frame
        assert ctrl.tx == (40 if fd else 120)
    finally:
        close(ctrl, plant)


@pytest.mark.parametrize("fd", [False, True])
def test_a_forged_frame_with_valid_e2e_never_gets_through_nor_disturbs_the_counter(fd):
    codec, ctrl, plant = pair(fd)
    rogue = can.Bus(interface="virtual", channel=plant.channel, receive_own_messages=False)
    try:
        ctrl.send(codec.commands(0, np.zeros(2)))
        assert len(receive_all(plant)) == 1
        for i in range(5):  # valid CRC, the counter the plant expects next, made-up torques
            rogue.send(codec.commands(1, np.array([99.0 + i, 99.0]))[0])
        assert receive_all(plant) == []
        ctrl.send(codec.commands(1, np.array([1.0, 2.0])))  # the genuine tick 1 still passes E2E and MAC
        got = receive_all(plant)
        assert codec.command_values(got) == pytest.approx([1.0, 2.0], abs=1e-3)
        rejected = plant.figures()["auth"]["rejected"]
        assert (rejected["unauthenticated"] if not fd else rejected["bad_mac"]) == 5
        assert plant.figures()["e2e"]["rejected_total"] == 0
    finally:
        close(ctrl, plant)
        rogue.shutdown()


@pytest.mark.parametrize("fd", [False, True])
def test_a_replay_fails_freshness_while_a_retransmission_is_a_repeat(fd):
    codec, ctrl, plant = pair(fd)
    try:
        recorded = []
        for n in range(30):
            ctrl.send(codec.commands(n, np.array([float(n), 0.0])))
            recorded.append(list(ctrl.last_sent))
            assert len(receive_all(plant)) == 1
        # the lockstep retransmission: tick 29's frames again, byte for byte -> recognised as a repeat
        ctrl.send(recorded[-1], inject=False, retransmission=True)
        again = receive_all(plant)
        assert again and all(f.repeat for f in again)
        assert plant.figures()["auth"]["rejected_total"] == 0
        # a replay of older authentic frames (with their authenticators, older than the recent window, which
        # would count as retransmissions): rejected by freshness
        for frames in (recorded[29 - codec.protection.counter_window - 1], recorded[10]):
            for m in frames:  # sent on the bus directly, as a third party's would be
                ctrl.bus.send(m)
        assert receive_all(plant) == []
        rejected = plant.figures()["auth"]["rejected"]
        if fd:
            assert rejected["replay"] == 2
        else:  # the tag and authenticator frames by their FV; the command frames they covered are never
            # authenticated again
            assert rejected["replay"] == 4 and plant.figures()["auth"]["rejected_total"] == 6
        # a replay from beyond the window: stale
        many = []
        for n in range(30, 30 + secoc.WINDOW + 5):
            ctrl.send(codec.commands(n, np.array([float(n), 0.0])))
            many.append(list(ctrl.last_sent))
            receive_all(plant)
        for m in many[0]:
            ctrl.bus.send(m)
        assert receive_all(plant) == []
        assert plant.figures()["auth"]["rejected"]["stale_freshness"] == (1 if fd else 2)  # classical: + its tag
    finally:
        close(ctrl, plant)


@pytest.mark.parametrize("fd", [False, True])
def test_another_key_fails_the_mac(fd):
    codec, ctrl, plant = pair(fd, ctrl_key=key(b"A" * 16), plant_key=key(b"B" * 16))
    try:
        for n in range(5):
            ctrl.send(codec.commands(n, np.zeros(2)))
            assert receive_all(plant) == []
        v = plant.security.verifier
        assert v.mac_failures == 5 and v.verified == 0
        # classical CAN: each set's tag frame (its check fails) and its authenticator (its set's tag frames failed);
        # CAN FD: each frame's trailer
        assert plant.figures()["auth"]["rejected"]["bad_mac"] == (5 if fd else 10)
    finally:
        close(ctrl, plant)


def test_an_authenticator_before_its_frames_still_verifies_and_is_counted_as_reordered():
    codec, ctrl, plant = pair()
    try:
        ctrl.send(codec.commands(0, np.zeros(2)))
        receive_all(plant)
        frames = ctrl.security.signer.secure(codec.commands(1, np.array([3.0, 4.0])))
        for m in reversed(frames):
            ctrl.bus.send(m)
        got = receive_all(plant)
        assert codec.command_values(got) == pytest.approx([3.0, 4.0], abs=1e-3)
        assert plant.security.verifier.early == 1 and plant.figures()["auth"]["rejected_total"] == 0
    finally:
        close(ctrl, plant)


def test_heartbeats_are_authenticated_too():
    codec, ctrl, plant = pair()
    try:
        ctrl.send([codec.status("ctrl", NodeState.RUNNING, NodeFault.NO_COMMAND, 7, 0)], inject=False)
        got = receive_all(plant)
        assert got[0].kind == "ctrl_status" and got[0].fault == NodeFault.NO_COMMAND
        forged = codec.status("ctrl", NodeState.DONE, NodeFault.NONE, 8, 1)  # valid E2E, no authenticator
        assert forged.arbitration_id == ID_CTRL_STATUS
        ctrl.bus.send(forged)
        assert receive_all(plant) == []  # a forged "done" never ends the plant's run
    finally:
        close(ctrl, plant)


def test_a_recent_authentic_frame_replayed_twice_never_passes_for_a_retransmission():
    """A byte-identical copy of a recent authenticator re-offers its frames to E2E only when E2E refused them
    the first time (a lockstep retransmission after a gap); otherwise it is a repeat, however often it comes —
    or E2E's rule for the same frame sent again would take an old heartbeat on its second copy."""
    codec, ctrl, plant = pair()
    try:
        beats = []
        for i in range(4):
            ctrl.send([codec.status("ctrl", NodeState.RUNNING, NodeFault.NONE, 10 * i, i)], inject=False)
            beats.append(list(ctrl.last_sent))
            assert len(receive_all(plant)) == 1
        for _ in range(2):
            for m in beats[1]:
                ctrl.bus.send(m)
            assert receive_all(plant) == []
        assert plant.figures()["e2e"]["rejected_total"] == 0
        assert plant.figures()["auth"]["rejected"]["unauthenticated"] == 1  # the status frame, held once
        assert plant.figures()["repeats_rx"] == 5  # its second copy, and the tag and authenticator frames twice
    finally:
        close(ctrl, plant)


def test_key_files(tmp_path):
    path = secoc.new_key_file(tmp_path / "k", "aes-cmac")
    assert (path.stat().st_mode & 0o777) == 0o600
    k = secoc.read_key_file(path, "aes-cmac")
    assert len(k.secret) == 16 and k.secret.hex() not in repr(k)
    with pytest.raises(FileExistsError):
        secoc.new_key_file(path)
    os.chmod(path, 0o644)
    with pytest.raises(secoc.KeyFileError, match="readable by others"):
        secoc.read_key_file(path, "aes-cmac")
    os.chmod(path, 0o600)
    with pytest.raises(secoc.KeyFileError, match="hmac-sha256 needs 32"):
        secoc.read_key_file(path, "hmac-sha256")
    with pytest.raises(secoc.KeyFileError, match="cannot read"):
        secoc.read_key_file(tmp_path / "missing", "aes-cmac")


def test_aes_cmac_is_the_standard_one():
    # RFC 4493 example 2 (AES-128, 16-byte message): the first 5 bytes of 070a16b46b4d4144f79bdd9dd04a287c
    rfc_key = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
    mac = secoc.Mac(secoc.Key("aes-cmac", rfc_key))
    assert mac.tag(bytes.fromhex("6bc1bee22e409f96e93d7e117393172a")) == bytes.fromhex("070a16b46b")
    # RFC 4231 test case 2 for HMAC-SHA256 (truncated): key "Jefe"
    import hmac as std

    h = std.digest(b"Jefe", b"what do ya want for nothing?", "sha256")
    assert h.hex().startswith("5bdcc146bf60754e6a042426089575c7")


# -- whole runs ---------------------------------------------------------------------------------------


def test_the_key_is_ephemeral_private_and_never_written_anywhere(tmp_path, monkeypatch):
    made = {}
    original = secoc.new_key_file

    def spy(path, algorithm="aes-cmac"):
        out = original(path, algorithm)
        made.update(path=Path(out), mode=Path(out).stat().st_mode & 0o777, dir_mode=Path(out).parent.stat().st_mode
                    & 0o777, secret=bytes.fromhex(Path(out).read_text().strip()))
        return out

    monkeypatch.setattr(secoc, "new_key_file", spy)
    s = load_scenario(EXAMPLE1, ["bus.interface=udp_multicast", "timing.duration=1"])
    summary = run(s, tmp_path, plots=False)
    assert made["mode"] == 0o600 and made["dir_mode"] == 0o700
    assert not made["path"].exists() and not made["path"].parent.exists()  # gone with the run
    node_s = json.loads((tmp_path / "nodes" / "scenario.json").read_text())
    assert node_s["security"]["key_file"] == str(made["path"])  # the path went to the nodes, not the key
    assert json.loads((tmp_path / "scenario.json").read_text())["security"]["key_file"] == ""  # rerunnable
    assert summary["security"]["auth"] == "secoc" and summary["security"]["key"] == "ephemeral per run"
    secret = made["secret"]
    for f in tmp_path.rglob("*"):
        if f.is_file():
            data = f.read_bytes()
            assert secret not in data and secret.hex().encode() not in data, f
    assert summary["auth_verified"] > 0 and summary["auth_rejected"] == 0


def test_auth_none_is_said_in_the_summary(tmp_path):
    s = load_scenario(EXAMPLE1, ["bus.interface=udp_multicast", "timing.duration=0.5", "security.auth=none"])
    summary = run(s, tmp_path, plots=False)
    assert summary["security"] == {"auth": "none"} and summary["auth_verified"] == 0


@pytest.fixture(scope="module")
def attack_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("unattacked")
    run_case(out, "timing.duration=40")
    return (out / "ticks.csv").read_bytes()


N_ATTACK = 10_000


def attack(tmp_path, interface: str, channel: str, port: int, extra=(), n: int = N_ATTACK) -> tuple[dict, dict]:
    """A run with the rogue of tests/adversary.py (forge_replay, `n` frames of each kind) on the same bus, 40 s
    unless `extra` says otherwise; (summary, what it sent)."""
    sets = [f"bus.interface={interface}", f"bus.channel={channel}", "timing.duration=40", *extra]
    if interface == "udp_multicast":
        sets.append(f"bus.port={port}")
    with adversary.beside("forge_replay", EXAMPLE1, interface, channel, port, n) as rogue:
        summary = run(load_scenario(EXAMPLE1, sets), tmp_path, plots=False)
        return summary, adversary.finish(rogue)


def check_attack(summary: dict, sent: dict, ticks: bytes, reference: bytes, n: int = N_ATTACK,
                 ticks_run: int = 4000) -> None:
    assert sent["forged"] == n and sent["replayed"] == n, sent
    assert sent["replayed_authenticators"] > n // 10 and sent["replayed_frames"] > n // 10
    assert sent["replayed_to_plant"] > n // 10 and sent["replayed_to_controller"] > n // 10
    assert ticks == reference  # nothing the rogue sent moved the arm
    plant, ctrl = summary["plant"], summary["controller"]
    by = summary["auth_rejected_by_reason"]
    # every rogue frame is counted, once, by the node it was meant for: forged frames and replayed frames
    # were never covered by a valid authenticator; replayed authenticators fail freshness (FV seen already,
    # or beyond the window). Exactly so when the transport lost nothing; a genuine frame lost below the codec
    # (on a loaded host: recovered by lockstep, which the resends show) is counted too: its partner frame or
    # authenticator then waits in vain
    # A rogue frame byte-identical to a frame the node holds (a replayed command whose quantised torques and
    # counter happen to equal a later tick's) is counted as a repeat of it, not as a rejection: both count.
    excess = {"plant": plant["auth"]["rejected_total"] + plant["repeats_rx"] - sent["forged"]
              - sent["replayed_to_plant"],
              "controller": ctrl["auth"]["rejected_total"] + ctrl["repeats_rx"] - sent["replayed_to_controller"]}
    # (and a rogue frame the kernel itself dropped, its receive buffer full on a loaded host, never reached
    # the node: the kernel's count of them bounds what is missing)
    dropped = sum(node.get("kernel_dropped_rx") or 0 for node in (plant, ctrl))
    if summary["lockstep_resends"] == 0 and dropped == 0:
        # exactly, but for the genuine frames of a set still arriving as the node ended (the peer's last
        # heartbeat's frame and tag frame, its authenticator not yet there): held at the end, counted with the rest
        held = {name: node["auth"].get("held_at_end", 0) for name, node in (("plant", plant), ("controller", ctrl))}
        assert all(0 <= excess[name] <= held[name] for name in excess), (excess, held, by)
    # (classical CAN: a set whose frame was lost leaves its tag and its authenticator frame waiting: one count
    # more than its retransmitted frames, per resend)
    assert -dropped <= excess["plant"] + excess["controller"] <= summary["frames_retransmitted"] + \
        summary["lockstep_resends"], (excess, by, dropped)
    # (less the rogue frames byte-identical to a frame held: repeats, as above)
    assert by["unauthenticated"] + plant["repeats_rx"] + ctrl["repeats_rx"] >= sent["forged"] + sent["replayed_frames"]
    judged = by["replay"] + by["stale_freshness"]  # replayed authenticators fail freshness, or are repeats of one
    assert judged <= sent["replayed_authenticators"] <= judged + plant["repeats_rx"] + ctrl["repeats_rx"], by
    assert by["bad_mac"] == 0
    # the genuine frames were never rejected for what they said, and the attack was recorded
    assert summary["e2e_rejected"] == 0 and summary["frames_foreign"] == 2 * n
    assert summary["ticks"] == ticks_run and not summary["partial"]


def test_a_rogue_on_udp_multicast_never_gets_through_and_every_frame_is_counted(tmp_path, attack_reference):
    channel, port = fresh_multicast()
    summary, sent = attack(tmp_path, "udp_multicast", channel, port)
    check_attack(summary, sent, (tmp_path / "ticks.csv").read_bytes(), attack_reference)
    print("rogue sent", sent, "rejected", summary["auth_rejected_by_reason"], "wall", summary["run_wall_s"])


@pytest.mark.slow
def test_without_authentication_the_same_rogue_moves_the_arm(tmp_path, attack_reference):
    """The reason for all this: E2E alone takes the forged frames with valid CRC and counter."""
    channel, port = fresh_multicast()
    with contextlib.suppress(RunFailed):  # the replayed sensor sets and forged commands can wreck the lockstep
        attack(tmp_path, "udp_multicast", channel, port, ("security.auth=none",))
    ticks = (tmp_path / "ticks.csv").read_bytes()
    assert ticks != attack_reference[: len(ticks)] or len(ticks) < len(attack_reference)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["security"] == {"auth": "none"} and summary["auth_rejected"] == 0


# -- keys for nodes started by hand ----------------------------------------------------------------------


def _split(tmp_path, ctrl_key: str | None, plant_key: str | None, env=None, duration="0.5", startup="20",
           ctrl_python=("-m", "mtjsim")):
    """`mtjsim controller` and `mtjsim plant` as two processes over udp_multicast (the controller started as
    `python CTRL_PYTHON… controller …`); returns (the plant's CompletedProcess, the controller's status, stderr)."""
    channel, port = fresh_multicast()
    sets = ["--set", "bus.interface=udp_multicast", "--set", f"bus.channel={channel}", "--set", f"bus.port={port}",
            "--set", f"timing.duration={duration}", "--set", f"timing.startup_timeout={startup}"]

    def key_sets(k):
        return ["--set", f'security.key_file="{k}"'] if k else []

    e = user_env(**(env or {}))
    ctrl = subprocess.Popen([sys.executable, *ctrl_python, "controller", str(EXAMPLE1), *sets, *key_sets(ctrl_key),
                             "--node-out", str(tmp_path / "c")], env=e, stderr=subprocess.PIPE, text=True)
    plant = subprocess.run([sys.executable, "-m", "mtjsim", "plant", str(EXAMPLE1), *sets, *key_sets(plant_key),
                            "--node-out", str(tmp_path / "p")], env=e, capture_output=True, text=True, timeout=120)
    try:
        _, ctrl_err = ctrl.communicate(timeout=60)
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
    return plant, ctrl.returncode, ctrl_err


def test_a_wrong_key_on_one_node_fails_both_at_start_up_naming_the_mismatch(tmp_path):
    """Frames that fail authentication may be anyone's (tests/test_hostile_rx.py: a third party's forged
    authenticators at start-up), so a node names the mismatch when its start-up time is up, not before; it says
    so on stderr as soon as it sees it."""
    a = secoc.new_key_file(tmp_path / "a.key")
    b = secoc.new_key_file(tmp_path / "b.key")
    plant, ctrl_rc, ctrl_err = _split(tmp_path, str(a), str(b), startup="6")
    for rc, err in ((plant.returncode, plant.stderr), (ctrl_rc, ctrl_err)):
        assert rc == 1, err
        assert "key mismatch" in err and "do not share a key" in err, err
        assert "warning" in err and "waiting for the" in err, err
    ka, kb = secoc.read_key_file(a, "aes-cmac"), secoc.read_key_file(b, "aes-cmac")
    assert kb.key_id in plant.stderr and ka.key_id in ctrl_err  # each names its own key by id
    assert ka.secret.hex() not in plant.stderr + ctrl_err and kb.secret.hex() not in plant.stderr + ctrl_err
    figures = json.loads((tmp_path / "p" / "plant.json").read_text())
    assert figures["rows"] == 0  # nothing moved: the FMU never stepped
    assert figures["ending"].startswith("startup: key mismatch")


def test_nodes_by_hand_share_a_key_file_or_the_environment(tmp_path):
    k = secoc.new_key_file(tmp_path / "run.key")
    plant, ctrl_rc, ctrl_err = _split(tmp_path, str(k), str(k))
    assert plant.returncode == 0 and ctrl_rc == 0, plant.stderr + ctrl_err
    assert json.loads((tmp_path / "p" / "plant.json").read_text())["auth"]["verified"] > 0
    plant, ctrl_rc, ctrl_err = _split(tmp_path / "env", None, None, env={secoc.ENV_KEY_FILE: str(k)})
    assert plant.returncode == 0 and ctrl_rc == 0, plant.stderr + ctrl_err
    assert json.loads((tmp_path / "env" / "p" / "plant.json").read_text())["security"]["key"] == "environment"


def test_a_node_by_hand_without_a_usable_key_is_bad_input(tmp_path):
    r = mtjsim("plant", str(EXAMPLE1), "--set", "bus.interface=udp_multicast", timeout=60,
               env={secoc.ENV_KEY_FILE: ""})
    assert r.returncode == 2 and "security.key_file" in r.stderr and "mtjsim key" in r.stderr, r.stderr
    loose = tmp_path / "loose.key"
    loose.write_text("00" * 16)
    os.chmod(loose, 0o644)
    r = mtjsim("run", str(EXAMPLE1), "--set", f'security.key_file="{loose}"', timeout=60)
    assert r.returncode == 2 and "security.key_file" in r.stderr and "readable by others" in r.stderr, r.stderr
    r = mtjsim("key", str(loose))
    assert r.returncode == 2 and "never overwritten" in r.stderr
