"""A third node on the bus that sends what no genuine node would (issue 22: items 1, 3 and 4): malformed
datagrams and frames, frames on the nodes' own IDs at start-up, spoofed plant heartbeats, and (with
security.scope = "commands") spoofed sensor frames. Each attack class of tests/adversary.py runs beside a short
lockstep run over udp_multicast: the run completes with the unattacked ticks.csv (byte for byte the in-process
run's), no node dies, and the counters name what was refused; the sensor spoof, which scope "commands" cannot
refuse, marks the run as under attack (and fails it with --strict). The classes that apply on SocketCAN run over
vcan0 too (the VM stage): start-up frames, the heartbeat and sensor spoofs, and malformed frames (a test of its
own: the kernel's filters change what arrives); malformed datagrams are udp_multicast's alone. Then the layer on
its own (links on python-can's virtual bus, a udp socket)."""

from __future__ import annotations

import json
import random
import socket
import struct
import time
from collections import Counter
from pathlib import Path

import adversary
import can
import msgpack
import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, mtjsim, run

from bridge import rxguard, secoc
from bridge.bus import fresh_multicast
from bridge.dbc import NodeFault, NodeState
from bridge.link import Link
from bridge.node import NodeShell
from mtjsim.engine.plan import load_scenario

SECONDS = 2
DURATION = f"timing.duration={SECONDS}"
TICKS = 200


@pytest.fixture(scope="module")
def reference(unattacked_ticks) -> bytes:
    return unattacked_ticks(SECONDS)


def scenario_file(tmp_path: Path, *sets: str, interface: str = "udp_multicast") -> tuple[Path, str, int]:
    """The run's resolved scenario (udp_multicast on a group of its own, or vcan0 for `interface` "socketcan"; 2 s)
    as a file the rogue reads too, so that its codec is the run's (security.scope, bus.fd)."""
    channel, port, bus = adversary.bus_keys(interface)
    s = load_scenario(EXAMPLE1, [*bus, DURATION, "timing.startup_timeout=20", *sets])
    path = tmp_path / "attacked.json"
    path.write_text(json.dumps(s.to_dict(), indent=2))
    return path, channel, port


def attacked(tmp_path: Path, name: str, *sets: str, n: int = 10_000, interface: str = "udp_multicast",
             ) -> tuple[dict, dict, bytes]:
    """A run with the rogue `name` beside it: (summary, what the rogue sent, ticks.csv)."""
    path, channel, port = scenario_file(tmp_path, *sets, interface=interface)
    with adversary.beside(name, path, interface, channel, port, n) as rogue:
        summary = run(load_scenario(path), tmp_path / "run", plots=False)
        sent = adversary.finish(rogue)
    return summary, sent, (tmp_path / "run" / "ticks.csv").read_bytes()


def healthy(summary: dict) -> None:
    """The run completed and each node ended by its own decision: done."""
    assert summary["ticks"] == TICKS and not summary["partial"], summary.get("failure")
    assert summary["plant"]["ending"] == "done" and summary["controller"]["ending"] == "done"


def dropped(summary: dict) -> int:
    """Datagrams the kernel dropped for the nodes (their socket buffers full on a loaded host)."""
    return sum(summary[node].get("kernel_dropped_rx") or 0 for node in ("plant", "controller"))


LATE_BATCHES = 3  # the rogue acts on the newest tick it has seen, a few behind the run: its last batches come as
# (or after) the nodes end


def counted(summary: dict, reason: str, expected: int, batch: int) -> None:
    """`expected` refusals for `reason` over both nodes: exactly, but for datagrams the kernel dropped and the
    rogue's last batches (`batch` of them each) that came as the nodes ended."""
    got = summary["malformed_rx"][reason]
    lost = dropped(summary) + LATE_BATCHES * batch
    assert expected - lost <= got <= expected, (reason, got, expected, lost, summary["malformed_rx"])
    assert got > 0


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_malformed_datagrams_are_counted_and_skipped(tmp_path, reference, mode):
    """Before: the first 2-byte datagram made both nodes exit (python-can's CanOperationError). In realtime (whose
    ticks.csv is the wall clock's, not the in-process run's) the controller polls at each deadline: a skipped
    datagram must not hide the frames queued behind it. (udp_multicast only: on SocketCAN there are no datagrams,
    the kernel hands a node whole CAN frames, and what a frame can get wrong is the malformed frames' test.)"""
    summary, sent, ticks = attacked(tmp_path, "malformed_datagrams", f"timing.mode={mode}", n=500)
    healthy(summary)
    assert mode == "realtime" or ticks == reference
    assert sent["garbage"] > 0 and sent["not_a_message"] > 0 and sent["bad_field"] > 0, sent
    # every datagram reaches both nodes (each is a member of the group): each counts it once
    batch = Counter(kind for kind, _ in adversary._datagrams(None))
    counted(summary, "undecodable", 2 * (sent["garbage"] + sent["not_a_message"]),
            2 * (batch["garbage"] + batch["not_a_message"]))
    counted(summary, "bad_field", 2 * sent["bad_field"], 2 * batch["bad_field"])
    assert summary["under_attack"] is False  # nothing the rogue sent was taken


def test_malformed_frames_are_counted_by_reason_and_skipped(tmp_path, reference):
    summary, sent, ticks = attacked(tmp_path, "malformed_frames", n=500)
    healthy(summary)
    assert ticks == reference
    by = summary["malformed_rx"]
    # extended IDs equal to ours, remote and error frames, FD frames on the classical bus: refused by both nodes
    # (one receives the ID, the other sends on it); a wrong length by the node that receives the ID, while the
    # one that sends on it counts a foreign frame on its own ID
    for kind, reason in (("extended_id", "extended_id"), ("remote_frame", "remote_frame"),
                         ("error_frame", "error_frame"), ("fd_frame", "fd_on_classical")):
        counted(summary, reason, 2 * sent[kind], 2)
    counted(summary, "length", sent["bad_length"], 1)
    counted(summary, "authenticator_length", sent["short_authenticator"], 1)
    foreign = sum(summary["foreign_frames"].values())
    assert sent["bad_length"] + sent["short_authenticator"] - dropped(summary) - 2 * LATE_BATCHES <= foreign, \
        (foreign, sent)
    assert summary["auth_rejected_by_reason"]["bad_mac"] == 0  # each refused before authentication
    assert summary["e2e_rejected"] == 0 and summary["under_attack"] is False, by


@pytest.mark.parametrize("interface", ["udp_multicast", pytest.param("socketcan", marks=pytest.mark.vcan)])
def test_frames_on_the_nodes_own_ids_at_start_up_never_stop_them(tmp_path, reference, interface, request):
    """Before: one frame on a node's own ID during the handshake (no CRC, no MAC needed) stopped both nodes with
    "another plant/controller is on this bus", and forged authenticators could stop them as a key mismatch. Over
    vcan0 too (the VM stage), where the kernel's own-ID filters are the nodes'."""
    if interface == "socketcan":
        request.getfixturevalue("vcan0")
    summary, sent, ticks = attacked(tmp_path, "startup_frames", n=2000, interface=interface)
    healthy(summary)
    assert ticks == reference
    assert sent["before_first_sync"] > 0, sent  # the rogue was on the bus before the run's first tick
    foreign = {node: summary[node]["foreign_frames"] for node in ("plant", "controller")}
    assert 0 < sum(foreign["plant"].values()) <= sent["to_plant_ids"], foreign
    assert 0 < sum(foreign["controller"].values()) <= sent["to_controller_ids"], foreign
    assert "0x700" in foreign["plant"] and "0x701" in foreign["controller"]
    assert summary["foreign_frames"]["0x700"] == foreign["plant"]["0x700"]
    assert summary["auth_rejected"] > 0 and summary["under_attack"] is False


@pytest.mark.parametrize("interface", ["udp_multicast", pytest.param("socketcan", marks=pytest.mark.vcan)])
def test_spoofed_plant_heartbeats_under_scope_commands_neither_end_the_run_nor_crash_the_controller(
        tmp_path, reference, interface, request):
    """Before: a forged PLANT_STATUS "DONE" ended the run; a State of 9 crashed the controller. Over vcan0 too (the
    VM stage: the plant's status ID passes the nodes' kernel filters, the controller's and the plant's own)."""
    if interface == "socketcan":
        request.getfixturevalue("vcan0")
    summary, sent, ticks = attacked(tmp_path, "status_spoof", "security.scope=commands", n=2000, interface=interface)
    healthy(summary)
    assert ticks == reference
    assert sent["done"] > 0 and sent["bad_enum"] > 0, sent
    ctrl = summary["controller"]
    assert ctrl["malformed_rx"]["bad_enum"] > 0, ctrl["malformed_rx"]
    # the spoofed heartbeats on the plant's status ID beside the genuine ones: a second sender there
    assert summary["under_attack"] is True and summary["sender_conflicts"].get("0x700", 0) > 0


@pytest.mark.parametrize("interface", ["udp_multicast", pytest.param("socketcan", marks=pytest.mark.vcan)])
def test_spoofed_sensor_frames_under_scope_commands_mark_the_run_under_attack(tmp_path, interface, request):
    """scope = "commands" leaves the plant's frames unauthenticated, so forged sensor frames can steer the arm;
    what it can do is notice a second sender on the plant's IDs. Before: the arm was steered with exit 0 and
    nothing flagged. Over udp_multicast through the CLI with --strict (exit 1); over vcan0 (the VM stage) the run
    in this process, its summary checked alike: the exit status is the CLI's, not the transport's, and under the
    VM's emulation the CLI's start costs more than the run."""
    if interface == "socketcan":
        request.getfixturevalue("vcan0")
    path, channel, port = scenario_file(tmp_path, "security.scope=commands", interface=interface)
    with adversary.beside("sensor_spoof", path, interface, channel, port, 10_000):
        if interface == "udp_multicast":
            r = mtjsim("run", str(path), "--out", str(tmp_path / "run"), "--no-plots", "--strict", timeout=300)
            assert r.returncode == 1, r.stderr
            assert "under attack" in r.stderr
            summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        else:
            summary = run(load_scenario(path), tmp_path / "run", plots=False)
    healthy(summary)
    assert summary["under_attack"] is True and summary["degraded"] is True
    sensor_ids = {f"{0x100 + k:#x}" for k in range(1, 8)}
    conflicts = summary["sender_conflicts"]
    assert sum(n for ident, n in conflicts.items() if ident in sensor_ids) > 0, conflicts
    assert any("under attack" in reason for reason in summary["degraded_reasons"])


# -- the layer on its own: links on python-can's virtual bus (a transport of its own: what an in-process sender
# puts on it arrives as it is) -------------------------------------------------------------------------------


def _links(roles=("ctrl", "plant"), fd=False, scope="all", auth=True, keys=None):
    """Links of these roles on one virtual bus (the same key by default), and the channel."""
    from test_security import key, make_codec

    codec = make_codec(fd, scope)
    channel = f"hostile-{random.getrandbits(40)}"
    links = []
    for i, role in enumerate(roles):
        accept = codec.ctrl_ids if role == "plant" else codec.plant_ids
        sec = secoc.make_security((keys or {}).get(i, key()), "test", codec.auth, codec.protection, accept) \
            if auth else None
        links.append(Link(can.Bus(interface="virtual", channel=channel, receive_own_messages=False), codec, accept,
                          security=sec))
    return codec, links, channel


def _drain(link: Link) -> list:
    out = []
    while (f := link.receive(0.05)) is not None:
        out.append(f)
    return out


def _rogue(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


@pytest.mark.parametrize("fd", [False, True])
def test_on_the_virtual_bus_nothing_a_sender_puts_there_raises_and_each_is_counted(fd):
    codec, (ctrl, plant), channel = _links(fd=fd)
    rogue = _rogue(channel)
    try:
        cmd = codec.commands(0, np.array([1.0, 2.0]))[0]
        bad = []
        for field, value in (("arbitration_id", float(cmd.arbitration_id)), ("data", bytearray(100))):
            m = can.Message(arbitration_id=cmd.arbitration_id, data=bytes(cmd.data), is_extended_id=False, is_fd=fd)
            setattr(m, field, value)  # past python-can's checks: the virtual bus carries it as it is
            bad.append(m)
        bad += [can.Message(arbitration_id=cmd.arbitration_id, data=bytes(cmd.data), is_extended_id=True, is_fd=fd),
                can.Message(arbitration_id=cmd.arbitration_id, is_remote_frame=True, is_extended_id=False, dlc=8),
                can.Message(arbitration_id=0x20000080, is_error_frame=True),
                can.Message(arbitration_id=cmd.arbitration_id, data=bytes(cmd.data)[:8], is_extended_id=False,
                            is_fd=not fd),
                can.Message(arbitration_id=cmd.arbitration_id, data=bytes(3), is_extended_id=False, is_fd=fd)]
        if not fd:
            bad.append(can.Message(arbitration_id=secoc.ID_AUTH_CTRL, data=bytes(5), is_extended_id=False))
        for m in bad:
            rogue.send(m)
        assert _drain(plant) == []
        by = plant.figures()["malformed_rx"]
        assert by["bad_field"] == 2, by
        assert by["extended_id"] == 1 and by["remote_frame"] == 1 and by["error_frame"] == 1, by
        assert by["classical_on_fd" if fd else "fd_on_classical"] == 1 and by["length"] == 1, by
        assert by["authenticator_length"] == (0 if fd else 1), by
        ctrl.send(codec.commands(0, np.array([1.0, 2.0])))  # the genuine set, after all that
        assert codec.command_values(_drain(plant)) == pytest.approx([1.0, 2.0], abs=1e-3)
        assert plant.figures()["auth"]["rejected_total"] == 0 and plant.figures()["e2e"]["rejected_total"] == 0
    finally:
        for bus in (ctrl.bus, plant.bus, rogue):
            bus.shutdown()


def test_a_udp_datagram_that_is_no_message_is_counted_by_the_receive_and_the_next_one_arrives():
    from bridge import bus as busmod

    channel, port = fresh_multicast()
    config = busmod.BusConfig(interface="udp_multicast", channel=channel, port=port)
    rx = busmod.open_bus(config)
    tx = busmod.open_bus(config)
    sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, struct.pack("@I", 1))
    try:
        counts = rxguard.new_counts()
        for data in (b"\x01\x02", msgpack.packb({"dlc": 99}), msgpack.packb([1])):
            sock.sendto(data, (channel, port))
        tx.send(can.Message(arbitration_id=0x80, data=bytes(8), is_extended_id=False))
        assert rxguard.receive(rx, 5.0, counts, time.perf_counter) is not None  # all queued by now (in order)
        for data in (b"\x01\x02", msgpack.packb({"dlc": 99}), msgpack.packb([1])):
            sock.sendto(data, (channel, port))
        tx.send(can.Message(arbitration_id=0x81, data=bytes(8), is_extended_id=False))
        deadline = time.monotonic() + 30.0  # polls (each skips what is bad and queued) until the frame is there
        while (got := rxguard.receive(rx, 0.0, counts, time.perf_counter)) is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert got is not None and got.arbitration_id == 0x81  # the frame behind the bad ones
        assert counts["undecodable"] == 4 and counts["bad_field"] == 2, counts
        with pytest.raises(can.CanOperationError):  # not the datagram's content: raised as before
            rxguard.receive(_Broken(), 0.0, counts, time.perf_counter)
    finally:
        sock.close()
        rx.shutdown()
        tx.shutdown()


class _Broken:
    def recv(self, timeout=None):
        raise can.CanOperationError("Failed to wait for IP/UDP socket: [Errno 9] Bad file descriptor")


def test_a_twin_is_told_only_from_a_heartbeat_that_verifies_under_our_key_and_that_we_never_sent():
    from test_security import key

    codec, (a, b, other_key), channel = _links(("ctrl", "ctrl", "ctrl"), keys={2: key(b"Z" * 16)})
    rogue = _rogue(channel)
    try:
        for link in (a, b, other_key):
            link.watch_twins = True
        beat = codec.status("ctrl", NodeState.READY, NodeFault.NONE, 0, 0)
        a.send([beat], inject=False)  # a's heartbeat: b's first; b has sent nothing yet
        mine = list(a.last_sent)
        _drain(b)
        assert b.twin_seen  # verified under b's key, bytes b never sent
        # a sees nothing of itself: a forged heartbeat (no MAC), a forged authenticator, its own frames replayed,
        # another key's heartbeat: foreign frames, counted, never a twin
        rogue.send(codec.status("ctrl", NodeState.READY, NodeFault.NONE, 0, 5))
        rogue.send(can.Message(arbitration_id=secoc.ID_AUTH_CTRL_STATUS, data=bytes([0x15]) + bytes(7),
                               is_extended_id=False))
        for m in mine:
            rogue.send(m)
        other_key.send([codec.status("ctrl", NodeState.READY, NodeFault.NONE, 0, 1)], inject=False)
        _drain(a)
        assert not a.twin_seen
        # (on 0x6FF, the heartbeat's tag frame: a's own replayed and the other key's; the forged ones had none)
        assert a.figures()["foreign_frames"] == {"0x701": 3, "0x703": 3, "0x6ff": 2}, a.figures()["foreign_frames"]
    finally:
        for bus in (a.bus, b.bus, other_key.bus, rogue):
            bus.shutdown()


def test_without_authentication_frames_on_our_ids_are_only_counted():
    codec, (a, b), _ = _links(("ctrl", "ctrl"), auth=False)
    try:
        a.watch_twins = b.watch_twins = True
        a.send([codec.status("ctrl", NodeState.READY, NodeFault.NONE, 0, 0)], inject=False)
        _drain(b)
        assert not b.twin_seen and b.figures()["foreign_frames"] == {"0x701": 1}
    finally:
        a.bus.shutdown()
        b.bus.shutdown()


def test_a_second_sender_on_an_unauthenticated_stream_is_told_and_a_retransmitting_genuine_one_never():
    codec, (ctrl, plant), channel = _links(scope="commands")
    rogue = _rogue(channel)
    try:
        q, qd = np.array([0.1, 0.2]), np.array([0.0, 0.0])
        for n in range(40):  # the genuine plant, every frame twice (a lockstep retransmission): no alarm
            frames = [codec.sync(n), *codec.sensors(n, q + n * 1e-3, qd)]
            plant.send(frames)
            plant.send(plant.last_sent, inject=False, retransmission=True)
            _drain(ctrl)
        assert ctrl.figures()["sender_conflicts"] == {}
        plant.send([codec.sync(40), *codec.sensors(40, q, qd)])
        rogue.send(codec.sensors(40, q + 0.5, qd)[0])  # the same ID and counter, other readings: a second sender
        _drain(ctrl)
        assert ctrl.figures()["sender_conflicts"] == {f"{codec.sensor_msgs[0].frame_id:#x}": 1}
    finally:
        for bus in (ctrl.bus, plant.bus, rogue):
            bus.shutdown()


class _Shell(NodeShell):
    role, peer_name = "ctrl", "plant"

    def handle(self, frame):
        pass

    def main(self):
        return "done"


@pytest.mark.parametrize("scope", ["all", "commands"])
def test_an_unauthenticated_end_is_believed_only_once_the_peer_is_silent(scope, monkeypatch):
    from bridge import node as nodemod
    from bridge.nodelog import ColumnLog

    monkeypatch.setattr(nodemod, "CLAIM_SILENCE_S", 60.0)  # (no machine stalls that long: no wall-clock race)
    codec, (ctrl, plant), _ = _links(scope=scope)
    try:
        shell = _Shell(codec, ctrl, ColumnLog(1, {"x": 0}), None, "controller")
        assert shell.peer_trusted == (scope == "all")
        plant.send([codec.status("plant", NodeState.FAULT, NodeFault.PLANT_ERROR, 5, 0)], inject=False)
        shell.drain(0.05)
        assert shell.peer_state == NodeState.FAULT
        if scope == "all":
            assert shell.peer_over()  # authenticated: the plant's own word
            return
        assert not shell.peer_over()
        plant.send([codec.sync(6)])  # the plant goes on: anyone could have said FAULT
        shell.drain(0.05)
        assert not shell.peer_over()
        assert ctrl.last_rx_time > shell._claim_at  # the silence is counted again, from the plant's last frame
        monkeypatch.setattr(nodemod, "CLAIM_SILENCE_S", 0.0)
        assert shell.peer_over()  # silent since for the time it takes: it has ended
    finally:
        ctrl.bus.shutdown()
        plant.bus.shutdown()


class _EndsThenSignalled(_Shell):
    """Ends on its own; the runner's SIGTERM (its handler called here, as the signal would) lands as it writes."""

    def figures(self):
        from bridge.link import STOP_SIGNAL

        STOP_SIGNAL(15, None)  # while the node is ending: ignored
        return super().figures()


def test_a_stop_signal_while_a_node_is_ending_cannot_cut_its_figures_short(tmp_path):
    from bridge.link import STOP_SIGNAL, NodeStop
    from bridge.nodelog import ColumnLog, read_figures

    STOP_SIGNAL.arm()
    with pytest.raises(NodeStop):  # while it runs: the signal stops it, once
        STOP_SIGNAL(15, None)
    STOP_SIGNAL(15, None)  # a second signal: ignored
    STOP_SIGNAL.arm()
    codec, (ctrl, plant), _ = _links()
    try:
        shell = _EndsThenSignalled(codec, ctrl, ColumnLog(1, {"x": 0}), tmp_path, "controller")
        try:
            ending = shell.run()[0]
        except NodeStop:
            pytest.fail("the stop signal cut the node's ending short")
        assert ending == "done"
    finally:
        ctrl.bus.shutdown()
        plant.bus.shutdown()
    assert read_figures(tmp_path / "controller.json")["ending"] == "done"
    assert not list(tmp_path.glob("*.part"))
    (tmp_path / "plant.json").write_text("")  # a file cut short (a node killed as it wrote): no figures, no error
    assert read_figures(tmp_path / "plant.json") is None


# -- on SocketCAN (the VM stage; skipped where there is no vcan0) ------------------------------------------------


@pytest.mark.vcan
def test_malformed_frames_on_vcan0_are_counted_and_skipped(tmp_path, vcan0, reference):
    """The class that differs on SocketCAN: the kernel's filters (a node takes the standard frames of our IDs)
    never deliver an extended frame or an error frame to a node (nothing to count: at most what was sent), but a
    remote frame and a wrong length on one of our IDs arrive, and are counted. One short run (2 s)."""
    summary, sent, ticks = attacked(tmp_path, "malformed_frames", n=200, interface="socketcan")
    healthy(summary)
    assert ticks == reference
    by = summary["malformed_rx"]
    assert 0 < by["remote_frame"] <= 2 * sent["remote_frame"], (by, sent)
    assert 0 < by["length"] <= sent["bad_length"] and 0 < by["authenticator_length"] <= sent["short_authenticator"]
    assert by["extended_id"] <= 2 * sent["extended_id"] and by["error_frame"] <= 2 * sent["error_frame"]
    assert summary["e2e_rejected"] == 0 and summary["under_attack"] is False


def test_a_data_field_that_is_a_size_is_refused_before_python_can_allocates_it():
    """15 bytes of msgpack, {"data": 2**32}: python-can makes bytearray(2**32) of it (4 GiB of zeros) before any
    check; the nodes' udp_multicast buses unpack with rxguard.unpack_guarded, which refuses it as a bad field
    first, and unpacks a well-formed datagram as python-can does."""
    from can.interfaces.udp_multicast import bus as udp
    from can.interfaces.udp_multicast.utils import pack_message, unpack_message

    from bridge.bus import BusConfig, open_bus

    assert len(msgpack.packb({"data": 2**32})) == 15
    datagram = msgpack.packb({"arbitration_id": 0x201, "data": 2**32})
    with pytest.raises(rxguard.BadField):
        rxguard.unpack_guarded(datagram, replace={"timestamp": 1.0}, check=True)
    msg = can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False, timestamp=2.0)
    assert rxguard.unpack_guarded(pack_message(msg), check=True).equals(unpack_message(pack_message(msg), check=True))
    channel, port = fresh_multicast()
    bus = open_bus(BusConfig("udp_multicast", channel, port))
    try:
        assert udp.unpack_message is rxguard.unpack_guarded  # what the node's bus unpacks with
    finally:
        bus.shutdown()
    exc = can.CanOperationError(rxguard.UNPACK_FAILED)
    exc.__cause__ = rxguard.BadField("data")
    assert rxguard._unpack_reason(exc) == "bad_field"
