"""``python bench/roundtrip.py [--n N]``: the floor of a lockstep tick over udp_multicast, nothing else done.

Two processes on a fresh interface-local group, each opening the bus as a node does (bridge.bus: its own
echo dropped by the kernel): one sends A frames (a sensor set), the other answers with B after the last
(a command set), N times; the round trip's p50, mean and p90, with the receiver sleeping in the bus's
receive or polling it (``recv(0)`` and a yield, as ``bus.poll_us`` does). A lockstep tick can be no
faster than this plus the FMU, the law, the codec and the protection: the 2-link arm's tick is 5 + 2
frames (authenticated), the free-flyer's 16 + 7.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import time

import can

from bridge import bus as busmod


def _recv(bus: can.BusABC, poll: bool) -> can.Message | None:
    if not poll:
        return bus.recv(timeout=1.0)
    deadline = time.perf_counter() + 1.0
    while time.perf_counter() < deadline:
        msg = bus.recv(timeout=0.0)
        if msg is not None:
            return msg
        os.sched_yield()
    return None


def _frames(base: int, n: int) -> list[can.Message]:
    return [can.Message(arbitration_id=base + i, data=bytes(8), is_extended_id=False) for i in range(n)]


def _answerer(config: busmod.BusConfig, a: int, b: int, n: int, poll: bool, ready) -> None:
    bus = busmod.open_bus(config)
    ready.set()
    answer = _frames(0x200, b)
    for _ in range(n):
        got = 0
        while got < a:
            msg = _recv(bus, poll)
            if msg is None:
                bus.shutdown()
                return
            got += msg.arbitration_id < 0x200
        for m in answer:
            bus.send(m)
    bus.shutdown()


def round_trips(a: int, b: int, n: int, poll: bool) -> list[float]:
    config = busmod.resolve(busmod.BusConfig(interface="udp_multicast"))
    ready = mp.Event()
    peer = mp.Process(target=_answerer, args=(config, a, b, n, poll, ready))
    peer.start()
    bus = busmod.open_bus(config)
    ready.wait(30)
    time.sleep(0.2)
    ask, times = _frames(0x100, a), []
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            for m in ask:
                bus.send(m)
            got = 0
            while got < b:
                msg = _recv(bus, poll)
                if msg is None:
                    raise RuntimeError("no answer within 1 s")
                got += msg.arbitration_id >= 0x200
            times.append(time.perf_counter() - t0)
    finally:
        peer.join(10)
        bus.shutdown()
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    for a, b in ((1, 1), (5, 2), (16, 7)):
        for poll in (False, True):
            t = sorted(round_trips(a, b, args.n, poll))
            print(f"{a:2d} + {b} frames, {'polling ' if poll else 'sleeping'}: p50 {t[len(t) // 2] * 1e6:6.0f} µs, "
                  f"mean {statistics.mean(t) * 1e6:6.0f} µs, p90 {t[int(0.9 * len(t))] * 1e6:6.0f} µs")


if __name__ == "__main__":
    main()
