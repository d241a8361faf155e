"""µs per frame through python-can's udp_multicast as a node opens it (``bridge.bus.open_bus``: its own echo dropped,
bridge.udpwire's send and receive): sending a frame, and receiving one that is queued (``bridge.rxguard.receive``
with timeout 0, as a node's link reads), classical and CAN FD (64 bytes). The transport's share of a node's
per-frame path, which ``bench/frame_cost.py`` leaves out (its bus takes and brings frames in memory).

Each round sends ``--frames`` frames (fewer than a socket's receive buffer holds), then reads them all back;
medians of ``--rounds`` rounds. Prints a line per format; asserts nothing (but that every frame arrives).

    python bench/udp_cost.py [--frames 150] [--rounds 31]

To compare with another revision's bridge/: extract it (``git archive REV bridge | tar -x -C DIR``) and run this
file from a directory other than the checkout with ``PYTHONPATH=DIR`` (the checkout's own directory would come
first on the path).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import can

from bridge import rxguard
from bridge.bus import BusConfig, open_bus, resolve


def measure(fd: bool, frames: int, rounds: int) -> tuple[float, float]:
    config = resolve(BusConfig(interface="udp_multicast"))
    a, b = open_bus(config), open_bus(config)
    try:
        msgs = [can.Message(arbitration_id=0x101 + k % 8, data=bytes([k % 256]) * (64 if fd else 8),
                            is_extended_id=False, is_fd=fd, bitrate_switch=fd) for k in range(frames)]
        counts = rxguard.new_counts()
        sends, receives = [], []
        for _ in range(rounds):
            t0 = time.perf_counter()
            for m in msgs:
                a.send(m)
            sends.append((time.perf_counter() - t0) / frames * 1e6)
            time.sleep(0.05)  # all of them queued
            got = 0
            t0 = time.perf_counter()
            while rxguard.receive(b, 0.0, counts, time.perf_counter) is not None:
                got += 1
            receives.append((time.perf_counter() - t0) / frames * 1e6)
            if got != frames:
                raise RuntimeError(f"{got} of {frames} frames arrived (the socket's buffer is smaller: --frames)")
        return statistics.median(sends), statistics.median(receives)
    finally:
        a.shutdown()
        b.shutdown()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--rounds", type=int, default=31)
    args = ap.parse_args()
    print(f"udp_multicast per frame, median of {args.rounds} × {args.frames}; load average {os.getloadavg()[0]:.2f}")
    for fd in (False, True):
        send, receive = measure(fd, args.frames, args.rounds)
        label = "CAN FD, 64 bytes" if fd else "classical, 8 bytes"
        print(f"{label:18}  send {send:6.2f} µs  receive {receive:6.2f} µs")


if __name__ == "__main__":
    main()
