"""udp_multicast: a node's own frames are dropped by the kernel; every other member still gets everything."""

from __future__ import annotations

import time

import can

from bridge import bus as busmod
from bridge.loopback import _own_port_filter, drop_own


def _until(bus: can.BusABC, last: int, count: int | None = None, timeout: float = 30.0) -> list[int]:
    """The IDs received until the frame `last` (or `count` frames) arrived; a deadline far beyond it."""
    got: list[int] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = bus.recv(0.5)
        if m is not None:
            got.append(m.arbitration_id)
            if (count is None and m.arbitration_id == last) or (count is not None and len(got) == count):
                break
    return got


def _msg(ident: int) -> can.Message:
    return can.Message(arbitration_id=ident, data=bytes([ident & 0xFF]), is_extended_id=False)


def test_a_node_never_reads_its_own_frames_and_the_others_read_them_all():
    """Each node's last frame is a fence for the other: a node's own frames, sent before its peer's fence,
    would have reached it before the fence; no sleep decides when to look."""
    config = busmod.resolve(busmod.BusConfig(interface="udp_multicast"))
    plant, ctrl = busmod.open_bus(config), busmod.open_bus(config)
    logger = can.Bus(interface="udp_multicast", channel=config.channel, port=config.port, hop_limit=1)  # plain
    try:
        for i in range(5):
            plant.send(_msg(0x100 + i))
        ctrl.send(_msg(0x200))
        plant.send(_msg(0x300))  # the fence for the controller
        ctrl.send(_msg(0x201))  # the fence for the plant
        assert _until(plant, 0x201) == [0x200, 0x201]
        assert _until(ctrl, 0x300) == [0x100, 0x101, 0x102, 0x103, 0x104, 0x300]
        everything = [0x100, 0x101, 0x102, 0x103, 0x104, 0x200, 0x201, 0x300]
        assert sorted(_until(logger, 0, count=len(everything))) == everything  # the wire format unchanged
    finally:
        for b in (plant, ctrl, logger):
            b.shutdown()


def test_the_filter_drops_only_its_own_port_and_an_unexpected_bus_is_left_alone():
    program = _own_port_filter(40001)
    assert program[1] == (0x15, 0, 1, 40001) and program[2][3] == 0 and program[3][3] == 0xFFFFFFFF

    class NotUdp:  # no _multicast: nothing to do, nothing broken
        pass

    assert drop_own(NotUdp()) is False
