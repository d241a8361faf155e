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

Nothing the bus brings makes a receive raise (:mod:`bridge.rxguard`): what is no frame of ours in the form
ours take (undecodable datagrams, bad fields; on one of our IDs an extended, remote, error or wrong-format
frame, a wrong length, a heartbeat State or Fault outside its enum) is counted by reason (``malformed_rx``) and
skipped. A frame on one of this node's own IDs that it did not send is counted (``foreign_frames``, by ID)
and skipped; at start-up (``watch_twins``) one that verifies under our key as a heartbeat we never sent is a
twin (:mod:`bridge.twins`). On a stream that is not authenticated, two different frames with one (ID,
counter) close together are a second sender (``sender_conflicts``: :class:`bridge.rxguard.SecondSender`).

With authentication (:mod:`bridge.secoc`, ``security``) the order is: repeat (of the last accepted frame,
or of the last verified authenticator) → length → E2E CRC → authentication (a protected frame is held
until its authenticator verifies) → enum values → E2E counter supervision → the node. What the node sends is secured
once, before the modelled bus (:attr:`last_sent` keeps the secured frames: a retransmission sends them
again byte for byte, so that the receiver recognises it as a repeat and not as a replay).
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter, deque

import can
import numpy as np

from bridge import rxguard
from bridge.codec import Codec, Decoded
from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, NodeFault, NodeState
from bridge.framelog import FrameRecords
from bridge.impairments import FrameFaultRates, FrameFaults
from bridge.loopback import echoes_own, kernel_drops
from bridge.poll import PollGovernor
from bridge.twins import TwinWatch

_STATES = frozenset(map(int, NodeState))
_FAULTS = frozenset(map(int, NodeFault))


class NodeStop(KeyboardInterrupt):
    """Raised (from a signal handler: SIGTERM) to stop a node cleanly: its log is flushed, marked partial. An
    interrupt, like Ctrl-C: no ``except Exception`` on the node's way swallows it."""


class StopSignal:
    """A node process's stop-signal handler (SIGTERM; SIGINT when it runs alone): :class:`NodeStop` is raised
    once, and only while the node runs. From the moment the node is ending (:meth:`ending`: its last heartbeats,
    its logs and figures being written) a stop signal is ignored, as is a second one: the runner's SIGTERM
    arriving just as a node ends on its own (its peer has said it stopped) would otherwise cut its figures short.
    A node that does not end after that is the runner's to kill."""

    def __init__(self) -> None:
        self._armed = True

    def arm(self) -> None:
        self._armed = True

    def ending(self) -> None:
        self._armed = False

    def __call__(self, signum, frame) -> None:
        if self._armed:
            self._armed = False
            raise NodeStop()


STOP_SIGNAL = StopSignal()  # the process's one handler (a process runs one node; threads get no signals)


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
        self._fd = codec.layout.fd  # every frame of ours has the bus's format
        ours = codec.plant_ids | codec.ctrl_ids
        self._ours = ours
        self.own_ids = ours - accept_ids  # what this node sends
        self.malformed = rxguard.new_counts()  # by reason (bridge.rxguard)
        self.foreign: Counter[int] = Counter()  # frames on our own IDs that we did not send, by ID
        self._status_ids = accept_ids & {ID_PLANT_STATUS, ID_CTRL_STATUS}
        # the peer's frames that carry no MAC: watched for a second sender
        unauthenticated = accept_ids if security is None else frozenset(
            i for i in accept_ids if not security.verifier.protects(i) and not security.verifier.is_authenticator(i))
        self._unauthenticated = frozenset(i for i in unauthenticated if codec.kind(i) is not None)
        self.second_sender = rxguard.SecondSender(codec.protection)
        self._warned_conflict = False
        # while watch_twins is set (the start-up handshake): a heartbeat on our own status stream that verifies
        # under our key and that we never sent means another node of our role is on this bus (bridge.twins)
        self.watch_twins = False
        self.twin_seen = False
        own_status = next((i for i in (ID_PLANT_STATUS, ID_CTRL_STATUS) if i in self.own_ids), None)
        self.twins = TwinWatch(security, codec, own_status)
        # a udp_multicast bus whose own frames could not be filtered out (bridge.loopback) hands them back: those
        # are told from foreign ones by what was sent recently
        self._echoes = echoes_own(bus)
        self._sent_recently: deque[tuple[int, bytes]] = deque(maxlen=512)
        self._sent_counts: Counter[tuple[int, bytes]] = Counter()

    def send(self, messages: list[can.Message], inject: bool = True, retransmission: bool = False,
             tick: int | None = None) -> bool:
        """Sends the frames (through the fault injector unless `inject` is False: heartbeats and
        retransmissions, whose originals already met the modelled bus). True if the injector dropped or
        corrupted one of them. `tick`: the tick the frames belong to (their freshness, bridge.secoc)."""
        damaged = False
        if self.security is not None and not retransmission:
            messages = self.security.signer.secure(messages, tick)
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
                self.twins.sending(m.arbitration_id, bytes(m.data))
            if self._echoes:
                self._remember(m.arbitration_id, bytes(m.data))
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
            if ident not in self.accept_ids or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame or \
                    msg.is_fd is not self._fd:
                self.records.skipped(msg)  # a third party's if on no ID of the run (recorded by one node, capped)
                self._unwanted(msg)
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
                if fid in self._status_ids and not self._valid(fid, payload):
                    accepted = False
                    continue
                ok = self.monitor.check(fid, payload)
                if fid in self._unauthenticated and (ok or self._intact(fid, payload)) and \
                        self.second_sender.conflicts_with(fid, payload):
                    self._warn_conflict(fid)
                    ok = False  # the first of the two stays: this one is refused (counted as a conflict)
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
                self.records.vouch(ident, data)  # the frame that completed a verified set
                if self.security is not None:  # and the set's tag and authenticator frames (classical)
                    for fid, payload in self.security.verifier.released_aux:
                        if (fid, payload) != (ident, data):  # (once: a second would take another copy)
                            self.records.vouch(fid, payload)
                    self.security.verifier.released_aux = []
            if released and self.security is not None:
                self.security.verifier.judged(accepted)
            if self._ready:
                return self._ready.popleft()

    def _next(self, deadline: float) -> can.Message | None:
        """The next message on the bus by `deadline` (perf_counter), or None: polled for up to the governor's
        time (bridge.poll: none while other tasks wait for a CPU; the CPU yielded between polls), then waited
        for. An answer that comes within the poll costs no wake-up of a sleeping process, which on a VM costs
        more than the answer."""
        bus, counts, clock = self.bus, self.malformed, time.perf_counter
        recv = rxguard.receive  # what the bus brings never raises: counted, skipped (bridge.rxguard)
        msg = recv(bus, 0.0, counts, clock)
        now = clock()
        until = min(deadline, now + self.poll.poll_s())
        while msg is None and now < until:
            os.sched_yield()
            msg = recv(bus, 0.0, counts, clock)
            now = clock()
        if msg is None and now < deadline:
            msg = recv(bus, deadline - now, counts, clock)
        return msg

    def _unwanted(self, msg: can.Message) -> None:
        """A frame that is not one of the peer's in the form the peer sends them: counted if it is on one of our IDs
        (a malformation, by reason, or a foreign frame on our own IDs), else (another node's traffic) skipped."""
        counts = self.malformed
        if msg.is_error_frame:
            counts["error_frame"] += 1
            return
        ident = msg.arbitration_id
        if ident not in self._ours:
            return
        if msg.is_extended_id:
            counts["extended_id"] += 1
        elif msg.is_remote_frame:
            counts["remote_frame"] += 1
        elif msg.is_fd is not self._fd:
            counts["fd_on_classical" if msg.is_fd else "classical_on_fd"] += 1
        else:  # a frame on one of our own IDs
            data = bytes(msg.data)
            if self._echoes and self._forget((ident, data)):
                return  # our own, handed back
            self.foreign[ident] += 1
            if self.watch_twins and self.twins.is_twin(ident, data):
                self.twin_seen = True

    def _remember(self, ident: int, data: bytes) -> None:
        key = (ident, data)
        if len(self._sent_recently) == self._sent_recently.maxlen:
            old = self._sent_recently[0]
            self._sent_counts[old] -= 1
            if self._sent_counts[old] <= 0:
                del self._sent_counts[old]
        self._sent_recently.append(key)
        self._sent_counts[key] += 1

    def _forget(self, key: tuple[int, bytes]) -> bool:
        """True if `key` is a frame this node sent recently (and one copy of it is then taken as its echo)."""
        if self._sent_counts.get(key, 0) <= 0:
            return False
        self._sent_counts[key] -= 1
        return True

    def _valid(self, fid: int, payload: bytes) -> bool:
        """A heartbeat's State and Fault are values of their enums (counted as malformed if not)."""
        decoded = self.codec.decode_payload(fid, payload, 0.0)
        if decoded is None or (int(decoded.values["State"]) in _STATES and int(decoded.values["Fault"]) in _FAULTS):
            return True
        self.malformed["bad_enum"] += 1
        return False

    def _intact(self, fid: int, payload: bytes) -> bool:
        """The frame's protection (CRC) is right, without counting (its counter check refused it already)."""
        p = self.codec.protection
        return len(payload) >= 2 and p.protect(fid, payload, p.counter(payload)) == payload

    def _warn_conflict(self, fid: int) -> None:
        if not self._warned_conflict:
            self._warned_conflict = True
            print(f"mtjsim: warning: a second sender on ID {fid:#x}: two different frames with one counter, on a "
                  "stream that carries no MAC (security.scope / security.auth); the run is marked under attack",
                  file=sys.stderr, flush=True)

    def authenticated(self, frame_id: int) -> bool:
        """Frames on `frame_id` verify under the key (a third party cannot forge them)."""
        return self.security is not None and self.security.verifier.protects(frame_id)

    def _admit(self, ident: int, data: bytes) -> list[tuple[int, bytes]]:
        """The frames (ID, payload) this one lets through to E2E's counter supervision: itself, a set it
        completes (authentication), or none (rejected and counted, or held)."""
        sec = self.security
        authenticator = sec is not None and sec.verifier.is_authenticator(ident)
        if len(data) != self.codec.length(ident):  # the DBC's length, authenticators too: checked before all else
            self.malformed["authenticator_length" if authenticator else "length"] += 1
            return []
        if authenticator:
            if sec.verifier.is_recent(ident, data):  # an authenticator sent again unchanged
                again = sec.verifier.again(ident, data)
                if not again:
                    self.repeats += 1
                return again
            return sec.verifier.authenticator(ident, data)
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
                "faults_injected": dict(self.faults.injected),
                "malformed_rx": dict(self.malformed), "malformed_rx_total": sum(self.malformed.values()),
                "foreign_frames": {f"{i:#x}": n for i, n in sorted(self.foreign.items())},
                "sender_conflicts": {f"{i:#x}": n for i, n in sorted(self.second_sender.conflicts.items())}}
