"""udp_multicast: a node's own frames are dropped by the kernel; every other member still gets everything."""

from __future__ import annotations

import time

import can

from bridge import bus as busmod
from bridge.loopback import _own_port_filter, drop_own


def _drain(bus: can.BusABC) -> list[int]:
    got = []
    while (m := bus.recv(0.1)) is not None:
        got.append(m.arbitration_id)
    return got


def test_a_node_never_reads_its_own_frames_and_the_others_read_them_all():
    config = busmod.resolve(busmod.BusConfig(interface="udp_multicast"))
    plant, ctrl = busmod.open_bus(config), busmod.open_bus(config)
    logger = can.Bus(interface="udp_multicast", channel=config.channel, port=config.port, hop_limit=1)  # plain
    try:
        for i in range(5):
            plant.send(can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False))
        ctrl.send(can.Message(arbitration_id=0x200, data=b"\x07", is_extended_id=False))
        time.sleep(0.05)
        assert _drain(plant) == [0x200]
        assert _drain(ctrl) == [0x100, 0x101, 0x102, 0x103, 0x104]
        assert sorted(_drain(logger)) == [0x100, 0x101, 0x102, 0x103, 0x104, 0x200]  # the wire format unchanged
    finally:
        for b in (plant, ctrl, logger):
            b.shutdown()


def test_the_filter_drops_only_its_own_port_and_an_unexpected_bus_is_left_alone():
    program = _own_port_filter(40001)
    assert program[1] == (0x15, 0, 1, 40001) and program[2][3] == 0 and program[3][3] == 0xFFFFFFFF

    class NotUdp:  # no _multicast: nothing to do, nothing broken
        pass

    assert drop_own(NotUdp()) is False
