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
counter) close together are a second sender (``sender_conflicts``: :class:`bridge.senders.SecondSender`).

With authentication (:mod:`bridge.secoc`, ``security``) the order is: repeat (of the last accepted frame,
or of the last verified authenticator) → length → E2E CRC → authentication (a protected frame is held
until its authenticator verifies) → enum values → E2E counter supervision → the node. What the node sends is secured
once, before the modelled bus (:attr:`last_sent` keeps the secured frames: a retransmission sends them
again byte for byte, so that the receiver recognises it as a repeat and not as a replay).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections import Counter, deque
from typing import NamedTuple

import can
import numpy as np

from bridge import rxguard
from bridge.codec import Codec, Decoded, _new_decoded
from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, NodeFault, NodeState
from bridge.e2e import plain_counter_mask
from bridge.framelog import FLAG_BRS, FLAG_FD, FrameRecords
from bridge.impairments import FrameFaultRates, FrameFaults
from bridge.loopback import echoes_own, kernel_drops
from bridge.poll import PollGovernor
from bridge.senders import SecondSender
from bridge.twins import TwinWatch

_STATES = frozenset(map(int, NodeState))
_FAULTS = frozenset(map(int, NodeFault))


class NodeStop(KeyboardInterrupt):
    """Raised (from a signal handler: SIGTERM) to stop a node cleanly: its log is flushed, marked partial. An
    interrupt, like Ctrl-C: no ``except Exception`` on the node's way swallows it."""


class StopSignal:
    """A node process's stop-signal handler (SIGTERM, SIGINT): :class:`NodeStop` is raised once, and only while the
    node runs. From the moment the node is ending (:meth:`ending`: its last heartbeats, its logs and figures being
    written) a SIGTERM is ignored, as is a second signal: the runner's SIGTERM arriving just as a node ends on its
    own (its peer has said it stopped) would otherwise cut its figures short; a node that does not end after that is
    the runner's to kill. Ctrl-C twice while it is ending (a node run by hand that hangs there) abandons it."""

    def __init__(self) -> None:
        self._armed = True
        self._interrupts = 0

    def arm(self) -> None:
        self._armed, self._interrupts = True, 0

    def ending(self) -> None:
        self._armed = False

    def __call__(self, signum, frame) -> None:
        if self._armed:
            self._armed = False
            raise NodeStop()
        if signum == signal.SIGINT:
            self._interrupts += 1
            if self._interrupts >= 2:
                raise NodeStop()  # abandoned: its logs may be cut short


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


_clock = time.perf_counter
# a receive returns (None) once it has read this many frames past its deadline without one to return (and the
# transport's guard as many malformed datagrams): a flood queued faster than the node reads it cannot hold the node;
# it goes back to its own work (its tick, its heartbeat) and reads on at its next receive. (Frames, not seconds: a
# node descheduled on a loaded machine reads on.)
RX_SLICE_FRAMES = rxguard.SLICE_FRAMES


class _Rx(NamedTuple):
    """What receiving a frame on one ID needs, resolved when the link is made."""

    length: int | None  # the DBC's (None: not one of the codec's messages)
    authenticator: bool  # a tag or authenticator frame of the peer's (bridge.secoc)
    protected: bool  # a frame held until its set's authenticator verifies (or its trailer does, CAN FD)
    status: bool  # the peer's heartbeat (its State and Fault checked)
    unauthenticated: bool  # a data frame without a MAC: watched for a second sender
    decoder: tuple | None  # (kind, index, decode) from the codec; None: not a data frame


class Link:
    def __init__(self, bus: can.BusABC | LossyBus, codec: Codec, accept_ids: frozenset[int],
                 faults: FrameFaults | None = None, records: FrameRecords | None = None, security=None,
                 poll: PollGovernor | None = None):
        self.bus = bus
        self.poll = poll or PollGovernor(0.0)  # how long a receive polls before it blocks (see _wait)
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
        self.receive_yields = 0  # receives that returned with frames still queued (RX_SLICE_FRAMES: a flood)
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
        self.second_sender = SecondSender(codec.protection)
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
        # per ID taken, what receiving a frame on it needs, resolved once (see _Rx)
        self._rx = {i: self._rx_of(i) for i in accept_ids}
        self._counter = codec.protection.counter
        self._mask = plain_counter_mask(codec.protection)  # (the counter inline, where it is E2E's)

    def _rx_of(self, ident: int) -> _Rx:
        sec = self.security
        authenticator = sec is not None and sec.verifier.is_authenticator(ident)
        return _Rx(self.codec.length(ident), authenticator,
                   not authenticator and sec is not None and sec.verifier.protects(ident), ident in self._status_ids,
                   ident in self._unauthenticated, self.codec.decoder(ident))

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
        seconds = self.costs.seconds
        add, bus_send, wall = self.records.add, self.bus.send, time.time
        watch, echoes = self.watch_twins, self._echoes
        t = _clock()
        for m in messages:
            # stamped before sending: a frame this one causes (the peer's answer) is stamped after it
            add(m, True, wall())
            if watch or echoes:
                data = bytes(m.data)
                if watch:
                    self.twins.sending(m.arbitration_id, data)
                if echoes:
                    self._remember(m.arbitration_id, data)
            now = _clock()
            seconds["record"] += now - t
            bus_send(m)
            t = _clock()
            seconds["send"] += t - now
        self.tx += len(messages)
        if retransmission:
            self.retransmitted += len(messages)
        return damaged

    def receive(self, timeout: float) -> Decoded | None:
        """The next valid frame of ours within `timeout` s, or None. Invalid frames are counted, skipped."""
        if self._ready:
            return self._ready.popleft()
        seconds = self.costs.seconds
        records, table, fd = self.records, self._rx, self._fd
        bus, counts, recv = self.bus, self.malformed, rxguard.receive
        t = _clock()
        deadline = t + timeout
        late = 0  # frames read past the deadline
        while True:
            if t > deadline:
                late += 1
                if late > RX_SLICE_FRAMES:  # a flood: what is still queued waits for the next receive
                    self.receive_yields += 1
                    return None
            msg = recv(bus, 0.0, counts, _clock)  # what is queued, else the poll and the wait (_wait)
            if msg is None:
                msg = self._wait(deadline)
            now = _clock()
            seconds["receive"] += now - t  # the wait for the peer included
            t = now
            if msg is None:
                return None
            ident = msg.arbitration_id
            rx = table.get(ident)
            # the DBC's IDs are standard ones: an extended frame with the same number is someone else's
            if rx is None or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame or \
                    msg.is_fd is not fd:
                records.skipped(msg)  # a third party's if on no ID of the run (recorded by one node, capped)
                self._unwanted(msg)
                t = _clock()
                continue
            self.rx += 1
            self.last_rx_time = t
            data = bytes(msg.data)
            stamp = msg.timestamp or time.time()
            flags = (FLAG_FD | FLAG_BRS if msg.bitrate_switch else FLAG_FD) if fd else 0  # (FrameRecords.received's)
            if self._last_accepted.get(ident) == data:
                records.pend(ident, data, stamp, flags)  # never vouched for: the first copy was
                seconds["record"] += _clock() - t
                self.repeats += 1
                decoded = self.codec.decode_payload(ident, data, stamp)
                return None if decoded is None else decoded._replace(repeat=True)
            if len(data) != rx.length:  # the DBC's length, authenticators too: checked before all else
                records.pend(ident, data, stamp, flags)
                self.malformed["authenticator_length" if rx.authenticator else "length"] += 1
                t = _clock()
                seconds["record"] += t - now
                continue
            if rx.authenticator or rx.protected:  # authenticated: held until its set verifies (bridge.secoc)
                records.pend(ident, data, stamp, flags)  # pending until it verifies (then vouched for), else capped
                now = _clock()
                seconds["record"] += now - t
                decoded = self._authenticated(ident, data, stamp, rx.authenticator, now)
                if decoded is not None:
                    return decoded
                t = _clock()
                continue
            # a frame that carries no MAC: to E2E as it is, and recorded as the peer's whatever E2E says (it is
            # vouched for once, and once more if E2E takes it)
            copies = records.take(ident, data, stamp, flags)
            now = _clock()
            seconds["record"] += now - t
            t = now
            ok = self._accepts(rx, ident, data)
            now = _clock()
            seconds["protection"] += now - t
            decoded = None
            if ok:
                if copies:
                    records.vouch(ident, data)
                self._last_accepted[ident] = data
                decoder = rx.decoder
                if decoder is not None:  # (Codec.decode_payload, inline)
                    values = decoder[2](data)
                    seconds["codec"] += _clock() - now
                    mask = self._mask
                    decoded = _new_decoded(Decoded, (
                        decoder[0], decoder[1], data[1] & mask if mask is not None else self._counter(data), values,
                        stamp, False))
            sec = self.security
            if sec is not None:
                self._settled(sec, ok)
            if decoded is not None:
                return decoded
            t = _clock()

    def _accepts(self, rx, ident: int, data: bytes) -> bool:
        """The checks after authentication: a heartbeat's enums, E2E (CRC and counter), and on a stream without a
        MAC the second-sender tripwire (the first of two stays: the second is refused, counted as a conflict)."""
        if rx.status and not self._valid(ident, data):
            return False
        ok = self.monitor.check(ident, data)
        if rx.unauthenticated and (ok or self._intact(ident, data)) and self.second_sender.conflicts_with(ident, data):
            self._warn_conflict(ident)
            return False
        return ok

    def _authenticated(self, ident: int, data: bytes, stamp: float, authenticator: bool,
                       t: float) -> Decoded | None:
        """A frame on an authenticated stream (a protected frame, a tag or an authenticator frame) after its
        length: the frames it releases (itself, or the set it completes) through the checks that come after
        authentication (bridge.secoc), queued; the first of them, or None."""
        sec = self.security
        assert sec is not None
        verifier = sec.verifier
        if authenticator:
            if verifier.is_recent(ident, data):  # an authenticator sent again unchanged
                released = verifier.again(ident, data)
                if not released:
                    self.repeats += 1
            else:
                released = verifier.authenticator(ident, data)
        elif not self.monitor.intact(ident, data):
            released = []
        elif sec.signer.streams.fd:
            released = [(ident, data)] if verifier.check_trailer(ident, data) else []
        else:
            released = verifier.hold(ident, data)
        if not released:
            return None
        seconds, table, mask = self.costs.seconds, self._rx, self._mask
        accepted = True
        for fid, payload in released:
            rx = table.get(fid) or self._rx_of(fid)
            if rx.status and not self._valid(fid, payload):
                accepted = False
                continue
            ok = self._accepts(rx, fid, payload)
            now = _clock()
            seconds["protection"] += now - t
            t = now
            if ok:
                self.records.vouch(fid, payload)
                self._last_accepted[fid] = payload
                t = _clock()
                seconds["record"] += t - now
                decoder = rx.decoder
                if decoder is not None:  # (Codec.decode_payload, inline)
                    values = decoder[2](payload)
                    now = _clock()
                    seconds["codec"] += now - t
                    t = now
                    self._ready.append(_new_decoded(Decoded, (
                        decoder[0], decoder[1], payload[1] & mask if mask is not None else self._counter(payload),
                        values, stamp, False)))
            else:
                accepted = False
        self._settled(sec, accepted)
        return self._ready.popleft() if self._ready else None

    def _settled(self, sec, accepted: bool) -> None:
        """A released set judged (`accepted`: E2E took all of it): the set's tag and authenticator frames
        (classical) vouched for — those of the set, never the frame that came last if it is none of them (a
        forged authenticator or a repeat that only had the set tried again) — the verifier told."""
        verifier = sec.verifier
        aux = verifier.released_aux
        if aux:
            for fid, payload in aux:
                self.records.vouch(fid, payload)
            verifier.released_aux = []
        verifier.judged(accepted)

    def _wait(self, deadline: float) -> can.Message | None:
        """The next message on the bus by `deadline` (perf_counter), or None, when none is queued (receive looks
        first): polled for up to the governor's time (bridge.poll: none while other tasks wait for a CPU; the CPU
        yielded between polls), then waited for. An answer that comes within the poll costs no wake-up of a
        sleeping process, which on a VM costs more than the answer."""
        bus, counts, clock = self.bus, self.malformed, _clock
        recv = rxguard.receive  # what the bus brings never raises: counted, skipped (bridge.rxguard)
        msg = None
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

    def figures(self) -> dict:
        sec = self.security
        auth = ({"auth": {**sec.verifier.figures(), "signed": sec.signer.signed}, "security": sec.describe()}
                if sec is not None else {"security": {"auth": "none"}})
        return {"frames_tx": self.tx, "frames_rx": self.rx, "e2e": self.monitor.figures(), **auth,
                "repeats_rx": self.repeats + (sec.verifier.held_repeats if sec is not None else 0),
                "receive_yields": self.receive_yields,
                "retransmitted_tx": self.retransmitted,
                "transport_discarded": getattr(self.bus, "discarded", 0), "poll": self.poll.figures(),
                "kernel_dropped_rx": kernel_drops(getattr(self.bus, "inner", self.bus)),
                "faults_injected": dict(self.faults.injected),
                "malformed_rx": dict(self.malformed), "malformed_rx_total": sum(self.malformed.values()),
                "foreign_frames": {f"{i:#x}": n for i, n in sorted(self.foreign.items())},
                "sender_conflicts": {f"{i:#x}": n for i, n in sorted(self.second_sender.conflicts.items())}}
