"""A hostile third node on the bus, as its own process: ``python adversary.py ATTACK SCENARIO INTERFACE CHANNEL PORT
N RESULT`` (or forked from a test: :func:`launch`).

Each attack class is one function registered in :data:`ATTACKS` (``@attack("name")``) that gets a
:class:`Rogue`: the bus, the run's codec, a seeded RNG, what the genuine nodes sent so far (their
frames, the newest tick of SYNC seen) and ``sent``, the counts of what it sent by kind, which the process
writes as JSON to RESULT at the end. The rogue's own frames are tagged with channel "rogue" on
udp_multicast (which loops them back) so that it skips its own echoes. Tests start one beside a run with
:func:`beside` and read what it sent with :func:`finish`.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from bridge import secoc
from bridge.bus import fresh_multicast
from bridge.dbc import ID_SYNC, NodeFault, NodeState
from mtjsim.engine import plan as assembly
from mtjsim.engine.fork import Forked, can_fork, fork_call
from mtjsim.engine.plan import load_scenario

ATTACKS: dict[str, Callable[[Rogue], None]] = {}
RUN_OVER_S = 5.0  # no SYNC for this long after the run started: it is over
READY = "rogue ready"  # what a rogue says (stderr) once its bus is open


def attack(name: str):
    def register(fn: Callable[[Rogue], None]) -> Callable[[Rogue], None]:
        ATTACKS[name] = fn
        return fn
    return register


@dataclass
class Rogue:
    bus: can.BusABC
    codec: object  # bridge.codec.Codec of the run's scenario
    interface: str
    channel: str
    port: int
    n: int
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(99))
    sent: Counter = field(default_factory=Counter)
    tick: int = -1  # the newest tick a genuine SYNC carried
    captured: list[tuple[int, can.Message]] = field(default_factory=list)  # (tick seen, genuine frame)
    deadline: float = field(default_factory=lambda: time.monotonic() + 600)
    _last_sync: float = field(default_factory=time.monotonic)

    @property
    def udp(self) -> bool:
        return self.interface == "udp_multicast"

    def send(self, msg: can.Message, kind: str) -> None:
        if self.udp:
            msg.channel = "rogue"
        self.bus.send(msg)
        self.sent[kind] += 1

    def listen(self, timeout: float = 0.5) -> list[can.Message]:
        """The genuine frames queued now (waiting up to `timeout` for the first), captured; the tick updated."""
        new = []
        msg = self.bus.recv(timeout)
        while msg is not None:
            if msg.channel != "rogue":
                new.append(msg)
                self.captured.append((self.tick, msg))
                if msg.arbitration_id == ID_SYNC and len(msg.data) == 8:
                    self.tick = max(self.tick, int(self.codec.sync_msg.decode(bytes(msg.data))["Tick"]))
                    self._last_sync = time.monotonic()
            msg = self.bus.recv(0.0)
        del self.captured[:-8000]
        return new

    def running(self) -> bool:
        """The run has not ended (nor the rogue's own time limit passed)."""
        if time.monotonic() > self.deadline:
            return False
        return self.tick < 0 or time.monotonic() - self._last_sync <= RUN_OVER_S


FORGED_PER_TICK = 20
REPLAYS_PER_TICK = 20
REPLAY_AGE = 20  # ticks
START_AFTER = 20  # ticks of the run before the attack starts (authentic frames to capture)
CATCH_UP_TICKS = 4  # at most this many ticks' worth of frames in one burst


@attack("forge_replay")
def forge_replay(r: Rogue) -> None:
    """For every SYNC(n) seen: forged command frames to the plant with a valid E2E profile 2 protection (the
    right CRC and the counter the plant expects for tick n) and made-up torques (nobody can compute their MAC
    without the key); replays of authentic frames captured earlier in the run (both nodes' per-tick frames and
    their authenticators, at least REPLAY_AGE ticks old, so never a copy of the newest accepted one; each once,
    so that every copy is a frame of its own to count); FORGED_PER_TICK and REPLAYS_PER_TICK at a time (on the
    newest tick seen: a burst the receivers' sockets hold), until N of each are sent."""
    codec, n = r.codec, r.n
    for kind in ("forged", "replayed", "replayed_authenticators", "replayed_frames", "replayed_to_plant",
                 "replayed_to_controller"):
        r.sent[kind] += 0
    auth_ids = set(secoc.AUTH_IDS)
    # the per-tick frames and their authenticators; not the heartbeats nor their tag and authenticator frames (one
    # every 10 ticks: 20 ticks back is among the last 8 a stream verified, where a byte-identical copy counts as a
    # repeat, not a rejection; and those of the start-up, sent before the peer listened, are in no node's log)
    data_ids = (codec.plant_ids | codec.ctrl_ids) - {0x700, 0x701, secoc.ID_AUTH_PLANT_STATUS,
                                                      secoc.ID_AUTH_CTRL_STATUS, *secoc.STATUS_TAG_IDS}
    acted = -1
    replayed: set[tuple[int, bytes]] = set()
    while (r.sent["forged"] < n or r.sent["replayed"] < n) and r.running():
        r.listen()  # everything queued: act on the newest tick only
        if r.tick < START_AFTER or r.tick == acted:
            continue
        # a rogue that fell behind the run (a loaded host) catches up, a few ticks' worth at a time: what it
        # sends in all depends on the run's length, not on how the two were scheduled
        behind = 1 if acted < 0 else min(r.tick - acted, CATCH_UP_TICKS)
        acted = r.tick
        for _ in range(min(FORGED_PER_TICK * behind, n - r.sent["forged"])):
            tau = r.rng.uniform(-50, 50, codec.layout.nv)
            r.send(codec.commands(r.tick, tau)[0], "forged")  # valid E2E: CRC and the counter tick n carries
        old = [m for t, m in r.captured if t <= r.tick - REPLAY_AGE and m.arbitration_id in data_ids
               and (m.arbitration_id, bytes(m.data)) not in replayed]
        for _ in range(min(REPLAYS_PER_TICK * behind, n - r.sent["replayed"], len(old))):
            m = old.pop(int(r.rng.integers(len(old))))
            if (m.arbitration_id, bytes(m.data)) in replayed:  # each authentic frame replayed once
                continue
            replayed.add((m.arbitration_id, bytes(m.data)))
            r.send(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False,
                               is_fd=m.is_fd, bitrate_switch=m.bitrate_switch), "replayed")
            r.sent["replayed_authenticators" if m.arbitration_id in auth_ids else "replayed_frames"] += 1
            r.sent["replayed_to_plant" if m.arbitration_id in codec.ctrl_ids else "replayed_to_controller"] += 1


# -- burying, flooding with replays, an old set as a new one (the verifier: bridge/secoc.py) --------------

BURY_STALE_S = 0.05  # a SYNC received longer ago than this is not acted on
BURY_COPIES = 8  # forged SENSOR_k frames per counter value (a valid CRC each)
FLOOD_FPS = 3000.0  # replay_flood: frames per second


def _forged_sensors(r: Rogue, tick: int) -> list[can.Message]:
    codec = r.codec
    q = r.rng.uniform(-1.0, 1.0, codec.layout.nq)
    qd = r.rng.uniform(-1.0, 1.0, codec.layout.nv)
    return codec.sensors(tick, q, qd)  # valid E2E: the CRC and the counter of `tick`


@attack("bury")
def bury(r: Rogue) -> None:
    """Forged SENSOR_k frames with a valid CRC for every counter value, and for every genuine SYNC(n), the moment
    it is seen, one forged SYNC (a valid CRC and n's counter, another tick: n + 16·k) and BURY_COPIES forged
    sensor sets with n's counter: they reach the receiver around the genuine set (before its authenticator, when
    the rogue is quick enough), so that it holds forged candidates for every frame of the set, the newest SYNC
    a forged one. Until N frames are sent."""
    codec, n = r.codec, r.n
    for kind in ("forged_sync", "forged_sensor"):
        r.sent[kind] += 0
    modulus = codec.protection.counter_modulus
    # made in advance, per counter value: sending them is then all the rogue does when a SYNC comes
    sensors = {c: [m for _ in range(BURY_COPIES) for m in _forged_sensors(r, c)] for c in range(modulus)}
    acted = -1
    while sum(r.sent.values()) < n and r.running():
        msg = r.bus.recv(0.2)
        if msg is None or msg.channel == "rogue":
            continue
        if msg.arbitration_id != ID_SYNC or len(msg.data) != 8:
            continue
        tick = int(codec.sync_msg.decode(bytes(msg.data))["Tick"])
        r.tick, r._last_sync = max(r.tick, tick), time.monotonic()
        if tick == acted or time.time() - msg.timestamp > BURY_STALE_S:
            continue  # (a SYNC read late: the rogue is behind the run, on a loaded host; it catches up rather than
            # send for ticks long gone, maybe after the run ended, where no node could count them)
        acted = tick
        r.send(codec.sync(tick + modulus * int(r.rng.integers(1, 1000))), "forged_sync")
        for m in sensors[tick % modulus]:
            r.send(m, "forged_sensor")


@attack("replay_flood")
def replay_flood(r: Rogue) -> None:
    """Every genuine frame captured so far replayed, at FLOOD_FPS frames per second (the newest captures first,
    cycling through what was captured), until N frames are sent or the run ends."""
    r.sent["replayed"] += 0
    start = time.monotonic()
    i = 0
    while r.sent["replayed"] < r.n and r.running():
        r.listen(0.0)
        if len(r.captured) < 50:
            time.sleep(0.01)
            continue
        due = int((time.monotonic() - start) * FLOOD_FPS) - r.sent["replayed"]
        for _ in range(min(due, r.n - r.sent["replayed"], 200)):
            _, m = r.captured[-1 - i % len(r.captured)]
            i += 1
            r.send(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False,
                               is_fd=m.is_fd, bitrate_switch=m.bitrate_switch), "replayed")
        time.sleep(0.002)


OLD_SET_AGE = 16  # ticks: the set replayed carries the counter of the tick it is replayed at


@attack("old_set")
def old_set(r: Rogue) -> None:
    """Right after each genuine SYNC(n): the controller's command set of tick n − OLD_SET_AGE (its frames as they
    went on the bus, authenticator frames included), the same counter as tick n's. A set the plant received is
    then a replay; one it never received (lost on its way: ``bus.rx_loss``) is authentic and unseen. Until N
    sets are sent."""
    codec = r.codec
    statuses = {0x700, 0x701, secoc.ID_AUTH_PLANT_STATUS, secoc.ID_AUTH_CTRL_STATUS,
                *secoc.STATUS_TAG_IDS}
    command_ids = set(codec.ctrl_ids) - statuses
    by_tick: dict[int, list[can.Message]] = {}
    r.sent["old_sets"] += 0
    acted = -1
    while r.sent["old_sets"] < r.n and r.running():
        new = r.listen(0.05)
        for t, m in r.captured[len(r.captured) - len(new):]:  # each with the tick it was seen at
            if m.arbitration_id in command_ids and t >= 0:
                by_tick.setdefault(t, []).append(m)
        if r.tick == acted or r.tick < 0:
            continue
        # every tick since the last one acted on: a rogue that runs late (the VM's emulation) sees several SYNCs at
        # once, and acting on the newest alone it found the set of 16 ticks before 4 times in 400 ticks
        for tick in range(max(acted + 1, r.tick - OLD_SET_AGE + 1), r.tick + 1):
            old = by_tick.get(tick - OLD_SET_AGE)
            if old:
                for m in old:
                    r.send(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False,
                                       is_fd=m.is_fd, bitrate_switch=m.bitrate_switch), "old_set_frames")
                r.sent["old_sets"] += 1
        acted = r.tick
        for t in [t for t in by_tick if t < r.tick - 2 * OLD_SET_AGE]:
            del by_tick[t]


# -- the hostile receive path (issue 22: items 1, 3, 4) ---------------------------------------------------
# Each attack keeps the counts of what it sent by kind (every kind present, 0 if none went out) so that a
# test can name what each node must have refused.

def _per_tick(r: Rogue, kinds: tuple[str, ...], act: Callable[[int], None], start_after: int = 5,
              until: Callable[[], bool] | None = None) -> None:
    """Calls act(tick) once for each new tick the run shows (from `start_after` on) until each kind was sent
    `n` times (or `until()`), or the run ended."""
    for kind in kinds:
        r.sent[kind] += 0
    acted = -1
    while r.running() and not (until() if until is not None else all(r.sent[k] >= r.n for k in kinds)):
        r.listen(0.05)
        if r.tick < start_after or r.tick == acted:
            continue
        acted = r.tick
        act(r.tick)


def _datagrams(r: Rogue | None) -> list[tuple[str, bytes]]:
    """Datagrams that are no python-can message, or a message with a field python-can or a node must refuse (one
    batch: what a test may find missing when it came as the nodes ended)."""
    import msgpack

    rng = r.rng if r is not None else np.random.default_rng(0)

    def packed(**fields) -> bytes:
        base = {"timestamp": 0.0, "arbitration_id": ID_SYNC, "is_extended_id": False, "is_remote_frame": False,
                "is_error_frame": False, "channel": "rogue", "dlc": 8, "data": bytes(8), "is_fd": False,
                "bitrate_switch": False, "error_state_indicator": False}
        base.update(fields)
        return msgpack.packb(base, use_bin_type=True)

    return [("garbage", b"\x01\x02"),
            ("garbage", b""),
            ("garbage", bytes(rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8))),
            ("not_a_message", msgpack.packb([1, 2, 3])),
            ("not_a_message", msgpack.packb({1: 2})),
            ("bad_field", packed(dlc=99)),  # python-can refuses it (dlc > 8): CanOperationError before the fix
            ("bad_field", packed(arbitration_id="0x80")),
            ("bad_field", packed(data="text")),
            ("bad_field", packed(unknown_field=1)),
            ("bad_field", packed(arbitration_id=float(ID_SYNC))),  # passes python-can's check: a float ID
            ("bad_field", packed(data=[300])),
            ("bad_field", packed(arbitration_id=0x7FF + 1)),
            ("bad_field", packed(is_remote_frame=True, is_error_frame=True, data=b""))]


class _Deaf:
    """The rogue's own bus, skipping the datagrams it sends itself (python-can's recv raises on each)."""

    def __init__(self, bus: can.BusABC):
        self.inner, self.skipped = bus, Counter()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        from bridge import rxguard

        return rxguard.receive(self.inner, timeout or 0.0, self.skipped, time.monotonic)

    def send(self, msg: can.Message) -> None:
        self.inner.send(msg)


@attack("malformed_datagrams")
def malformed_datagrams(r: Rogue) -> None:
    """UDP datagrams to the run's group and port that are no CAN frame (garbage bytes, msgpack that is no
    message, a message with a bad field), each kind once per tick the run shows, until N datagrams of each
    kind."""
    import socket
    import struct

    assert r.udp, "malformed datagrams are udp_multicast's"
    r.bus = _Deaf(r.bus)
    sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, struct.pack("@I", 1))

    def act(_tick: int) -> None:
        for kind, data in _datagrams(r):
            if r.sent[kind] < r.n:
                sock.sendto(data, (r.channel, r.port))
                r.sent[kind] += 1
                r.sent["datagrams"] += 1

    try:
        _per_tick(r, ("garbage", "not_a_message", "bad_field"), act)
    finally:
        sock.close()


MALFORMED_FRAMES = ("bad_length", "short_authenticator", "extended_id", "remote_frame", "error_frame", "fd_frame")


@attack("malformed_frames")
def malformed_frames(r: Rogue) -> None:
    """Frames on the run's own IDs that no node may take: a wrong length (the DBC's DLC), a short authenticator,
    an extended ID equal to one of ours, a remote frame, an error frame, an FD frame on the classical bus; one of
    each kind per tick the run shows, until N of each. Each kind's targets: a frame of the plant's and one of
    the controller's (``*_to_plant``: the controller's IDs, which the plant receives)."""
    codec = r.codec
    fd_bus = can.Bus(interface="udp_multicast", channel=r.channel, port=r.port, fd=True, hop_limit=1) if r.udp \
        else None
    ids = sorted(i for i in codec.plant_ids | codec.ctrl_ids if codec.length(i) is not None)
    auth_ids = [i for i in ids if i in secoc.AUTH_IDS]
    data_ids = [i for i in ids if i not in secoc.AUTH_IDS]
    def std(ident: int, data: bytes, **kw) -> can.Message:
        return can.Message(arbitration_id=ident, data=data, is_extended_id=False, **kw)

    def act(tick: int) -> None:
        ident = data_ids[tick % len(data_ids)]
        length = codec.length(ident)
        frames = [("bad_length", std(ident, bytes(max(length - 3, 1)))),
                  ("extended_id", can.Message(arbitration_id=ident, data=bytes(length), is_extended_id=True)),
                  ("remote_frame", std(ident, b"", is_remote_frame=True, dlc=length)),
                  ("error_frame", can.Message(arbitration_id=ident, is_error_frame=True, is_extended_id=False))]
        if auth_ids:
            frames.append(("short_authenticator", std(auth_ids[tick % len(auth_ids)], bytes(5))))
        for kind, msg in frames:
            if r.sent[kind] < r.n:
                try:
                    r.send(msg, kind)
                except (can.CanError, OSError):  # SocketCAN may refuse an error frame from user space
                    r.sent[f"{kind}_refused"] += 1
                    continue
                r.sent[f"{kind}_to_plant" if ident in codec.ctrl_ids else f"{kind}_to_controller"] += 1
        if fd_bus is not None and r.sent["fd_frame"] < r.n:
            msg = can.Message(arbitration_id=ident, data=bytes(12), is_extended_id=False, is_fd=True,
                              channel="rogue")
            fd_bus.send(msg)
            r.sent["fd_frame"] += 1

    kinds = MALFORMED_FRAMES if r.udp else tuple(k for k in MALFORMED_FRAMES if k != "fd_frame")
    try:
        _per_tick(r, kinds, act)
    finally:
        if fd_bus is not None:
            fd_bus.shutdown()


STARTUP_UNTIL_TICK = 30  # the start-up frames go on until the run shows this tick


@attack("startup_frames")
def startup_frames(r: Rogue) -> None:
    """From before the nodes start until the run is under way: every 10 ms, a frame on each of the nodes' own
    IDs, as a second plant and a second controller would send them without the key (heartbeats READY with
    valid E2E, SYNC(0), tick 0's sensors and commands) and forged authenticators (a random MAC: a node that
    took failed authenticators as a key mismatch would stop). N bursts at most."""
    codec = r.codec
    r.sent["before_first_sync"] += 0
    counter = 0
    while r.running() and r.sent["bursts"] < r.n and r.tick < STARTUP_UNTIL_TICK:
        frames = [codec.status("plant", NodeState.READY, NodeFault.NONE, 0, counter),
                  codec.status("ctrl", NodeState.READY, NodeFault.NONE, 0, counter),
                  codec.sync(0), *codec.sensors(0, np.zeros(codec.layout.nq), np.zeros(codec.layout.nv)),
                  *codec.commands(0, np.zeros(codec.layout.nv))]
        for ident in secoc.AUTH_IDS if codec.auth is not None and not codec.auth.fd else ():
            if ident in codec.plant_ids | codec.ctrl_ids:
                head = bytes([counter & 0xF | (1 << 4)])
                frames.append(can.Message(arbitration_id=ident, data=head + bytes(r.rng.integers(0, 256, 7,
                                                                                                   dtype=np.uint8)),
                                          is_extended_id=False))
        for msg in frames:
            r.send(msg, "to_plant_ids" if msg.arbitration_id in codec.plant_ids else "to_controller_ids")
            if r.tick < 0:
                r.sent["before_first_sync"] += 1
        r.sent["bursts"] += 1
        counter += 1
        r.listen(0.01)


@attack("status_spoof")
def status_spoof(r: Rogue) -> None:
    """PLANT_STATUS heartbeats as the plant would send them but without the key: State DONE (a controller that
    believed it would end the run), and a State outside the enum (9: a controller that decoded it as a NodeState
    would crash); each with every counter value (one of them is the one the controller expects), once per tick
    the run shows, until N of each."""
    codec = r.codec

    def act(tick: int) -> None:
        for kind, state, fault in (("done", NodeState.DONE, NodeFault.NONE), ("bad_enum", 9, 15)):
            for counter in range(codec.protection.counter_modulus):
                if r.sent[kind] < r.n:
                    r.send(codec.status("plant", state, fault, tick, counter), kind)

    _per_tick(r, ("done", "bad_enum"), act, start_after=START_AFTER)


SPOOF_OFFSET = 0.5  # rad (or m) added to every genuine reading: a forged set that steers the arm


@attack("sensor_spoof")
def sensor_spoof(r: Rogue) -> None:
    """A second sender on the plant's sensor IDs (security.scope = "commands", where they carry no MAC): for each
    SYNC(n) seen, tick n's and tick n+1's sensor frames with valid E2E (CRC, counter) and readings SPOOF_OFFSET
    off what the plant last sent, so that a controller taking them computes commands from lies."""
    codec = r.codec
    nq, nv = codec.layout.nq, codec.layout.nv

    def act(tick: int) -> None:
        sensors = [m for _, m in r.captured[-40:] if codec.kind(m.arbitration_id) is not None
                   and codec.kind(m.arbitration_id)[0] == "sensor" and len(m.data) == codec.length(m.arbitration_id)]
        q, qd = np.zeros(nq), np.zeros(nv)
        if sensors:
            q, qd = codec.sensor_values([d for m in sensors if (d := codec.decode(m)) is not None])
        for n in (tick, tick + 1):
            for msg in codec.sensors(n, np.clip(q + SPOOF_OFFSET, -100, 100), qd)[: r.n - r.sent["forged"]]:
                r.send(msg, "forged")

    _per_tick(r, ("forged",), act, start_after=START_AFTER)


# -- floods: the bus's full rate, for bounded resources (issue 22, item 5) --------------------------------

FLOOD_POOL = 4096  # distinct frames, sent in turn
FLOOD_LOOK_EVERY = 1024  # frames between two looks at the bus (is the run still going?)
TRICKLE_PER_TICK = 5


def flood_frames(r: Rogue) -> list[tuple[str, can.Message]]:
    """FLOOD_POOL frames, (kind, frame), half of each kind: ``outside_dbc`` — standard IDs the DBC does not
    have, extended IDs (some with the numbers of the run's own), remote frames; ``on_run_ids`` — every ID of
    the run in turn (both nodes', authenticators included) at its DBC length and with a random payload that
    fails the E2E CRC, and authenticators one byte short. (What verification makes of frames that pass the
    CRC is the burying attacks' business: a flood is about what the nodes and the runner keep of it.)"""
    codec, rng = r.codec, r.rng
    run_ids = sorted(codec.plant_ids | codec.ctrl_ids)
    outside = [i for i in range(0x800) if i not in set(run_ids) and codec.length(i) is None]
    check = codec.protection.supervisor()
    fd = codec.layout.fd
    pool: list[tuple[str, can.Message]] = []
    for k in range(FLOOD_POOL):
        if k % 2:
            ident = run_ids[(k // 2) % len(run_ids)]
            n = codec.length(ident) or 8
            if ident in secoc.AUTH_IDS:
                data = rng.bytes(n - 1)
            else:
                data = rng.bytes(n)
                while check.intact(ident, data):  # one in 256 passes the CRC by chance
                    data = rng.bytes(n)
            pool.append(("on_run_ids", can.Message(arbitration_id=ident, data=data, is_extended_id=False, is_fd=fd,
                                                   bitrate_switch=fd)))
        elif k % 8 == 2:  # an extended ID, now and then one with a number of ours
            ident = run_ids[k % len(run_ids)] if k % 16 == 2 else int(rng.integers(0x800, 1 << 29))
            pool.append(("outside_dbc", can.Message(arbitration_id=ident, data=rng.bytes(int(rng.integers(0, 9))),
                                                    is_extended_id=True)))
        elif k % 8 == 4:
            pool.append(("outside_dbc", can.Message(arbitration_id=outside[int(rng.integers(len(outside)))],
                                                    is_remote_frame=True, dlc=int(rng.integers(0, 9)),
                                                    is_extended_id=False)))
        else:
            pool.append(("outside_dbc", can.Message(arbitration_id=outside[int(rng.integers(len(outside)))],
                                                    data=rng.bytes(int(rng.integers(0, 9))), is_extended_id=False)))
    return pool


def _sender(r: Rogue, frames: list[can.Message]) -> Callable[[int], None]:
    """send(i): frames[i] on the bus, as fast as the transport takes it: on udp_multicast the datagrams packed
    once (python-can's format) and sent from a port of their own that the rogue's socket filters out
    (bridge.loopback: no echoes to read back); elsewhere the bus's own send."""
    if r.udp:
        from can.interfaces.udp_multicast.utils import pack_message

        from bridge.loopback import drop_own

        for m in frames:
            m.channel = "rogue"
        packed = [pack_message(m) for m in frames]
        drop_own(r.bus)  # (if the kernel refuses the filter, listen() skips the echoes by their channel)
        send_datagram = r.bus._multicast.send  # type: ignore[attr-defined]
        return lambda i: send_datagram(packed[i])
    bus_send = r.bus.send
    return lambda i: bus_send(frames[i])


def _plant_ended(r: Rogue, frames: list[can.Message]) -> bool:
    """One of `frames` is the plant's heartbeat saying it ended (done, failed or stopped): the run is over
    (without waiting RUN_OVER_S for SYNCs that no longer come: a flooded lockstep can pause longer than a
    second while the nodes' sockets overflow, and pick up again)."""
    import contextlib

    from bridge.dbc import NodeState

    status = r.codec.status_msgs["plant"]
    for m in frames:
        if m.arbitration_id == status.frame_id and len(m.data) == status.length:
            with contextlib.suppress(Exception):  # (a frame of someone else's on that ID)
                if int(status.decode(bytes(m.data))["State"]) >= NodeState.DONE:
                    return True
    return False


def _count(r: Rogue, kinds: list[str], sent: int) -> None:
    cycles, rest = divmod(sent, len(kinds))
    for kind, n in Counter(kinds).items():
        r.sent[kind] += cycles * n
    for kind in kinds[:rest]:
        r.sent[kind] += 1
    r.sent["flood"] += sent


@attack("flood")
def flood(r: Rogue) -> None:
    """From START_AFTER ticks into the run, the frames of :func:`flood_frames` one after the other at the full rate
    the transport carries (one process, nothing between two sends; a look at the bus every FLOOD_LOOK_EVERY
    frames), until N are sent or the run is over. Counts: ``flood`` (all), by kind (``outside_dbc``,
    ``on_run_ids``), ``send_failed`` (a send the transport refused: its buffers full), ``flood_s`` and
    ``rate_per_s``."""
    pool = flood_frames(r)
    kinds = [kind for kind, _ in pool]
    send = _sender(r, [m for _, m in pool])
    for kind in ("flood", "outside_dbc", "on_run_ids", "send_failed"):
        r.sent[kind] += 0
    while r.tick < START_AFTER and r.running():
        r.listen()
    t0 = time.monotonic()
    i, failed = 0, 0
    while i < r.n and r.running():
        for _ in range(min(FLOOD_LOOK_EVERY, r.n - i)):
            try:
                send(i % FLOOD_POOL)
            except can.CanError:
                failed += 1
            i += 1
        if _plant_ended(r, r.listen(0.0)):
            break
    elapsed = time.monotonic() - t0
    _count(r, kinds, i - failed)  # (a refused send is counted apart, its kind not told: few, if any)
    r.sent["send_failed"] += failed
    r.sent["flood_s"] = round(elapsed, 3)  # type: ignore[assignment]
    r.sent["rate_per_s"] = int(i / elapsed) if elapsed > 0 else 0


@attack("trickle")
def trickle(r: Rogue) -> None:
    """The frames of :func:`flood_frames` at TRICKLE_PER_TICK per tick of the run (a third party that sends now and
    then: a ``cansend``, another tool on the bus), until N are sent: few enough that the nodes read every one."""
    pool = flood_frames(r)
    kinds = [kind for kind, _ in pool]
    send = _sender(r, [m for _, m in pool])
    for kind in ("flood", "outside_dbc", "on_run_ids", "send_failed"):
        r.sent[kind] += 0
    acted, i = -1, 0
    while i < r.n and r.running():
        if _plant_ended(r, r.listen()):
            break
        if r.tick < START_AFTER or r.tick == acted:
            continue
        acted = r.tick
        for _ in range(min(TRICKLE_PER_TICK, r.n - i)):
            send(i % FLOOD_POOL)
            i += 1
    _count(r, kinds, i)


def main(name: str, scenario: str, interface: str, channel: str, port: int, n: int, result: str) -> int:
    s = load_scenario(scenario, [f"bus.interface={interface}"])
    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    kwargs = {"port": port, "hop_limit": 1} if interface == "udp_multicast" else {}
    bus = can.Bus(interface=interface, channel=channel, **kwargs)
    rogue = Rogue(bus, codec, interface, channel, port, n)
    print(READY, file=sys.stderr, flush=True)  # its bus is open: see launch_ready
    try:
        ATTACKS[name](rogue)
    finally:
        bus.shutdown()
    Path(result).write_text(json.dumps(dict(rogue.sent)))
    return 0


def bus_keys(interface: str) -> tuple[str, int, list[str]]:
    """A run's bus for an attack: vcan0 (`interface` "socketcan") or a udp_multicast group and port of its own;
    (channel, port, the scenario keys that say so)."""
    if interface == "socketcan":
        return "vcan0", 0, ["bus.interface=socketcan", "bus.channel=vcan0"]
    channel, port = fresh_multicast()
    return channel, port, ["bus.interface=udp_multicast", f"bus.channel={channel}", f"bus.port={port}"]


@dataclass
class Launched:
    proc: Forked | subprocess.Popen
    result: Path  # what it sent (JSON), written when it ends
    log: Path  # its output

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def launch(name: str, scenario: Path, interface: str, channel: str, port: int, n: int) -> Launched:
    """The attack `name` as a process of its own, on the bus of a run about to start: forked from this one
    where that is safe (no import to pay: under the VM's emulation, minutes), else spawned."""
    folder = Path(tempfile.mkdtemp(prefix="adversary-"))
    result, log = folder / "sent.json", folder / "log.txt"
    args = (name, str(scenario), interface, channel, port, n, str(result))
    with log.open("w") as f:
        if can_fork():
            proc: Forked | subprocess.Popen = fork_call(lambda: main(*args), f.fileno(), setup=lambda: None)
        else:
            from inproc_helpers import user_env

            here = Path(__file__).resolve().parent
            proc = subprocess.Popen([sys.executable, str(here / "adversary.py"), *map(str, args)], stdout=f,
                                    stderr=subprocess.STDOUT, env=dict(user_env(), PYTHONPATH=str(here)))
    return Launched(proc, result, log)


def launch_ready(name: str, scenario: Path, interface: str, channel: str, port: int, n: int,
                 timeout: float = 120) -> Launched:
    """:func:`launch`, returning once the rogue's bus is open (it says :data:`READY` in its output): a run much
    shorter than the rogue's start-up would otherwise be over before the rogue sees it."""
    launched = launch(name, scenario, interface, channel, port, n)
    deadline = time.monotonic() + timeout
    while READY not in launched.log.read_text():
        if launched.proc.poll() is not None or time.monotonic() > deadline:  # it failed before: its output, whole
            launched.kill()
            raise AssertionError(f"rogue {name} did not start: {launched.log.read_text()}")
        time.sleep(0.02)
    return launched


def finish(launched: Launched, timeout: float = 120) -> dict:
    """What the rogue sent, once it has ended; its output if it failed."""
    try:
        code = launched.proc.wait(timeout)
    finally:
        launched.kill()
    assert code == 0 and launched.result.exists(), launched.log.read_text()
    return json.loads(launched.result.read_text())


@contextmanager
def beside(name: str, scenario: Path, interface: str, channel: str, port: int, n: int) -> Iterator[Launched]:
    """The attack `name` on the bus, ready (:func:`launch_ready`), for the run in the ``with`` block; killed when
    the block ends unless it ended already (:func:`finish`, in the block: what it sent, once it saw the run end)."""
    rogue = launch_ready(name, scenario, interface, channel, port, n)
    try:
        yield rogue
    finally:
        rogue.kill()


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:5], int(sys.argv[5]), int(sys.argv[6]), sys.argv[7]))
