"""One node's end of the bus: send frames, receive the other side's frames checked (E2E) and decoded.

Counts what it sends and receives and, through its :class:`~bridge.e2e.E2EMonitor`, every frame it
rejects and why. A node takes only the other side's IDs (`accept_ids`): its own frames, which
``udp_multicast`` loops back, are skipped here. (Not with python-can's software filters: with a zero
timeout ``BusABC.recv`` gives up at the first frame that does not match, leaving the rest queued.)
"""

from __future__ import annotations

import time

import can

from bridge.codec import Codec, Decoded
from bridge.e2e import E2EMonitor
from bridge.impairments import FrameFaultRates, FrameFaults


class NodeStop(Exception):
    """Raised (from a signal handler) to stop a node cleanly: its log is flushed, marked partial."""


class Link:
    def __init__(self, bus: can.BusABC, codec: Codec, accept_ids: frozenset[int],
                 faults: FrameFaults | None = None):
        self.bus = bus
        self.codec = codec
        self.accept_ids = accept_ids
        self.faults = faults or FrameFaults(FrameFaultRates(), 0)
        self.monitor = E2EMonitor()
        self.tx = 0
        self.rx = 0
        self.last_rx_time = 0.0

    def send(self, messages: list[can.Message], inject: bool = True) -> None:
        """Sends the frames (through the fault injector, unless `inject` is False: heartbeats)."""
        if inject:
            messages = self.faults.apply(messages)
        for m in messages:
            self.bus.send(m)
        self.tx += len(messages)

    def receive(self, timeout: float) -> Decoded | None:
        """The next valid frame of ours within `timeout` s, or None. Invalid frames are counted, skipped."""
        deadline = time.perf_counter() + timeout
        while True:
            msg = self.bus.recv(timeout=max(0.0, deadline - time.perf_counter()))
            if msg is None:
                return None
            if msg.arbitration_id not in self.accept_ids or msg.is_error_frame or msg.is_remote_frame:
                continue
            self.rx += 1
            self.last_rx_time = time.perf_counter()
            if self.monitor.check(msg.arbitration_id, msg.data):
                return self.codec.decode(msg)

    def figures(self) -> dict:
        return {"frames_tx": self.tx, "frames_rx": self.rx, "e2e": self.monitor.figures(),
                "faults_injected": dict(self.faults.injected)}


HEARTBEAT_S = 0.1  # while waiting for the other node: a heartbeat every 100 ms


def await_peer(done, beat, poll, timeout: float, what: str) -> None:
    """Until `done()`: `beat()` every HEARTBEAT_S, `poll(wait)` in between (it handles what arrives);
    TimeoutError naming `what` after `timeout` seconds."""
    deadline = time.perf_counter() + timeout
    next_beat = 0.0
    while not done():
        now = time.perf_counter()
        if now > deadline:
            raise TimeoutError(f"no {what} within {timeout:g} s")
        if now >= next_beat:
            beat()
            next_beat = now + HEARTBEAT_S
        poll(0.02)
