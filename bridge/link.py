"""One node's end of the bus: send frames, receive the other side's frames checked and decoded.

Counts what it sends and receives and, through its protection's supervisor (E2E: CRC, counter), every
frame it rejects and why. A node takes only the other side's IDs (`accept_ids`): its own frames, which
``udp_multicast`` loops back, are skipped here. (Not with python-can's software filters: with a zero
timeout ``BusABC.recv`` gives up at the first frame that does not match, leaving the rest queued.)

A frame byte-identical to the last one accepted on its ID is a *repeat* (a retransmission, or a
duplicate on the bus): it carries no new data, is not passed to the supervisor (it would count it as a
repeated counter) and is counted apart (``repeats``); the node still sees it, flagged, because a
repeated SYNC is the plant asking again (lockstep recovery, see plant_fmu.node). Every frame sent and
every frame of the peer's IDs received is recorded (:class:`~bridge.framelog.FrameRecords`).

With authentication (:mod:`bridge.secoc`, ``security``) the order is: repeat (of the last accepted frame,
or of the last verified authenticator) → length → E2E CRC → authentication (a protected frame is held
until its authenticator verifies) → E2E counter supervision → the node. What the node sends is secured
once, before the modelled bus (:attr:`last_sent` keeps the secured frames: a retransmission sends them
again byte for byte, so that the receiver recognises it as a repeat and not as a replay).
"""

from __future__ import annotations

import os
import time
from collections import deque

import can
import numpy as np

from bridge.codec import Codec, Decoded
from bridge.framelog import FrameRecords
from bridge.impairments import FrameFaultRates, FrameFaults
from bridge.loopback import kernel_drops
from bridge.poll import PollGovernor


class NodeStop(KeyboardInterrupt):
    """Raised (from a signal handler: SIGTERM) to stop a node cleanly: its log is flushed, marked partial. An
    interrupt, like Ctrl-C: no ``except Exception`` on the node's way swallows it."""


class LossyBus:
    """Wraps a bus and discards a seeded share of what it receives: datagrams lost below the codec, as
    an overloaded transport loses them (``bus.rx_loss``; for testing the lockstep recovery)."""

    def __init__(self, bus: can.BusABC, share: float, seed: int):
        self.inner, self.share = bus, share
        self._rng = np.random.default_rng(seed)
        self.discarded = 0

    def send(self, msg: can.Message) -> None:
        self.inner.send(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        deadline = None if timeout is None else time.perf_counter() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.perf_counter())
            msg = self.inner.recv(timeout=left)
            if msg is None or self._rng.random() >= self.share:
                return msg
            self.discarded += 1

    def shutdown(self) -> None:
        self.inner.shutdown()


class Link:
    def __init__(self, bus: can.BusABC | LossyBus, codec: Codec, accept_ids: frozenset[int],
                 faults: FrameFaults | None = None, records: FrameRecords | None = None, security=None,
                 poll: PollGovernor | None = None):
        self.bus = bus
        self.poll = poll or PollGovernor(0.0)  # how long a receive polls before it blocks (see _next)
        self.security = security  # bridge.secoc.Security, or None (no authentication)
        self.last_sent: list[can.Message] = []  # the last frames sent, secured, before the modelled bus
        self._ready: deque[Decoded] = deque()
        self.codec = codec
        self.accept_ids = accept_ids
        self.faults = faults or FrameFaults(FrameFaultRates(), 0)
        self.monitor = codec.protection.supervisor()
        self.costs = codec.costs
        self.records = records or FrameRecords()
        self.tx = 0
        self.rx = 0
        self.repeats = 0
        self.retransmitted = 0
        self.last_rx_time = 0.0
        self._last_accepted: dict[int, bytes] = {}
        # while watch_twins is set (the start-up handshake): frames of our own IDs that we did not send
        # mean another node of our role is on this bus (udp_multicast loops our own back: those we sent)
        self.watch_twins = False
        self.twin_seen = False
        self._sent_recently: deque[tuple[int, bytes]] = deque(maxlen=256)

    def send(self, messages: list[can.Message], inject: bool = True, retransmission: bool = False) -> bool:
        """Sends the frames (through the fault injector unless `inject` is False: heartbeats and
        retransmissions, whose originals already met the modelled bus). True if the injector dropped or
        corrupted one of them."""
        damaged = False
        if self.security is not None and not retransmission:
            messages = self.security.signer.secure(messages)
        if not retransmission:
            self.last_sent = messages
        if inject:
            messages = self.faults.apply(messages)
            damaged = self.faults.last_damaged
        else:
            messages = self.faults.drop_silenced(messages)  # a bus-off node sends nothing at all
        costs = self.costs
        for m in messages:
            # stamped before sending: a frame this one causes (the peer's answer) is stamped after it
            t = time.perf_counter()
            self.records.add(m, tx=True, timestamp=time.time())
            if self.watch_twins:
                self._sent_recently.append((m.arbitration_id, bytes(m.data)))
            t = costs.add("record", t)
            self.bus.send(m)
            costs.add("send", t)
        self.tx += len(messages)
        if retransmission:
            self.retransmitted += len(messages)
        return damaged

    def receive(self, timeout: float) -> Decoded | None:
        """The next valid frame of ours within `timeout` s, or None. Invalid frames are counted, skipped."""
        if self._ready:
            return self._ready.popleft()
        costs = self.costs
        deadline = time.perf_counter() + timeout
        while True:
            t = time.perf_counter()
            msg = self._next(deadline)
            t = costs.add("receive", t)  # the wait for the peer included
            if msg is None:
                return None
            ident = msg.arbitration_id
            # the DBC's IDs are standard ones: an extended frame with the same number is someone else's
            if ident not in self.accept_ids or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
                self.records.skipped(msg)  # a third party's if on no ID of the run (recorded by one node, capped)
                if self.watch_twins and not msg.is_extended_id and ident in self.codec.kinds_of_ids() and \
                        (ident, bytes(msg.data)) not in self._sent_recently:
                    self.twin_seen = True
                continue
            self.rx += 1
            self.last_rx_time = time.perf_counter()
            data = bytes(msg.data)
            stamp = msg.timestamp or time.time()
            self.records.received(msg, stamp)  # pending until it verifies (then vouched for), else capped
            t = costs.add("record", t)
            if self._last_accepted.get(ident) == data:
                self.repeats += 1
                decoded = self.codec.decode_payload(ident, data, stamp)
                return None if decoded is None else Decoded(decoded.kind, decoded.index, decoded.counter,
                                                            decoded.values, decoded.timestamp, repeat=True)
            released = self._admit(ident, data)
            accepted = True
            for fid, payload in released:
                ok = self.monitor.check(fid, payload)
                t = costs.add("protection", t)
                if ok:
                    self.records.vouch(fid, payload)
                    self._last_accepted[fid] = payload
                    decoded = self.codec.decode_payload(fid, payload, stamp)
                    if decoded is not None:
                        self._ready.append(decoded)
                else:
                    accepted = False
            if released:
                self.records.vouch(ident, data)  # the frame that completed a verified set: its authenticator
            if released and self.security is not None:
                self.security.verifier.judged(accepted)
            if self._ready:
                return self._ready.popleft()

    def _next(self, deadline: float) -> can.Message | None:
        """The next message on the bus by `deadline` (perf_counter), or None: polled for up to the governor's
        time (bridge.poll: none while other tasks wait for a CPU; the CPU yielded between polls), then waited
        for. An answer that comes within the poll costs no wake-up of a sleeping process, which on a VM costs
        more than the answer."""
        bus = self.bus
        msg = bus.recv(timeout=0.0)
        now = time.perf_counter()
        until = min(deadline, now + self.poll.poll_s())
        while msg is None and now < until:
            os.sched_yield()
            msg = bus.recv(timeout=0.0)
            now = time.perf_counter()
        if msg is None and now < deadline:
            msg = bus.recv(timeout=deadline - now)
        return msg

    def _admit(self, ident: int, data: bytes) -> list[tuple[int, bytes]]:
        """The frames (ID, payload) this one lets through to E2E's counter supervision: itself, a set it
        completes (authentication), or none (rejected and counted, or held)."""
        sec = self.security
        if sec is not None and sec.verifier.is_authenticator(ident):
            if sec.verifier.is_recent(ident, data):  # an authenticator sent again unchanged
                again = sec.verifier.again(ident, data)
                if not again:
                    self.repeats += 1
                return again
            return sec.verifier.authenticator(ident, data)
        if len(data) != self.codec.length(ident):
            self.monitor.reject("invalid")
            return []
        if sec is None or not sec.verifier.protects(ident):
            return [(ident, data)]
        if not self.monitor.intact(ident, data):
            return []
        if sec.signer.streams.fd:
            return [(ident, data)] if sec.verifier.check_trailer(ident, data) else []
        return sec.verifier.hold(ident, data)

    def figures(self) -> dict:
        sec = self.security
        auth = ({"auth": {**sec.verifier.figures(), "signed": sec.signer.signed}, "security": sec.describe()}
                if sec is not None else {"security": {"auth": "none"}})
        return {"frames_tx": self.tx, "frames_rx": self.rx, "e2e": self.monitor.figures(), **auth,
                "repeats_rx": self.repeats + (sec.verifier.held_repeats if sec is not None else 0),
                "retransmitted_tx": self.retransmitted,
                "transport_discarded": getattr(self.bus, "discarded", 0), "poll": self.poll.figures(),
                "kernel_dropped_rx": kernel_drops(getattr(self.bus, "inner", self.bus)),
                "faults_injected": dict(self.faults.injected)}
