"""A third node that floods the bus at the full rate the transport carries (tests/adversary.py ``flood``): frames on
IDs outside the DBC and on the run's own IDs. Over udp_multicast, and over SocketCAN vcan0 (the VM stage), the
lockstep run completes with the unattacked ``ticks.csv``, and what a flood could grow stays bounded
(docs/security.md, "Floods"): the nodes' and the runner's peak memory and the output folder; the log holds every
frame on the bus, or the summary says what it left out (``log_complete`` false, ``frames_not_logged`` by kind)."""

from __future__ import annotations

import json
from pathlib import Path

import adversary
import can
import pytest
from inproc_helpers import EXAMPLE1, mtjsim, require_interface, run

from bridge import framelog
from bridge.bus import fresh_multicast
from bridge.framelog import RECORD_BYTES
from mtjsim.engine import plan as assembly
from mtjsim.engine.plan import load_scenario

DURATION = "10"  # s of Example 1: 1000 ticks
CAP = 1000  # bus.foreign_log_max for the flooded run: a small cap, exceeded within the first tenth of a second
FLOOD_FRAMES = 100_000  # some 2-3 s at the rate one Python process sends on udp_multicast
TRICKLE_FRAMES = 400
# over vcan0, in the VM stage (software emulation: a process start costs tens of seconds, a tick tens of ms): a
# 2 s run (the other VM tests' reference) and a flood that lasts some seconds there; the CLI's limit, and the
# rogue's, far inside the VM's 600 s per test (two CLI runs: the trickle the flood is compared with, the flood)
VCAN_DURATION = "2"
VCAN_FLOOD_FRAMES = 8_000  # (the rogue sent some 750 a second there: 30 000 took 40 s)
TIMEOUT_S = {"udp_multicast": 300, "socketcan": 180}
ROGUE_END_S = {"udp_multicast": 120, "socketcan": 60}  # after the run: the rogue sees it end within RUN_OVER_S
# the documented bounds (docs/security.md, "Floods")
LOG_BYTES_PER_FRAME = 64  # a classical frame in bus.blf, at most (the writer's CAN_MESSAGE object; compressed)
NODE_RSS_FLOOD_KB = 8 * 1024  # a flood adds at most this to a node's peak memory
RUNNER_RSS_FLOOD_KB = 16 * 1024  # and this, plus RUNNER_BYTES_PER_FOREIGN per third-party frame logged, to the runner's
RUNNER_BYTES_PER_FOREIGN = 512


def folder_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def attacked(out: Path, attack: str, n: int, *sets: str, interface: str = "udp_multicast") -> tuple[dict, dict]:
    """`mtjsim run` (the installed CLI: a process of its own, whose peak memory the summary gives) of Example 1 over
    udp_multicast (a group of its own) or vcan0 (`interface` "socketcan") with the rogue `attack` on the same bus;
    (summary, what the rogue sent)."""
    channel, port, bus = adversary.bus_keys(interface)
    duration = DURATION if interface == "udp_multicast" else VCAN_DURATION
    with adversary.beside(attack, EXAMPLE1, interface, channel, port, n) as rogue:
        r = mtjsim("run", str(EXAMPLE1), "--out", str(out), "--no-plots",
                   *[a for s in (*bus, f"timing.duration={duration}", *sets) for a in ("--set", s)],
                   timeout=TIMEOUT_S[interface])
        sent = adversary.finish(rogue, ROGUE_END_S[interface])
    assert r.returncode == 0, r.stderr
    return json.loads((out / "summary.json").read_text()), sent


@pytest.fixture(scope="module")
def reference(unattacked_ticks) -> bytes:
    return unattacked_ticks(float(DURATION))


@pytest.fixture(scope="module")
def trickled(tmp_path_factory, reference) -> tuple[Path, dict, dict]:
    out = tmp_path_factory.mktemp("trickle") / "run"
    summary, sent = attacked(out, "trickle", TRICKLE_FRAMES)
    return out, summary, sent


@pytest.fixture(scope="module")
def trickled_vcan(tmp_path_factory) -> tuple[Path, dict, dict]:
    """The trickle over vcan0: the flood's run there is compared with it (the same CLI run, but for the flood)."""
    require_interface("vcan0")
    out = tmp_path_factory.mktemp("trickle-vcan") / "run"
    summary, sent = attacked(out, "trickle", TRICKLE_FRAMES, interface="socketcan")
    return out, summary, sent


def test_a_third_party_s_frames_are_all_in_the_log_whatever_their_id(trickled, reference):
    """A few hundred frames of a third party (on IDs outside the DBC, extended and remote frames, and frames on
    the run's IDs that never verify), read by the nodes without loss: every one is in bus.blf and the log is
    complete; the run is the unattacked one. (udp_multicast only: on SocketCAN the nodes' kernel filters take
    the standard frames of the run's IDs alone, so a third party's frames on other IDs, extended or remote ones
    never reach a node nor the log, and what reaches them there is the flood's business below.)"""
    out, summary, sent = trickled
    assert (out / "ticks.csv").read_bytes() == reference
    assert sent["flood"] == TRICKLE_FRAMES and sent["outside_dbc"] > 100 and sent["on_run_ids"] > 100, sent
    logged = list(can.BLFReader(str(out / "bus.blf")))
    s = load_scenario(EXAMPLE1)
    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    run_ids = codec.plant_ids | codec.ctrl_ids
    outside = [m for m in logged if m.is_extended_id or m.is_remote_frame or m.arbitration_id not in run_ids]
    assert len(outside) == sent["outside_dbc"]  # frames bus.blf never had before (issue 22, item 5)
    assert any(m.is_extended_id for m in outside) and any(m.is_remote_frame for m in outside)
    assert summary["frames_foreign"] == TRICKLE_FRAMES
    assert len(logged) == summary["frames_logged"] == summary["frames_tx"] + TRICKLE_FRAMES
    assert summary["frames_not_logged"] == {"outside_dbc": 0, "unverified": 0, "dropped_by_kernel": 0}
    assert summary["log_complete"] and not summary["degraded"], summary.get("log_incomplete_reason")


@pytest.mark.parametrize("interface", ["udp_multicast", pytest.param("socketcan", marks=pytest.mark.vcan)])
def test_a_flood_at_full_rate_leaves_the_run_unchanged_and_memory_and_folder_bounded(tmp_path, interface, request,
                                                                                     unattacked_ticks):
    """Over udp_multicast (10 s, 10^5 frames) and over vcan0 in the VM stage (2 s, VCAN_FLOOD_FRAMES). What differs
    on SocketCAN: the kernel's vcan has no bit rate, the flood goes as fast as the one rogue process sends, which
    under the VM's software emulation is a fraction of the host's (so the rate asserted there is lower); the
    nodes' kernel filters take the standard frames of the run's IDs alone, so the flood's half outside the DBC
    never reaches a node (none of it to log nor to count): every frame of the flood on the run's IDs is logged or
    counted there (a frame the kernel dropped at a node's full receive buffer: ``dropped_by_kernel``, the socket's
    drop count), and the frames on the run's IDs filled the plant's cap."""
    udp = interface == "udp_multicast"
    base_out, base, _ = request.getfixturevalue("trickled" if udp else "trickled_vcan")
    reference = unattacked_ticks(float(DURATION if udp else VCAN_DURATION))
    out = tmp_path / "run"
    summary, sent = attacked(out, "flood", FLOOD_FRAMES if udp else VCAN_FLOOD_FRAMES, f"bus.foreign_log_max={CAP}",
                             interface=interface)
    print("flood sent", sent, "not logged", summary["frames_not_logged"], "wall", summary["run_wall_s"])
    if udp:
        assert sent["flood"] > 50_000 and sent["rate_per_s"] > 10_000, sent
    else:  # emulated: a rate many times the run's own frames' (the trickled run's, frames a second of its wall time)
        genuine_rate = base["frames_tx"] / base["run_wall_s"]
        print("the trickled run's own frames a second", round(genuine_rate))
        assert sent["flood"] > VCAN_FLOOD_FRAMES // 2 and sent["rate_per_s"] > 3 * genuine_rate, (sent, genuine_rate)
    # the run is the unattacked one, slower (the nodes' sockets overflow: lockstep resends what they lost)
    assert (out / "ticks.csv").read_bytes() == reference
    assert not summary["partial"] and summary["ticks"] == base["ticks"] == 100 * int(DURATION if udp else VCAN_DURATION)
    # every frame of the flood is in the log, or counted as left out: beyond the cap, or dropped by the kernel
    # (a node's receive buffer full) before the node could read it
    plant, ctrl = summary["plant"], summary["controller"]
    left = summary["frames_not_logged"]
    assert plant["frame_records"]["foreign_logged"] == CAP and ctrl["frame_records"]["foreign_logged"] <= CAP
    assert summary["frames_foreign"] <= 2 * CAP
    if udp:
        assert summary["frames_foreign"] + left["outside_dbc"] + left["unverified"] + left["dropped_by_kernel"] >= \
            sent["flood"]
        assert left["outside_dbc"] > 0
    else:  # the kernel's filters: nothing outside the DBC reached a node; what the plant read beyond its cap
        assert left["outside_dbc"] == 0, left
        assert summary["frames_foreign"] + left["unverified"] + left["dropped_by_kernel"] >= sent["on_run_ids"], \
            (left, sent)
        assert all(isinstance(summary[node]["kernel_dropped_rx"], int) for node in ("plant", "controller"))
        malformed = {reason: k for reason, k in plant["malformed_rx"].items() if k}
        assert set(malformed) == {"authenticator_length"}, malformed  # the short authenticators, on our IDs
        assert plant["frame_records"]["not_logged"]["unverified"] > 0, plant["frame_records"]
        assert CAP < summary["frames_foreign"] + left["unverified"] <= 2 * sent["on_run_ids"] + summary["frames_tx"]
    assert summary["frames_not_logged_total"] == sum(left.values())
    assert not summary["log_complete"] and summary["log_incomplete_reason"].startswith("not logged: ")
    assert "bus.foreign_log_max = 1000" in summary["log_incomplete_reason"] and summary["degraded"]
    # bounded: the output folder grows by the capped third-party records (each in its node's record and in
    # bus.blf) and by the genuine frames the flood made the nodes send again, no more
    extra_genuine = (summary["frames_logged"] - summary["frames_foreign"]) - (base["frames_logged"] -
                                                                            base["frames_foreign"])
    bound = (2 * CAP + max(extra_genuine, 0) * 2) * (RECORD_BYTES + LOG_BYTES_PER_FRAME) + 64 * 1024
    assert folder_bytes(out) <= folder_bytes(base_out) + bound, (folder_bytes(out), folder_bytes(base_out), bound)
    # and memory: the nodes' and the runner's peak RSS
    print("peak RSS kB (trickle -> flood): plant", base["plant"]["max_rss_kb"], summary["plant"]["max_rss_kb"],
          "controller", base["controller"]["max_rss_kb"], summary["controller"]["max_rss_kb"], "runner",
          base["runner_max_rss_kb"], summary["runner_max_rss_kb"], "; folder bytes", folder_bytes(base_out),
          folder_bytes(out), "bound", folder_bytes(base_out) + bound)
    for node in ("plant", "controller"):
        assert summary[node]["max_rss_kb"] <= base[node]["max_rss_kb"] + NODE_RSS_FLOOD_KB, node
    assert summary["runner_max_rss_kb"] <= base["runner_max_rss_kb"] + RUNNER_RSS_FLOOD_KB + \
        2 * CAP * RUNNER_BYTES_PER_FOREIGN // 1024


def test_a_node_records_what_verified_beyond_any_cap_and_a_third_party_s_frames_up_to_it(tmp_path, monkeypatch):
    """bridge/framelog.FrameRecords on its own: a received frame is the peer's once vouched for; one never vouched
    for, or on no ID of the run, is a third party's, recorded up to the cap and then counted by kind."""
    monkeypatch.setattr(framelog, "PENDING_MAX", 4)
    records = framelog.FrameRecords(tmp_path / "plant.bin", run_ids={0x101, 0x201}, others=True, foreign_max=3)
    genuine = [can.Message(arbitration_id=0x201, data=bytes([k]) * 8, is_extended_id=False) for k in range(6)]
    for k, m in enumerate(genuine):
        records.received(m, 1.0 + k)
        records.vouch(0x201, bytes(m.data))  # verified: the peer's
    for k in range(5):  # never verified: the first falls out of the pending window (4) at the fifth
        records.received(can.Message(arbitration_id=0x201, data=bytes([0xF0 + k]) * 8, is_extended_id=False), 10.0 + k)
    assert records.figures()["pending"] == 4 and records.foreign_logged == 1
    records.skipped(can.Message(arbitration_id=0x101, data=b"own", is_extended_id=False))  # a loopback: not a record
    records.skipped(can.Message(arbitration_id=0x555, data=b"x", is_extended_id=False), 20.0)  # outside the DBC
    records.skipped(can.Message(arbitration_id=0x101, data=b"e", is_extended_id=True), 21.0)  # extended: not ours
    records.skipped(can.Message(arbitration_id=0x556, is_remote_frame=True, dlc=3, is_extended_id=False), 22.0)
    records.close()  # the 4 still pending never verified
    assert records.foreign_logged == 3 and records.figures()["not_logged"] == {"outside_dbc": 1, "unverified": 4}
    got = framelog.read_records(tmp_path / "plant.bin")
    assert [r.data for r in got if r.arbitration_id == 0x201][:6] == [bytes(m.data) for m in genuine]
    assert [(r.arbitration_id, r.is_extended_id) for r in got if r.timestamp >= 20] == [(0x555, False), (0x101, True)]
    # the controller does not record what is on no ID of the run (the plant does: both see it)
    other = framelog.FrameRecords(tmp_path / "controller.bin", run_ids={0x101, 0x201}, others=False)
    other.skipped(can.Message(arbitration_id=0x555, data=b"x", is_extended_id=False), 20.0)
    other.close()
    assert framelog.read_records(tmp_path / "controller.bin") == []
    # in the merge an extended frame is not the standard one of the same number and bytes
    sent = framelog.Record(1.0, 0x101, True, False, False, b"e")
    merged = framelog.merge({"plant": [sent], "controller": [r for r in got if r.is_extended_id]})
    assert merged.foreign == 1 and len(merged.frames) == 2


def test_an_unattacked_run_logs_no_frame_as_a_third_partys_whatever_the_cap(tmp_path, reference):
    """Every frame of a verified set is vouched for, its tag and authenticator frames included: with a cap smaller
    than the run's ticks, nothing is left out and nothing is logged as a third party's (the tag frames once
    filled the cap, at a frame a tick). (A lockstep resend of a frame accepted already is not vouched for: it is
    byte for byte what a third party's replay of it would be; an unattacked run over udp_multicast has none.)"""
    channel, port = fresh_multicast()
    s = load_scenario(EXAMPLE1, ["bus.interface=udp_multicast", f"bus.channel={channel}", f"bus.port={port}",
                                 f"timing.duration={DURATION}", "bus.foreign_log_max=5"])
    summary = run(s, tmp_path, plots=False)
    assert (tmp_path / "ticks.csv").read_bytes() == reference
    for node in ("plant", "controller"):
        assert summary[node]["frame_records"]["foreign_logged"] == 0, summary[node]["frame_records"]
    assert summary["log_complete"] and summary["frames_logged"] == summary["frames_tx"]


class _Endless:
    """A bus with a frame always queued: one on an ID outside the run's, as a flood faster than any reader."""

    def __init__(self):
        self.read = 0

    def recv(self, timeout=None):
        self.read += 1
        assert self.read < 100_000, "the receive never gave the node its time back"
        return can.Message(arbitration_id=0x7A0, data=bytes(8), is_extended_id=False)

    def send(self, msg):
        pass


def test_a_flood_faster_than_the_node_reads_cannot_hold_a_receive():
    """A receive reads what is queued until its deadline and RX_SLICE_FRAMES frames more that are not its node's,
    then returns to the node (its tick, its heartbeat): under a flood that never lets the queue empty it would
    otherwise never return."""
    from test_verifier import CODECS

    from bridge.link import RX_SLICE_FRAMES, Link

    codec = CODECS[False]
    bus = _Endless()
    link = Link(bus, codec, codec.ctrl_ids)
    assert link.receive(0.0) is None
    assert link.figures()["receive_yields"] == 1
    assert RX_SLICE_FRAMES <= bus.read <= RX_SLICE_FRAMES + 2
    assert link.receive(0.005) is None and link.figures()["receive_yields"] == 2  # its deadline, then the slice


class _EndlessMalformed(_Endless):
    """A flood of messages no node can take (a timestamp that is no number: python-can lets it through)."""

    def recv(self, timeout=None):
        msg = super().recv(timeout)
        msg.timestamp = float("nan")
        return msg


def test_a_flood_of_malformed_datagrams_cannot_hold_a_receive_either():
    """The transport's guard (bridge.rxguard) skips what no node can take: once the time is up, up to its slice of
    them, then the receive returns (it skipped them in a loop of its own, which the link's slice never saw)."""
    from test_verifier import CODECS

    from bridge.link import RX_SLICE_FRAMES, Link

    codec = CODECS[False]
    bus = _EndlessMalformed()
    link = Link(bus, codec, codec.ctrl_ids)
    assert link.receive(0.0) is None
    assert RX_SLICE_FRAMES <= link.figures()["malformed_rx"]["bad_field"] <= RX_SLICE_FRAMES + 2
