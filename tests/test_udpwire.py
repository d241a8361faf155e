"""bridge.udpwire: python-can's udp_multicast datagrams written and read without msgpack's general path, against
python-can's own pack_message and bridge.rxguard.unpack_guarded (msgpack), datagram for datagram."""

from __future__ import annotations

import time

import can
import msgpack
import numpy as np
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from bridge import rxguard, udpwire
from bridge.bus import BusConfig, open_bus, resolve

FIELDS = [f for f in can.Message.__slots__ if f != "__weakref__"]


def fields(m: can.Message) -> dict:
    return {f: (type(getattr(m, f)), getattr(m, f)) for f in FIELDS}


def messages(rng, n: int):
    for _ in range(n):
        ext = bool(rng.random() < 0.3)
        fd = bool(rng.random() < 0.5)
        size = int(rng.integers(0, 65 if fd else 9))
        data = bytes(rng.integers(0, 256, size, dtype=np.uint8))
        yield can.Message(timestamp=float(rng.uniform(0, 2e9)) if rng.random() < 0.5 else 0.0,
                          arbitration_id=int(rng.integers(0, 1 << 29 if ext else 1 << 11)) if rng.random() < 0.9
                          else int(rng.integers(0, 300)), is_extended_id=ext, is_fd=fd,
                          bitrate_switch=fd and bool(rng.random() < 0.5),
                          error_state_indicator=fd and bool(rng.random() < 0.2),
                          is_error_frame=bool(rng.random() < 0.05),
                          data=data if rng.random() < 0.5 else bytearray(data))


def test_pack_is_python_cans_byte_for_byte():
    rng = np.random.default_rng(3)
    for m in messages(rng, 3000):
        assert udpwire.pack(m) == pack_message(m)
    odd = [can.Message(arbitration_id=5, data=b"12", channel="vcan9"),  # not of the plain kind: python-can's own
           can.Message(arbitration_id=5, data=b"12", timestamp=3),
           can.Message(arbitration_id=5, is_remote_frame=True, dlc=3),
           can.Message(arbitration_id=5, data=b"12", dlc=7)]
    odd[1].timestamp = 3  # an int
    odd.append(can.Message(arbitration_id=5, data=b"1"))
    odd[-1].is_fd = 1  # an int, not a bool
    for m in odd:
        assert udpwire.pack(m) == pack_message(m)


def read_both(raw: bytes, ts: float):
    """(the fast read, msgpack's), each a message's fields or the exception it raised."""
    out = []
    for reader in (lambda: udpwire.unpack(raw, ts, rxguard.unpack_guarded),
                   lambda: rxguard.unpack_guarded(raw, replace={"timestamp": ts}, check=True)):
        try:
            out.append(fields(reader()))
        except Exception as exc:  # (compared: the same error, or both none)
            out.append((type(exc), str(exc)))
    return out


def test_a_datagram_reads_as_msgpack_reads_it_known_layouts_and_hostile_ones():
    rng = np.random.default_rng(4)
    datagrams = [pack_message(m) for m in messages(rng, 1500)]
    for raw in datagrams + datagrams:  # the second time of each layout: read without msgpack
        fast, slow = read_both(raw, 1.8e9)
        assert fast == slow
    known = datagrams[:200]
    assert all(udpwire._split(raw) is not None and udpwire._split(raw)[0] in udpwire._read_middles for raw in known)
    hostile = []
    for raw in known:
        k = int(rng.integers(1, len(raw)))
        hostile += [raw[:k], raw + b"\x00", raw[:k] + bytes([raw[k] ^ 0x01]) + raw[k + 1:],
                    raw[:-1] + b"\xc0"]
        split = udpwire._split(raw)
        assert split is not None
        _, start, n, tail = split
        hostile.append(raw[:start - 1] + bytes([min(n + 1, 255)]) + raw[start:])  # a length that is not the DLC
        hostile.append(raw[:start - 1] + bytes([65]) + raw[start:start + n] + bytes(65 - n) + tail)  # > 64 bytes
    hostile.append(msgpack.packb({"timestamp": 1.0, "arbitration_id": 5, "data": 2 ** 40}))
    hostile.append(b"\x8b" + b"\xa9timestamp" + b"\xcb" + bytes(8))
    for raw in hostile:
        fast, slow = read_both(raw, 1.8e9)
        assert fast == slow, raw
    fast, slow = read_both(known[0], -1.0)  # a negative timestamp: python-can's check refuses it, both ways
    assert fast == slow and fast[0] is ValueError


def test_the_learned_layouts_are_bounded(monkeypatch):
    monkeypatch.setattr(udpwire, "_read_middles", {})
    monkeypatch.setattr(udpwire, "LEARNED_MAX", 10)
    for ident in range(50):
        udpwire.unpack(pack_message(can.Message(arbitration_id=ident, data=b"x")), 1.0, rxguard.unpack_guarded)
    assert len(udpwire._read_middles) == 10


def test_two_udp_multicast_buses_exchange_frames_as_before():
    config = resolve(BusConfig(interface="udp_multicast"))
    a, b = open_bus(config), open_bus(config)
    try:
        assert b._recv_internal.__qualname__.startswith("install")  # the fast receive is in place
        assert b.recv(0.0) is None
        sent = [can.Message(arbitration_id=0x100 + k, data=bytes([k] * 8), is_extended_id=False) for k in range(20)]
        sent.append(can.Message(arbitration_id=0x7FF, data=bytes(64), is_extended_id=False, is_fd=True,
                                bitrate_switch=True))
        for m in sent:
            a.send(m)
        got = []
        deadline = time.monotonic() + 5
        while len(got) < len(sent) and time.monotonic() < deadline:
            m = b.recv(0.0 if len(got) % 2 else 0.5)
            if m is not None:
                got.append(m)
        assert [(m.arbitration_id, bytes(m.data), m.is_fd, m.bitrate_switch) for m in got] == \
            [(m.arbitration_id, bytes(m.data), m.is_fd, m.bitrate_switch) for m in sent]
        assert all(abs(m.timestamp - time.time()) < 60 for m in got)  # the kernel's
        assert a.recv(0.0) is None  # its own never come back
    finally:
        a.shutdown()
        b.shutdown()


def test_an_unpack_failure_is_python_cans_error():
    config = resolve(BusConfig(interface="udp_multicast"))
    a, b = open_bus(config), open_bus(config)
    try:
        a._multicast.send(b"\xff\xfe not msgpack")
        a._multicast.send(pack_message(can.Message(arbitration_id=0x101, data=b"12", dlc=5, is_extended_id=False)))
        counts = rxguard.new_counts()
        deadline = time.monotonic() + 3
        while sum(counts.values()) < 2 and time.monotonic() < deadline:
            rxguard.receive(b, 0.2, counts, time.perf_counter)
        assert counts["undecodable"] == 1 and counts["bad_field"] == 1
    finally:
        a.shutdown()
        b.shutdown()


@pytest.fixture(autouse=True)
def _fresh_tables(monkeypatch):
    monkeypatch.setattr(udpwire, "_read_middles", {})
    monkeypatch.setattr(udpwire, "_read_tails", {})
