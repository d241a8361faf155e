"""The frames: DBC, strict codec, quantisation, E2E (CRC and counter supervision), bus selection, bit counts; the
bus log merged from the nodes' records, and their per-tick CSV logs."""

from __future__ import annotations

import math
import os

import can
import cantools
import numpy as np
import pytest
from cantools.autosar import compute_profile2_crc

from bridge import bus as busmod
from bridge.codec import Codec
from bridge.dbc import ID_COMMAND, ID_SENSOR, ID_SYNC, Q_SCALE, QD_SCALE, Layout, data_id, dbc_text
from bridge.e2e import E2EMonitor, profile2_crc, protect
from bridge.framelog import FrameRecords, merge, read_records
from bridge.nodelog import ColumnLog, read_columns
from bridge.recorder import frame_bits


def make_codec(nq=2, nv=2, fd=False, tau_range=(1000.0, 500.0)) -> Codec:
    layout = Layout(nq, nv, fd, tau_range[:nv] if len(tau_range) >= nv else (1000.0,) * nv)
    return Codec(layout, dbc_text(layout, ["rad"] * nq, ["rad/s"] * nv, ["N.m"] * nv))


def test_dbc_loads_in_cantools_with_the_contract_names():
    db = cantools.database.load_string(make_codec().text, "dbc", strict=True)
    names = {s.name for m in db.messages for s in m.signals}
    assert {"q1", "q2", "qd1", "qd2", "tau1", "tau2", "Tick", "E2E_CRC", "E2E_Counter", "State", "Fault"} <= names
    assert {m.name for m in db.messages} == {"SYNC", "SENSOR_1", "SENSOR_2", "COMMAND_1", "PLANT_STATUS",
                                             "CTRL_STATUS"}
    assert all(m.length == 8 and not m.is_fd for m in db.messages)


def test_fd_packs_more_per_frame():
    classic, fd = make_codec(15, 14), make_codec(15, 14, fd=True)
    assert len(classic.sensor_msgs) == 15 and len(fd.sensor_msgs) == 2
    assert len(classic.command_msgs) == 7 and len(fd.command_msgs) == 1
    assert all(m.is_fd for m in fd.db.messages)


def test_every_message_round_trips_at_its_limits_and_refuses_beyond():
    codec = make_codec()
    for message in codec.db.messages:
        for extreme in ("minimum", "maximum"):
            values = {s.name: getattr(s, extreme) for s in message.signals}
            decoded = message.decode(message.encode(values, strict=True), decode_choices=False)
            for s in message.signals:
                assert decoded[s.name] == pytest.approx(values[s.name], abs=s.scale / 2 + 1e-12), (message.name, s.name)
            for s in message.signals:
                beyond = dict(values)
                beyond[s.name] = values[s.name] + (s.scale if extreme == "maximum" else -s.scale)
                with pytest.raises(cantools.database.EncodeError):
                    message.encode(beyond, strict=True)  # never a wrap-around


def test_sender_keeps_values_in_range():
    codec = make_codec()
    q, qd, clipped = codec.clamp_sensors(np.array([500.0, 0.1]), np.array([0.0, -99.0]))
    assert clipped and q[0] == codec.q_limit[0] and qd[1] == -codec.qd_limit[1]
    codec.sensors(0, q, qd)  # encodes
    tau, clipped = codec.clamp_commands(np.array([2000.0, -10.0]))
    assert clipped and tau[0] == codec.tau_limit[0] and tau[1] == -10.0
    assert math.isclose(codec.tau_limit[1], 500.0, rel_tol=1e-9)


def test_quantisation_is_the_frames_scaling():
    codec = make_codec()
    rng = np.random.default_rng(0)
    for _ in range(200):
        q, qd = rng.uniform(-20, 20, 2), rng.uniform(-20, 20, 2)
        qq, qdq = codec.quantise_sensors(q, qd)
        assert np.all(np.abs(qq - q) <= Q_SCALE / 2 + 1e-15) and np.all(np.abs(qdq - qd) <= QD_SCALE / 2 + 1e-15)
        frames = [codec.decode(m) for m in codec.sensors(7, q, qd)]  # the real frames give the same numbers
        assert all(np.array_equal(a, b) for a, b in zip(codec.sensor_values(frames), (qq, qdq), strict=True))
        tau = rng.uniform(-400, 400, 2)
        np.testing.assert_array_equal(codec.quantise_commands(tau),
                                      codec.command_values([codec.decode(m) for m in codec.commands(7, tau)]))


def test_crc_equals_cantools_autosar_profile2():
    for i in range(3000):
        frame_id = (ID_SYNC, ID_SENSOR + 1, ID_SENSOR + 2, ID_COMMAND + 1, 0x700, 0x701)[i % 6]
        payload = os.urandom(8 if i % 3 else 64)
        assert profile2_crc(frame_id, payload) == compute_profile2_crc(payload, data_id(frame_id))


def test_data_ids_are_unique():
    ids = [ID_SYNC, 0x700, 0x701] + [ID_SENSOR + k for k in range(1, 20)] + [ID_COMMAND + k for k in range(1, 20)]
    assert len({data_id(i) for i in ids}) == len(ids)


def frames_of(codec: Codec, ticks: range) -> list[can.Message]:
    return [codec.commands(n, np.array([1.0, 2.0]))[0] for n in ticks]


def test_e2e_accepts_a_clean_sequence_and_counts_losses():
    codec, mon = make_codec(), E2EMonitor()
    frames = frames_of(codec, range(0, 40))
    for f in frames[:10] + frames[12:40]:  # two lost
        assert mon.check(f.arbitration_id, f.data)
    assert mon.total_rejected == 0 and mon.lost == 2


def test_e2e_rejects_corruption_repetition_and_replay():
    codec, mon = make_codec(), E2EMonitor()
    frames = frames_of(codec, range(0, 30))
    for f in frames[:20]:
        assert mon.check(f.arbitration_id, f.data)
    bad = bytearray(frames[20].data)
    bad[4] ^= 0x10  # one flipped bit
    assert not mon.check(frames[20].arbitration_id, bad)
    assert mon.rejected["crc"] == 1
    assert not mon.check(frames[19].arbitration_id, frames[19].data)  # the last frame again
    assert mon.rejected["repeated"] == 1
    assert not mon.check(frames[12].arbitration_id, frames[12].data)  # an old frame replayed
    assert mon.rejected["wrong_sequence"] == 1
    assert mon.check(frames[20].arbitration_id, frames[20].data)  # the genuine next one is still accepted
    assert mon.total_rejected == 3


def test_e2e_resynchronises_after_a_real_gap():
    codec, mon = make_codec(), E2EMonitor()
    frames = frames_of(codec, range(0, 40))
    for f in frames[:10]:
        mon.check(f.arbitration_id, f.data)
    assert not mon.check(frames[20].arbitration_id, frames[20].data)  # 10 ahead: beyond MAX_DELTA
    assert mon.check(frames[21].arbitration_id, frames[21].data)  # continues from it: back in sync
    assert mon.rejected["wrong_sequence"] == 1


def test_counter_is_the_tick():
    codec = make_codec()
    for n in (0, 5, 15, 16, 37):
        assert codec.sync(n).data[1] & 0x0F == n % 16
        assert all(m.data[1] & 0x0F == n % 16 for m in codec.sensors(n, np.zeros(2), np.zeros(2)))
    assert protect(ID_SYNC, bytes(8), 3)[1] & 0x0F == 3


def _reference_frame_bits(ident: int, data: bytes) -> int:
    """Bits of a classical base frame, written independently of bridge.recorder: the frame as a string of
    '0'/'1', its CRC-15 by polynomial long division, stuffing by scanning runs of five."""
    body = "0" + format(ident, "011b") + "000" + format(len(data), "04b") + "".join(format(b, "08b") for b in data)
    poly = format(0xC599, "016b")  # x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1
    rem = list(body + "0" * 15)
    for i in range(len(body)):
        if rem[i] == "1":
            for j, p in enumerate(poly):
                rem[i + j] = str(int(rem[i + j]) ^ int(p))
    stuffed, run, last = 0, 0, ""
    for bit in body + "".join(rem[-15:]):
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuffed += 1
            last = "1" if bit == "0" else "0"
            run = 1
    return len(body) + 15 + stuffed + 13  # + CRC delimiter, ACK slot and delimiter, EOF, intermission


def test_frame_bits():
    rng = np.random.default_rng(4)
    randoms = [(int(rng.integers(0x800)), bytes(rng.integers(0, 256, int(rng.integers(9))).tolist()))
               for _ in range(200)]
    cases = [(0x2AA, bytes([0x55] * 8)), (0x000, bytes(8)), (0x7FF, b""), (0x7FF, bytes([0xFF] * 8)), *randoms]
    for ident, data in cases:
        msg = can.Message(arbitration_id=ident, data=data, is_extended_id=False)
        assert frame_bits(msg) == _reference_frame_bits(ident, data), (hex(ident), data.hex())
    assert frame_bits(can.Message(arbitration_id=0x2AA, data=bytes([0x55] * 8), is_extended_id=False)) >= 111
    assert max(_reference_frame_bits(i, d) for i, d in cases if len(d) == 8) <= 135  # Linux's worst case


def test_bus_log_is_every_sent_frame_and_the_copies_seen_beyond_them(tmp_path):
    a, b, forged = (can.Message(arbitration_id=i, data=d, is_extended_id=False)
                    for i, d in ((0x100, b"\x01"), (0x200, b"\x02\x03"), (0x101, b"")))
    plant, ctrl = FrameRecords(tmp_path / "plant.bin"), FrameRecords(tmp_path / "controller.bin")
    plant.add(a, True, 1.0)
    ctrl.add(a, False, 1.1)
    ctrl.add(b, True, 2.0)
    plant.add(b, False, 2.1)
    ctrl.add(forged, False, 2.5)  # a third party's frame, seen by the controller
    ctrl.add(a, False, 3.0)  # a replay of a: one copy more than were sent, by the end
    plant.add(a, True, 4.0)
    ctrl.add(a, False, 4.1)
    plant.close()
    ctrl.close()
    with (tmp_path / "controller.bin").open("ab") as f:
        f.write(b"\x00" * 30)  # a node killed mid-write: its last record cut short
    records = {n: read_records(tmp_path / f"{n}.bin") for n in ("plant", "controller")}
    assert [len(r) for r in records.values()] == [3, 5]
    m = merge(records)
    assert (m.sent, m.foreign, m.sent_by) == (3, 2, {"plant": 2, "controller": 1})
    assert [(r.timestamp, r.tx) for r in m.frames] == [(1.0, True), (2.0, True), (2.5, False), (4.0, True),
                                                       (4.1, False)]  # the copy beyond the two sent: the last
    assert m.frames[2].key == (0x101, b"") and m.frames[1].data == b"\x02\x03"
    # a node that left no records: what the other saw of it is all the log has of it
    assert merge({"plant": records["plant"], "controller": []}).foreign == 1
    assert read_records(tmp_path / "absent.bin") == []


def test_column_log_writes_every_value_exactly_streamed_or_at_once(tmp_path):
    tricky = [0.1, -0.0, 5e-324, 1.7976931348623157e308, 1 / 3, -2.5e-17, math.nan, -math.inf, 123456789.0]
    rows = len(tricky)
    log = ColumnLog(rows, {"t": 0, "q": 2, "count": 0}, ints=("count",))
    for i, v in enumerate(tricky):
        log.record(i, t=v, q=[i * 0.7, -v], count=2**62 + i if i % 2 else -i)
    expected = "t,q[1],q[2],count\r\n" + "".join(
        f"{tricky[i]!r},{i * 0.7!r},{-tricky[i]!r},{2**62 + i if i % 2 else -i}\r\n" for i in range(rows))
    log.write(tmp_path / "all.csv")
    assert (tmp_path / "all.csv").read_bytes().decode() == expected
    streamed = ColumnLog(rows, {"t": 0, "q": 2, "count": 0}, ints=("count",))
    streamed.stream(tmp_path / "streamed.csv")
    for i in range(rows):
        streamed.record(i, **{k: v[i] for k, v in log.data.items()})
        if i % 4 == 1:
            streamed.flush()
    streamed.close()
    assert (tmp_path / "streamed.csv").read_bytes().decode() == expected
    back = read_columns(tmp_path / "all.csv")
    np.testing.assert_array_equal(back["q[2]"], log.data["q"][:, 1])  # bit for bit (NaN where NaN)


def test_auto_picks_udp_multicast_on_an_interface_local_group(monkeypatch):
    monkeypatch.setattr(busmod, "interface_up", lambda name: False)
    a = busmod.resolve(busmod.BusConfig())
    b = busmod.resolve(busmod.BusConfig())
    assert a.interface == "udp_multicast" and a.channel.startswith("ff11:")
    assert (a.channel, a.port) != (b.channel, b.port)  # parallel runs never mix
    monkeypatch.setattr(busmod, "interface_up", lambda name: name == "vcan0")
    assert busmod.resolve(busmod.BusConfig()).interface == "socketcan"


def test_non_local_multicast_is_refused():
    with pytest.raises(busmod.BusError, match="not interface-local"):
        busmod.resolve(busmod.BusConfig(interface="udp_multicast", channel="2001:db8::1", port=40000))


def test_missing_socketcan_interface_says_how_to_create_it():
    with pytest.raises(busmod.BusError, match="ip link add vcan9 type vcan"):
        busmod.open_bus(busmod.BusConfig(interface="socketcan", channel="vcan9"))


def test_a_frame_made_is_what_python_cans_constructor_makes():
    """bridge.codec makes its frames without can.Message's constructor: every field as the constructor sets it."""
    import can

    from bridge.codec import _message

    fields = [f for f in can.Message.__slots__ if f != "__weakref__"]
    for fd in (False, True):
        for data in (bytearray(b"\x01\x02"), b"\x03" * 8, bytes(64), bytearray()):
            made = _message(0x123, data, fd)
            expected = can.Message(arbitration_id=0x123, data=data, is_extended_id=False, is_fd=fd, bitrate_switch=fd)
            assert {f: getattr(made, f) for f in fields} == {f: getattr(expected, f) for f in fields}
            assert all(type(getattr(made, f)) is type(getattr(expected, f)) for f in fields)
            assert (made.data is data) == (expected.data is data)  # a bytearray kept, as the constructor keeps it


def test_compiled_packing_is_cantools_frame_for_frame():
    """bridge.packing against cantools itself: every message, values inside, at and beyond the limits."""
    import cantools.database

    from bridge.packing import CompiledMessage

    rng = np.random.default_rng(12)
    for fd in (False, True):
        layout = Layout(5, 4, fd, (10.0, 250.0, 1000.0, 0.5))
        db = cantools.database.load_string(dbc_text(layout, ["rad"] * 5, ["rad/s"] * 4, ["N.m"] * 4), "dbc",
                                           strict=True)
        for message in db.messages:
            compiled = CompiledMessage(message)
            header = {s.name: 0 for s in message.signals if s.name.startswith("E2E_")}
            packer = compiled.packer(header)  # the header filled once: the rest written out, or the loop
            for trial in range(300):
                values = {}
                for s in message.signals:
                    lo, hi = s.minimum, s.maximum
                    pick = trial % 5
                    if pick == 0:
                        v = rng.uniform(lo, hi)
                    elif pick == 1:
                        v = lo if rng.random() < 0.5 else hi
                    elif pick == 2:  # within cantools' tolerance of a millionth of a step
                        v = hi + abs(s.conversion.scale) * 5e-7
                    else:
                        v = rng.uniform(lo, hi) if rng.random() < 0.7 else (hi + (hi - lo) * rng.uniform(1e-9, 0.1))
                    values[s.name] = round(v) if s.conversion.scale == 1 and s.conversion.offset == 0 else v
                rest = [values[name] for name in packer.names]
                try:  # the packer's frame: the header 0, the other signals' values
                    with_header = message.encode({**values, **header}, strict=True)
                except cantools.database.EncodeError:
                    with pytest.raises(cantools.database.EncodeError):
                        packer.pack(rest)
                else:
                    assert packer.pack(rest) == packer._pack(rest) == packer.pack(tuple(rest)) == with_header
                try:
                    expected = message.encode(values, strict=True)
                except cantools.database.EncodeError:
                    with pytest.raises(cantools.database.EncodeError):
                        compiled.encode(values)
                    continue
                data = compiled.encode(values)
                assert data == expected, (message.name, values)
                assert compiled.decode(data) == message.decode(data, decode_choices=False) == compiled._decode(data)
                for s in message.signals:  # an encode and a decode, without the frame
                    assert compiled.quantiser(s.name)(values[s.name]) == message.decode(data, decode_choices=False)[
                        s.name]


def test_a_plant_too_large_for_the_frame_ids_is_bad_input_naming_its_size():
    """SENSOR_k and COMMAND_k have IDs (and E2E data IDs) for k = 1 … 31: a plant that needs more frames a tick is
    refused when its layout is made (exit 2), naming nq, nv and the frame format, not on its first frame."""
    from bridge.dbc import MAX_FRAMES, Layout, LayoutTooLarge
    from bridge.errors import BadInput

    n = MAX_FRAMES  # classical CAN: one coordinate a sensor frame
    assert len(Layout(n, n, False, (1.0,) * n).sensor_frames) == MAX_FRAMES
    with pytest.raises(LayoutTooLarge, match=r"nq = 32, nv = 32 needs 32 sensor frames a tick on classical CAN"):
        Layout(n + 1, n + 1, False, (1.0,) * (n + 1))
    assert issubclass(LayoutTooLarge, BadInput)
    assert len(Layout(n + 1, n + 1, True, (1.0,) * (n + 1)).sensor_frames) < MAX_FRAMES  # CAN FD carries more
