"""The wire's timing (bridge/wiretime.py) against hand computation: each frame's bits counted independently (the
frame as a bit list, tests/bitlist_reference.py), summed in arbitration order at 125 kbit/s and 1 Mbit/s."""

from __future__ import annotations

import random

import bitlist_reference
import can
import numpy as np
import pytest
from test_security import key, make_codec

from bridge import secoc
from bridge.recorder import wire_bits
from bridge.wiretime import FD_NOMINAL_HEAD, Wire, WireModel, schedule, tick_timing, worst_bits


def _plant_set(fd: bool = False) -> list[can.Message]:
    """Tick 1234's authenticated plant set of the 2-link arm, as the plant sends it (tag frames first)."""
    codec = make_codec(fd)
    signer = secoc.Signer(secoc.Mac(key()), codec.auth, codec.protection)
    return signer.secure([codec.sync(1234), *codec.sensors(1234, np.array([0.5, -1.25]), np.array([0.125, 0.0]))])


@pytest.mark.parametrize("bitrate", [125_000, 1_000_000])
def test_a_ticks_frames_end_at_their_summed_bit_times_in_arbitration_order(bitrate):
    frames = _plant_set()
    assert [m.arbitration_id for m in frames] == [0x07F, 0x07F, 0x080, 0x101, 0x102, 0x1F0]
    shuffled = frames[:]
    random.Random(1).shuffle(shuffled)  # queued at once in any order: the bus sends by ID (ties: queue order)
    on = schedule([(0.0, m) for m in shuffled], Wire(bitrate))
    expected_order = sorted(shuffled, key=lambda m: m.arbitration_id)
    assert [o.frame for o in on] == expected_order
    t = 0.0
    for o in on:
        bits = bitlist_reference.frame_bits(o.frame)  # by hand: the frame's bits, stuffing included
        assert 111 <= bits <= 135
        assert o.start == pytest.approx(t, abs=1e-15) and o.end == pytest.approx(t + bits / bitrate, abs=1e-15)
        t = o.end
    # the sum itself, written out: the six frames' bits over the bitrate
    assert on[-1].end == pytest.approx(sum(map(bitlist_reference.frame_bits, frames)) / bitrate, rel=1e-12)


def test_a_frame_queued_while_another_is_on_the_wire_waits_and_a_lower_id_then_goes_first():
    sync, s1, s2 = _plant_set()[2:5]
    wire = Wire(500_000)
    d = [wire.seconds(m) for m in (s2, s1, sync)]
    # SENSOR_2 alone at 0; SENSOR_1 queued during it; SYNC queued later, still during SENSOR_2
    on = schedule([(0.0, s2), (d[0] / 3, s1), (d[0] / 2, sync)], wire)
    assert [o.frame for o in on] == [s2, sync, s1]  # SYNC (0x080) wins the arbitration after SENSOR_2
    assert on[0].start == 0.0 and on[1].start == on[0].end and on[2].start == on[1].end
    assert on[2].end == pytest.approx(sum(d))
    # an idle bus: a frame queued after the last one ended starts when queued
    late = schedule([(0.0, s1), (1.0, s2)], wire)
    assert late[1].start == 1.0 and late[1].queued == 1.0
    # a bus busy with a frame of another node until 0.25: everything waits
    assert schedule([(0.0, s1)], wire, busy_until=0.25)[0].start == 0.25


def test_worst_case_bits_bound_every_payload_and_are_linuxs_figure():
    n = 1 + 11 + 3 + 4 + 15  # an empty frame's bits from SOF to the CRC: 34, with up to ⌊33/4⌋ stuff bits
    assert worst_bits(8) == 135 and worst_bits(0) == n + (n - 1) // 4 + 13 == 55
    rng = random.Random(7)
    for n in range(9):
        for _ in range(200):
            data = bytes(rng.choice((0, 0xFF, rng.randrange(256))) for _ in range(n))
            assert wire_bits(rng.randrange(0x800), data) <= worst_bits(n)
    assert max(wire_bits(i, bytes(8)) for i in range(0x800)) <= worst_bits(8)


def test_can_fd_with_bit_rate_switching_sends_its_data_phase_at_the_data_bitrate():
    frame = _plant_set(fd=True)[1]  # SENSOR_1 with its trailer: 24 bytes
    assert frame.is_fd and frame.bitrate_switch and len(frame.data) == 24
    bits = wire_bits(frame.arbitration_id, bytes(frame.data), fd=True)
    nominal = FD_NOMINAL_HEAD + 13
    assert Wire(1e6, 5e6).seconds(frame) == pytest.approx(nominal / 1e6 + (bits - nominal) / 5e6)
    assert Wire(1e6).seconds(frame) == pytest.approx(bits / 1e6)  # no data rate: the nominal rate throughout
    frame.bitrate_switch = False
    assert Wire(1e6, 5e6).seconds(frame) == pytest.approx(bits / 1e6)  # no switch: the nominal rate throughout


@pytest.mark.parametrize("bad", [0, -1, float("nan"), float("inf")])
def test_a_bitrate_that_is_no_rate_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match="bitrate"):
        Wire(bad)
    with pytest.raises(ValueError, match="data_bitrate"):
        Wire(1e6, bad)


def test_a_lockstep_tick_the_command_set_lands_after_the_set_the_compute_time_and_its_own_frames():
    codec = make_codec()
    plant = _plant_set()
    signer = secoc.Signer(secoc.Mac(key()), codec.auth, codec.protection)
    commands = signer.secure(codec.commands(1234, np.array([12.5, -3.0])), tick=1234)
    assert [m.arbitration_id for m in commands] == [0x1FF, 0x201, 0x2F0]
    wire, compute = Wire(250_000), 0.4e-3
    t = tick_timing(plant, commands, wire, compute)
    # by hand: the data frames at their exact bits, the tag and authenticator frames at 8 bytes' bound, 135 bits
    def bits(m):
        return 135 if m.arbitration_id in (0x07F, 0x1F0, 0x1FF, 0x2F0) else bitlist_reference.frame_bits(m)
    sensors = sum(map(bits, plant)) / 250_000
    assert t.sensors == pytest.approx(sensors, rel=1e-12)
    assert t.commands == pytest.approx(sensors + compute + sum(map(bits, commands)) / 250_000, rel=1e-12)
    assert [o.frame.arbitration_id for o in t.frames] == [0x07F, 0x07F, 0x080, 0x101, 0x102, 0x1F0,
                                                           0x1FF, 0x201, 0x2F0]
    # the key decides a tag frame's bits, never its time: another key, the same timing
    other = secoc.Signer(secoc.Mac(key(b"Q" * 16)), codec.auth, codec.protection)
    again = tick_timing(other.secure(list(plant[2:5])), other.secure(codec.commands(1234, np.array([12.5, -3.0])),
                                                                     tick=1234), wire, compute)
    assert again.commands == t.commands
    with pytest.raises(ValueError, match="compute time"):
        tick_timing(plant, commands, wire, -1.0)


@pytest.mark.parametrize("fd", [False, True])
def test_the_wire_model_times_the_frames_the_nodes_send(fd):
    """WireModel builds tick n's frames from the values alone: its timing is the timing of the frames a plant and a
    controller with a real key send (any key), and without authentication of the bare sets."""
    codec = make_codec(fd)
    q, qd, tau = np.array([0.5, -1.25]), np.array([0.125, 0.0]), np.array([12.5, -3.0])
    wire = Wire(500_000, 2_000_000)
    model = WireModel(codec, wire, 0.2e-3, 0.01)
    plant = secoc.Signer(secoc.Mac(key(b"P" * 16)), codec.auth, codec.protection)
    ctrl = secoc.Signer(secoc.Mac(key(b"P" * 16)), codec.auth, codec.protection)
    for n in (0, 1, 77):
        sent = plant.secure([codec.sync(n), *codec.sensors(n, q, qd)])
        answer = ctrl.secure(codec.commands(n, tau), tick=n)
        assert model.tick(n, q, qd, tau) == pytest.approx(tick_timing(sent, answer, wire, 0.2e-3)[:2], rel=1e-12)
        assert model.timeline(n, q, qd, tau)[:2] == pytest.approx(tick_timing(sent, answer, wire, 0.2e-3)[:2])
    # no command for the tick: the set only
    t = model.tick(5, q, qd, None)
    assert t.commands == t.sensors + 0.2e-3 and len(model.timeline(5, q, qd, None).frames) == len(sent)


def test_frames_that_run_past_the_tick_keep_the_bus_busy_into_the_next_and_a_late_command_is_counted():
    codec = make_codec()
    q, qd, tau = np.array([0.5, -1.25]), np.array([0.125, 0.0]), np.array([12.5, -3.0])
    wire = Wire(125_000)
    one = tick_timing(*_sets(codec, q, qd, tau), wire, 0.0)
    dt = one.commands * 0.75  # a tick shorter than its frames: each tick's frames run a quarter past its end
    model = WireModel(codec, wire, 0.0, dt)
    first = model.tick(0, q, qd, tau)
    assert first.commands == pytest.approx(one.commands) and model.late == 1
    assert model.busy == pytest.approx(one.commands - dt)
    frames = model.timeline(1, q, qd, tau, busy=model.busy)  # its set waits for the bus: everything a carry later
    assert frames.frames[0].start == pytest.approx(one.commands - dt)
    second = model.tick(1, q, qd, tau)
    assert second == pytest.approx(frames[:2], rel=1e-12) and model.late == 2
    assert second.commands > first.commands + 0.2 * dt


def _sets(codec, q, qd, tau):
    signer = secoc.Signer(secoc.Mac(key()), codec.auth, codec.protection)
    return signer.secure([codec.sync(0), *codec.sensors(0, q, qd)]), signer.secure(codec.commands(0, tau), tick=0)
