"""The verifier (bridge/secoc.py) against a hostile bus: attacks that bury a genuine set among forged candidates,
flood the bus with replays, or replay a set the plant never received as a later tick's; and its properties
on its own (no processes): arbitrary frames around a genuine stream leave the genuine sets unchanged, and its
work per received frame is bounded."""

from __future__ import annotations

import json

import adversary
import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from inproc_helpers import EXAMPLE1, run
from test_properties import ListBus

from bridge import secoc
from bridge.codec import Codec
from bridge.dbc import ID_COMMAND, ID_SENSOR, Layout, dbc_text
from bridge.link import Link
from mtjsim.engine.errors import RunFailed
from mtjsim.engine.plan import load_scenario

SECONDS = 3
DURATION = f"timing.duration={SECONDS}"


@pytest.fixture(scope="module")
def reference(unattacked_ticks):
    return unattacked_ticks(SECONDS)


def attacked(tmp_path, name: str, n: int, extra=(), lossy: bool = False, interface: str = "udp_multicast",
             ) -> tuple[dict, dict]:
    """A run over udp_multicast (a group of its own) or vcan0 (`interface` "socketcan") with the rogue `name` of
    tests/adversary.py beside it; (summary, what it sent).
    `lossy`: the transport loses what it receives, the end of the run too (the controller may then stop on stale
    sensors after the plant's last tick): the summary the run wrote, whatever its end."""
    channel, port, sets = adversary.bus_keys(interface)
    sets += [DURATION, "timing.cmd_timeout=5", *extra]
    with adversary.beside(name, EXAMPLE1, interface, channel, port, n) as rogue:
        try:
            summary = run(load_scenario(EXAMPLE1, sets), tmp_path, plots=False)
        except RunFailed as exc:
            if not lossy or "plant: done" not in str(exc):
                raise
            summary = json.loads((tmp_path / "summary.json").read_text())
        return summary, adversary.finish(rogue)


@pytest.mark.parametrize("interface", ["udp_multicast", pytest.param("socketcan", marks=pytest.mark.vcan)])
def test_bury_a_genuine_set_among_forged_candidates(tmp_path, reference, interface, request):
    """Forged SENSOR frames with a valid CRC for every counter, and a forged SYNC the moment each genuine SYNC is
    seen (over vcan0 too, in the VM stage: the kernel's bus delivers in order, at once)."""
    if interface == "socketcan":
        request.getfixturevalue("vcan0")
    summary, sent = attacked(tmp_path, "bury", 6000, interface=interface)
    assert sent["forged_sync"] > 50 and sent["forged_sensor"] > 256, sent
    assert (tmp_path / "ticks.csv").read_bytes() == reference
    ctrl = summary["controller"]
    # every forged frame refused as unauthenticated, or a copy of a forged frame held already (the rogue sends
    # the same forged sensor sets again each time their counter comes round): a repeat; less what the kernel
    # dropped (a full receive buffer on a loaded host)
    refused = ctrl["auth"]["rejected"]["unauthenticated"] + ctrl["repeats_rx"] + (ctrl["kernel_dropped_rx"] or 0)
    assert refused >= sent["forged_sync"] + sent["forged_sensor"], (ctrl["auth"], sent)
    assert ctrl["auth"]["rejected"]["bad_mac"] == 0
    assert summary["e2e_rejected"] == 0 and not summary["partial"]


def test_a_flood_of_replayed_traffic(tmp_path, reference):
    summary, sent = attacked(tmp_path, "replay_flood", 15000)
    assert sent["replayed"] > 1000, sent
    assert (tmp_path / "ticks.csv").read_bytes() == reference
    by = summary["auth_rejected_by_reason"]
    assert by["replay"] + by["stale_freshness"] > 0 and by["bad_mac"] == 0, by
    assert summary["e2e_rejected"] == 0 and not summary["partial"]


def _rows(path) -> list[dict]:
    import csv

    with path.open() as f:
        return list(csv.DictReader(f))


def applied_commands_are_the_controllers(out) -> int:
    """Every command the plant applied (its cmd_tick and tau_cmd) is the one the controller computed for that tick
    (quantised as the frames carry it); how many rows applied one."""
    ctrl = {int(r["tick"]): [float(v) for k, v in r.items() if k.startswith("tau_cmd")]
            for r in _rows(out / "nodes" / "controller_ticks.csv")}
    applied = 0
    for r in _rows(out / "nodes" / "plant_ticks.csv"):
        n = int(r["cmd_tick"])
        tau = [float(v) for k, v in r.items() if k.startswith("tau_cmd")]
        if n < 0 or not any(tau):  # none yet, or the watchdog's zero torque
            continue
        applied += 1
        assert n in ctrl and tau == pytest.approx(ctrl[n], abs=1e-3), (r["t"], n, tau, ctrl.get(n))
    return applied


VCAN_REALTIME = ("timing.dt=0.02", "timing.duration=8")  # 400 ticks, 8 s of wall time


@pytest.mark.parametrize("interface", ["udp_multicast", pytest.param("socketcan", marks=pytest.mark.vcan)])
def test_an_old_set_the_plant_never_received_is_never_applied_as_a_later_ticks(tmp_path, interface, request):
    """Realtime, each node's transport losing a share of what it receives (so the plant misses some command sets
    for good): the rogue replays, right after each SYNC(n), the command set of tick n − 16 (the same counter).
    Over vcan0 too (the VM stage; bus.rx_loss discards below the codec whatever the transport), where the ticks
    are 20 ms (VCAN_REALTIME): under the VM's software emulation the nodes and the rogue do not keep a 10 ms
    tick (the rogue, acting on the newest tick it saw, found the set of 16 ticks before 4 times in a 3 s run). With
    longer ticks the copy, sent right after SYNC(n), comes more often before tick n's genuine set (due a quarter
    tick later, timing.rt_phase): its tag frames, never completed, are given up when the genuine set verifies
    (``incomplete``) rather than refused for their freshness, as the 10 ms tick mostly has them (on this host at
    20 ms: 20 of 42 sets refused for their freshness, 15 more given up); there the refusals are counted with
    those."""
    slower = ()
    if interface == "socketcan":
        request.getfixturevalue("vcan0")
        slower = VCAN_REALTIME
    summary, sent = attacked(tmp_path, "old_set", 10_000, ("timing.mode=realtime", "bus.rx_loss=0.1", *slower),
                            lossy=True, interface=interface)
    assert sent["old_sets"] > 30, sent
    assert applied_commands_are_the_controllers(tmp_path) > 20
    by = summary["plant"]["auth"]["rejected"]
    refused = by["replay"] + by["stale_freshness"] + (by["incomplete"] if slower else 0)
    assert refused >= sent["old_sets"] // 2, (by, sent)


# -- the verifier on its own: a signer, a link over a list of frames, no processes ------------------------------

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
KEY = secoc.Key("aes-cmac", bytes(range(16)), "test")
TICKS = 12


def _codec(fd: bool = False, nq: int = 2, nv: int = 2) -> Codec:
    trailer = 8 * secoc.TRAILER_BYTES if fd else 0
    layout = Layout(nq, nv, fd, (1000.0,) * nv, sensor_trailer_bits=trailer, command_trailer_bits=trailer)
    streams = secoc.Streams.of("all", fd, [ID_SENSOR + k for k in range(1, len(layout.sensor_frames) + 1)],
                               [ID_COMMAND + k for k in range(1, len(layout.command_frames) + 1)])
    return Codec(layout, dbc_text(layout, ["rad"] * nq, ["rad/s"] * nv, ["N.m"] * nv, auth=streams), auth=streams)


CODECS = {fd: _codec(fd) for fd in (False, True)}


def genuine(codec: Codec, direction: str, ticks: int = TICKS) -> list[list[can.Message]]:
    """Each tick's set as its sender secures it: the plant's SYNC and sensor frames, or the controller's commands."""
    sender = codec.plant_ids if direction == "sensors" else codec.ctrl_ids
    signer = secoc.make_security(KEY, "test", codec.auth, codec.protection, sender).signer
    rng = np.random.default_rng(7)
    nq, nv = codec.layout.nq, codec.layout.nv
    out = []
    for n in range(ticks):
        if direction == "sensors":
            frames = [codec.sync(n), *codec.sensors(n, rng.uniform(-1, 1, nq), rng.uniform(-1, 1, nv))]
        else:
            frames = codec.commands(n, rng.uniform(-50, 50, nv))
        out.append(signer.secure(frames, n))
    return out


def first_data(frames: list[can.Message]) -> can.Message:
    """The first data frame of a secured set (its tag frames come before it)."""
    return next(m for m in frames if m.arbitration_id not in secoc.AUTH_IDS)


def forged(draw, codec: Codec, direction: str, earlier: list[can.Message]) -> can.Message:
    """One frame a third node may send: a forgery with a valid E2E protection, any bytes on one of the receiver's
    IDs, a copy of a genuine frame sent before, or such a copy with one bit flipped."""
    kind = draw(st.sampled_from(["e2e", "bytes", "copy", "flipped"] if earlier else ["e2e", "bytes"]))
    ids = sorted(codec.plant_ids if direction == "sensors" else codec.ctrl_ids)
    fd = codec.layout.fd
    if kind == "e2e":
        tick = draw(st.integers(0, 2 * TICKS))
        values = np.array(draw(st.lists(st.floats(-1, 1), min_size=2, max_size=2)))
        frames = ([codec.sync(tick), *codec.sensors(tick, values, values)] if direction == "sensors"
                  else codec.commands(tick, values))
        return frames[draw(st.integers(0, len(frames) - 1))]
    if kind == "bytes":
        ident = draw(st.sampled_from(ids))
        n = codec.length(ident) or 8
        data = draw(st.binary(min_size=n, max_size=n))
        return can.Message(arbitration_id=ident, data=data, is_extended_id=False, is_fd=fd)
    m = earlier[draw(st.integers(0, len(earlier) - 1))]
    data = bytearray(m.data)
    if kind == "flipped":
        bit = draw(st.integers(0, 8 * len(data) - 1))
        data[bit // 8] ^= 1 << (bit % 8)
    return can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=False, is_fd=m.is_fd)


def deliver(codec: Codec, direction: str, ticks: list[list[list[can.Message]]],
            lockstep: bool = True) -> tuple[list, Link, list[int]]:
    """Feeds each tick's frames, one at a time, to the receiving end (the plant: at tick n); returns what it
    passed on (never a repeat), the link, and the MACs each received frame cost."""
    accept = codec.plant_ids if direction == "sensors" else codec.ctrl_ids
    sec = secoc.make_security(KEY, "test", codec.auth, codec.protection, accept)
    bus = ListBus()
    link = Link(bus, codec, accept, security=sec)
    got, macs = [], []
    for n, frames in enumerate(ticks):
        if direction == "commands":
            sec.verifier.expect(n, lockstep=lockstep)
        for m in frames:
            bus.frames.append(m)
            before = sec.verifier.macs
            while (f := link.receive(0.0)) is not None:
                if not f.repeat:
                    got.append((n, f.kind, f.index, f.counter, dict(f.values)))
            macs.append(sec.verifier.macs - before)
    return got, link, macs


@SETTINGS
@given(fd=st.booleans(), direction=st.sampled_from(["sensors", "commands"]), data=st.data())
def test_arbitrary_frames_around_a_genuine_stream_leave_its_sets_unchanged(fd, direction, data):
    codec = CODECS[fd]
    sets = genuine(codec, direction)
    clean, _, _ = deliver(codec, direction, [[m for m in s] for s in sets])
    assert len({c[0] for c in clean}) == TICKS  # (every tick's set passed)
    attacked, earlier = [], []
    for s in sets:
        frames = []
        for m in s:  # a few forged frames before each genuine one (and so between the frames of a set)
            frames += [forged(data.draw, codec, direction, earlier) for _ in range(data.draw(st.integers(0, 3)))]
            frames.append(m)
            earlier.append(m)
        frames += [forged(data.draw, codec, direction, earlier) for _ in range(data.draw(st.integers(0, 3)))]
        attacked.append(frames)
    got, link, macs = deliver(codec, direction, attacked)
    assert got == clean
    fig = link.figures()
    e2e = fig["e2e"]["rejected"]
    assert e2e["repeated"] == 0 and e2e["wrong_sequence"] == 0  # nothing forged or replayed reached its counters
    assert max(macs) <= (1 if fd else secoc.MACS_PER_FRAME)


@SETTINGS
@given(data=st.data())
def test_the_verifiers_work_per_received_frame_is_bounded(data):
    """Classical CAN, the sensor sets (three frames each) buried in up to 40 forged candidates per slot (every
    counter, valid CRC, SYNCs among them), replays and copies: the MACs computed never exceed a constant per
    frame received, and on average stay near one (each frame's tag) whatever is held."""
    codec = CODECS[False]
    sets = genuine(codec, "sensors")
    attacked, earlier = [], []
    for s in sets:
        frames = [forged(data.draw, codec, "sensors", earlier) for _ in range(data.draw(st.integers(0, 40)))]
        attacked.append(frames + s)
        earlier += s
    got, _, macs = deliver(codec, "sensors", attacked)
    assert len({g[0] for g in got}) == TICKS
    assert max(macs) <= secoc.MACS_PER_FRAME
    assert sum(macs) <= 2 * len(macs)  # a tag per data frame, a set's MAC per genuine set; forgeries cost no more


def test_a_set_the_plant_never_received_does_not_verify_as_a_later_ticks():
    """Lockstep: tick 4's command set is withheld (never delivered); sent after tick 20's, where its counter is the
    one expected, it is refused for its freshness, and so is every genuine set sent at another tick than its own."""
    codec = CODECS[False]
    sets = genuine(codec, "commands", 24)
    ticks = [list(s) if n != 4 else [] for n, s in enumerate(sets)]
    ticks[20] = list(sets[4]) + ticks[20]  # just before tick 20's genuine set
    ticks[12] = ticks[12] + list(sets[11])  # (tick 11's again, a tick late: a repeat of a verified set)
    got, link, _ = deliver(codec, "commands", ticks)
    assert [g[0] for g in got] == [n for n in range(24) if n != 4]
    assert all(g[4] == codec.decode(first_data(sets[g[0]])).values for g in got)  # each tick's own command
    by = link.figures()["auth"]["rejected"]
    # tick 4's tag and authenticator frames (its freshness is not tick 20's), its command frame and tick 11's sent
    # again a tick late (whose repeated tag and authenticator frames offer nothing: repeats)
    assert by["stale_freshness"] == 2 and by["unauthenticated"] == 2, by
    assert link.figures()["repeats_rx"] == 2


def test_a_set_completed_late_is_still_refused_as_old():
    """Realtime: tick 4's command frame is lost while its tag and authenticator frames arrive (held, waiting),
    and nothing more arrives until tick 20 (so nothing verified in between gives them up); the command frame
    replayed at tick 20, where its counter is the one expected, completes the set long after its tick: refused
    for its freshness, never applied as tick 20's."""
    codec = CODECS[False]
    sets = genuine(codec, "commands", 24)
    ticks = [list(s) if not 5 <= n < 20 else [] for n, s in enumerate(sets)]
    command = first_data(ticks[4])
    ticks[4].remove(command)
    ticks[20] = [command, *ticks[20]]
    got, link, _ = deliver(codec, "commands", ticks, lockstep=False)
    assert [g[0] for g in got] == [0, 1, 2, 3, 20, 21, 22, 23]
    assert all(g[4] == codec.decode(first_data(sets[g[0]])).values for g in got)  # each tick's own command
    by = link.figures()["auth"]["rejected"]
    assert by["stale_freshness"] == 2 and by["unauthenticated"] == 1, by  # its tag and authenticator; the frame


def _replayed_with_tag_copies(old: list[can.Message], signed: bool) -> tuple[list[can.Message], list[can.Message]]:
    """Tick 4's sensor set replayed: its data frames, and more copies of its tag frame than a slot keeps (WAITING_MAX
    per tag frame of a set, + 2), each with another
    FV of its counter (20, 36, …): as a third party can make them (its check left as it was), or `signed` with the
    key (as only the sender can: its tag frames of a set under another FV)."""
    tag = next(m for m in old if m.arbitration_id == secoc.ID_TAG_PLANT)
    data = [m for m in old if m.arbitration_id not in secoc.AUTH_IDS]
    tags, check = secoc.tag_field(bytes(tag.data))
    copies = []
    for k in range(secoc.WAITING_MAX * len(secoc.chunks(len(data))) + 2):  # more than a slot keeps
        fv = 20 + 16 * k
        edited = bytearray(tag.data)
        edited[1:3] = fv.to_bytes(2, "little")  # the counter (byte 0) stays tick 4's
        if signed:
            check = secoc.tag_check(secoc.Mac(KEY), secoc.ID_AUTH_PLANT, fv, bytes(edited[:1]), tags)
            edited[3:8] = (tags | check << secoc.TAG_FIELD_BITS).to_bytes(5, "little")
        copies.append(can.Message(arbitration_id=tag.arbitration_id, data=bytes(edited), is_extended_id=False))
    return data, copies


def test_tag_frames_beyond_the_slots_hold_are_given_up_never_a_crash():
    """Classical CAN: an old genuine sensor set replayed (its frames held again: none is the last accepted) and,
    for its slot, more tag frames than the hold keeps (WAITING_MAX), each its genuine tag frame signed under another
    freshness value of the same counter (as only the key's holder can: each names the held frames): the oldest are
    given up and counted, the genuine sets pass unchanged, and nothing raises (it was a KeyError that ended the
    node)."""
    codec = CODECS[False]
    sets = genuine(codec, "sensors", 24)
    clean, _, _ = deliver(codec, "sensors", [list(s) for s in sets])
    data, copies = _replayed_with_tag_copies(sets[4], signed=True)
    ticks = [list(s) for s in sets]
    ticks[21] = ticks[21] + data + copies
    got, link, _ = deliver(codec, "sensors", ticks)
    assert got == clean
    # the copy under FV 20 (tick 20's, verified already) is a replay; of the others, those beyond what the slot keeps
    # are given up as they come, the rest when the node ends: all incomplete (each names the replayed frames, whose
    # authenticator is long gone)
    by = link.figures()["auth"]["rejected"]
    assert by["replay"] == 1 and by["incomplete"] == len(copies) - 1, by


def test_an_old_tag_frame_sent_again_under_other_fvs_cannot_crowd_out_a_genuine_set():
    """Classical CAN: before tick 20's sensor set (counter 4), tick 4's set is replayed (its frames held again) with
    more copies of its tag frame than a slot keeps (WAITING_MAX), each given another FV of counter 4 — tick 20's
    among them. A tag frame's check binds it to its FV, so every copy fails it and is never held: tick 20's genuine
    tag frame is kept and its set verifies. (Before the binding each copy named tick 4's held frames, so the genuine
    tag frame, arriving last, was the one given up: tick 20 never verified, and a lockstep run stalled at that tick
    until timing.cmd_timeout.)"""
    codec = CODECS[False]
    sets = genuine(codec, "sensors", 24)
    clean, _, _ = deliver(codec, "sensors", [list(s) for s in sets])
    data, copies = _replayed_with_tag_copies(sets[4], signed=False)
    ticks = [list(s) for s in sets]
    ticks[20] = data + copies + ticks[20]
    got, link, _ = deliver(codec, "sensors", ticks)
    assert got == clean
    assert link.figures()["auth"]["rejected"]["bad_mac"] >= len(copies)


@pytest.mark.parametrize("direction", ["sensors", "commands"])
def test_a_large_set_has_a_tag_frame_per_two_frames_and_verifies_among_forged_copies(direction):
    """Classical CAN, the free flyer's sets (SYNC + 15 sensor frames; 7 command frames): a tag frame per
    TAG_CHUNK frames, so each frame's tag keeps 13 bits whatever the set's size (with one tag frame a set it was 2
    bits each for the sensor set: enough forged candidates hid it). Before each genuine frame, forged copies of
    its ID with a valid E2E CRC and its counter (other values), and forged tag frames: every set verifies
    unchanged, and the MACs per frame received stay bounded."""
    codec = _codec(False, 15, 14)
    sets = genuine(codec, direction, 8)
    size = len(codec.sensor_msgs) + 1 if direction == "sensors" else len(codec.command_msgs)
    tags = [m for m in sets[0] if m.arbitration_id in secoc.TAG_OF.values()]
    assert len(tags) == -(-size // secoc.TAG_CHUNK) and {m.data[0] >> 4 for m in tags} == set(range(len(tags)))
    clean, _, _ = deliver(codec, direction, [list(s) for s in sets])
    assert len({c[0] for c in clean}) == 8
    rng = np.random.default_rng(3)
    attacked = []
    for n, s in enumerate(sets):
        lies = genuine_like(codec, direction, n, rng)
        frames = []
        for m in s:
            if m.arbitration_id in secoc.TAG_OF.values():  # a forged tag frame for the same part and FV
                frames.append(can.Message(arbitration_id=m.arbitration_id, is_extended_id=False,
                                          data=bytes(m.data[:3]) + rng.bytes(5)))
            frames += [f for f in lies if f.arbitration_id == m.arbitration_id]
            frames.append(m)
        attacked.append(frames)
    got, link, macs = deliver(codec, direction, attacked)
    assert got == clean
    assert max(macs) <= secoc.MACS_PER_FRAME
    assert link.figures()["e2e"]["rejected_total"] == 0


def genuine_like(codec: Codec, direction: str, n: int, rng, copies: int = 4) -> list[can.Message]:
    """Forged frames for tick n: valid E2E (CRC, tick n's counter), other values, `copies` of each ID."""
    nq, nv = codec.layout.nq, codec.layout.nv
    out = []
    for _ in range(copies):
        if direction == "sensors":
            out += [codec.sync(n), *codec.sensors(n, rng.uniform(-1, 1, nq), rng.uniform(-1, 1, nv))]
        else:
            out += codec.commands(n, rng.uniform(-50, 50, nv))
    return out


def _feed(v: secoc.Verifier, frames: list[can.Message]) -> int:
    """Hands `frames` to a verifier as a link would (the protected frames held, the tag and authenticator frames
    judged); the sets it released."""
    released = 0
    for m in frames:
        data = bytes(m.data)
        got = v.authenticator(m.arbitration_id, data) if v.is_authenticator(m.arbitration_id) else \
            v.hold(m.arbitration_id, data)
        if got:
            released += 1
            v.judged(True)
    return released


def _pair(codec: Codec, sender_ids, key: secoc.Key = KEY, verifier_key: secoc.Key = KEY):
    signer = secoc.make_security(key, "test", codec.auth, codec.protection, sender_ids).signer
    return signer, secoc.make_security(verifier_key, "test", codec.auth, codec.protection, sender_ids).verifier


FREE_FLYER = _codec(False, 15, 14)


def test_forged_tag_frames_fail_their_check_and_are_never_held():
    """The free flyer's command set (7 frames, 4 tag frames): between its first tag frame and the rest, more forged
    tag frames for the same slot and FV than the slot keeps (before the tag frames had a check of their own they
    were held and had to be told from the genuine ones by the frames they name): each fails its check, costs one MAC,
    and is refused as bad_mac; the set verifies."""
    rng = np.random.default_rng(5)
    signer, v = _pair(FREE_FLYER, FREE_FLYER.ctrl_ids)
    v.expect(0, lockstep=True)
    genuine_set = signer.secure(FREE_FLYER.commands(0, rng.uniform(-50, 50, 14)), 0)
    tags = [m for m in genuine_set if m.arbitration_id == secoc.ID_TAG_CTRL]
    assert genuine_set[:len(tags)] == tags  # sent first
    forged = [can.Message(arbitration_id=secoc.ID_TAG_CTRL, is_extended_id=False,
                          data=bytes(tags[0].data[:3]) + rng.bytes(5)) for _ in range(secoc.WAITING_MAX * len(tags))]
    macs = v.macs
    assert _feed(v, [tags[0], *forged, *genuine_set[1:]]) == 1
    assert v.rejected["bad_mac"] == len(forged) and v.rejected["incomplete"] == 0
    assert v.macs - macs == len(forged) + len(genuine_set) - 1 + 1  # a check each; a tag or check each; the set's


@pytest.mark.parametrize("where", ["before", "after"])
@pytest.mark.parametrize("direction", ["sensors", "commands"])
def test_a_flood_of_forged_copies_in_the_gap_cannot_evict_a_genuine_frame(direction, where):
    """Classical CAN, the free flyer's sets: right after each set's tag frames (`before` each genuine frame) or
    right after each genuine frame (`after`), 3 × HOLD_MAX forged copies of that frame's ID with a valid E2E CRC
    and its counter. The tag frames come first, so a held copy they name is the last one the hold gives up: every
    set verifies unchanged. (With the tag frames after the set, more than HOLD_MAX copies between a genuine frame
    and its tag frame evicted it: the set failed, and a flood renewed at each lockstep resend stalled the run.)"""
    codec = FREE_FLYER
    sets = genuine(codec, direction, 4)
    clean, _, _ = deliver(codec, direction, [list(s) for s in sets])
    assert len({c[0] for c in clean}) == 4
    rng = np.random.default_rng(9)
    attacked = []
    for n, s in enumerate(sets):
        lies = genuine_like(codec, direction, n, rng, copies=3 * secoc.HOLD_MAX)
        frames = []
        for m in s:
            flood = [f for f in lies if f.arbitration_id == m.arbitration_id]
            frames += [*flood, m] if where == "before" else [m, *flood]
        attacked.append(frames)
    got, link, macs = deliver(codec, direction, attacked)
    assert got == clean
    assert max(macs) <= secoc.MACS_PER_FRAME
    fig = link.figures()
    assert fig["e2e"]["rejected_total"] == 0
    assert fig["auth"]["rejected"]["unauthenticated"] >= 3 * secoc.HOLD_MAX * 4, fig["auth"]


def test_two_sets_for_one_slot_never_mix_their_copies_and_a_key_mismatch_counts_once_a_set():
    """Two sets signed for the same tick (another sender with the key, or a replay of a sender's first try), their
    tag frames and frames interleaved: each frame's copies come from its part's tag frame, never from the other
    set's (mixing them raised RuntimeError from a generator); and under another key a set whose four tag frames all
    fail their check, sent three times (lockstep resends), is one MAC failure, not twelve (three make a start-up
    key mismatch), and its authenticator is bad_mac with them."""
    rng = np.random.default_rng(6)
    signer_a, v = _pair(FREE_FLYER, FREE_FLYER.ctrl_ids)
    signer_b, _ = _pair(FREE_FLYER, FREE_FLYER.ctrl_ids)
    v.expect(0, lockstep=True)
    a = signer_a.secure(FREE_FLYER.commands(0, rng.uniform(-50, 50, 14)), 0)
    b = signer_b.secure(FREE_FLYER.commands(0, rng.uniform(-50, 50, 14)), 0)
    k = len(secoc.chunks(len(FREE_FLYER.command_msgs)))  # tag frames a set
    assert {m.arbitration_id for m in a[:k]} == {secoc.ID_TAG_CTRL}
    assert _feed(v, a[:k] + b[:k] + a[k:-1] + b[k:-1] + [a[-1]]) == 1
    other = secoc.Key("aes-cmac", bytes(range(1, 17)), "test")
    signer, v = _pair(FREE_FLYER, FREE_FLYER.ctrl_ids, verifier_key=other)
    v.expect(0, lockstep=True)
    frames = signer.secure(FREE_FLYER.commands(0, rng.uniform(-50, 50, 14)), 0)
    assert _feed(v, frames * 3) == 0
    assert v.mac_failures == 1
    assert v.figures()["rejected"]["bad_mac"] == 3 * k + 1  # each tag frame each time; the authenticator, once


def _as_link(v: secoc.Verifier, m: can.Message) -> list:
    """One frame to the verifier as a link hands it: an authenticator or tag frame sent again unchanged to
    :meth:`again`, another to :meth:`authenticator`, a protected frame held."""
    data = bytes(m.data)
    if v.is_authenticator(m.arbitration_id):
        if v.is_recent(m.arbitration_id, data):
            return v.again(m.arbitration_id, data)
        return v.authenticator(m.arbitration_id, data)
    return v.hold(m.arbitration_id, data)


def test_a_resent_set_that_e2e_refused_keeps_its_frames_through_a_flood():
    """A command set verifies but E2E refuses it (after a gap); the lockstep resend offers the same frames again
    (its tag frames are repeats of a verified set's, never held again, so they name nothing), and right after its
    frame come more forged copies (valid CRC, its counter) than the hold keeps: the resent frame is a verified
    set's, kept, and the set is offered again. (It was evicted as the oldest unnamed copy: nothing was offered, at
    every resend.)"""
    codec = CODECS[False]
    rng = np.random.default_rng(11)
    signer, v = _pair(codec, codec.ctrl_ids)
    v.expect(0, lockstep=True)
    frames = signer.secure(codec.commands(0, np.array([3.0, 4.0])), 0)
    got = [r for m in frames for r in _as_link(v, m)]
    assert got and v.released_by is not None
    v.judged(False)  # E2E refused it
    data = [m for m in frames if m.arbitration_id not in secoc.AUTH_IDS]
    flood = [f for f in genuine_like(codec, "commands", 0, rng, copies=secoc.HOLD_MAX + 8)
             if f.arbitration_id == data[0].arbitration_id]
    resent = []
    for m in frames:
        resent += _as_link(v, m)
        if m is data[-1]:
            for f in flood:
                assert _as_link(v, f) == []
    assert resent == got


def test_repeats_and_authenticators_on_a_complete_slot_cost_no_search():
    """The free flyer's sensor set, complete but for its authenticator, with forged copies held beside each frame:
    copies of held frames sent again (a repeat each) and forged authenticator frames make the verifier look for
    sets only where its last look stopped at TRIES_MAX — here never — so each costs a lookup, not a pass over
    every tag frame and held copy (≈ 200 µs a frame, measured, when each one did)."""
    codec = FREE_FLYER
    rng = np.random.default_rng(12)
    signer, v = _pair(codec, codec.plant_ids)
    frames = signer.secure([codec.sync(0), *codec.sensors(0, rng.uniform(-1, 1, 14), rng.uniform(-1, 1, 14))], 0)
    lies = genuine_like(codec, "sensors", 0, rng, copies=8)
    assert _feed(v, lies + frames[:-1]) == 0
    calls = []
    original = v._resolve
    v._resolve = lambda *a, **k: calls.append(a) or original(*a, **k)
    forged_auth = [can.Message(arbitration_id=secoc.ID_AUTH_PLANT, is_extended_id=False,
                               data=bytes(frames[-1].data[:3]) + rng.bytes(5)) for _ in range(50)]
    assert _feed(v, lies + frames[:-1] + forged_auth) == 0
    assert calls == []
    assert _feed(v, [frames[-1]]) == 1  # and the genuine authenticator still verifies it
