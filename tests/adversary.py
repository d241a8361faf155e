"""A hostile third node on the bus, as its own process: ``python adversary.py ATTACK SCENARIO INTERFACE CHANNEL PORT
N``.

Each attack class is one function registered in :data:`ATTACKS` (``@attack("name")``) that gets a
:class:`Rogue`: the bus, the run's codec, a seeded RNG, what the genuine nodes sent so far (their
frames, the newest tick of SYNC seen) and ``sent``, the counts of what it sent by kind, which the process
prints as JSON on stdout at the end. The rogue's own frames are tagged with channel "rogue" on
udp_multicast (which loops them back) so that it skips its own echoes. Tests start one beside a run with
:func:`launch` and read what it sent with :func:`finish`.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from bridge import secoc
from bridge.dbc import ID_SYNC
from mtjsim.engine import plan as assembly
from mtjsim.engine.plan import load_scenario

ATTACKS: dict[str, Callable[[Rogue], None]] = {}
RUN_OVER_S = 5.0  # no SYNC for this long after the run started: it is over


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
    # the per-tick frames and their authenticators; not the heartbeats (one every 10 ticks: 20 ticks back is
    # among the last 8 a stream verified, where a byte-identical copy counts as a repeat, not a rejection)
    data_ids = (codec.plant_ids | codec.ctrl_ids) - {0x700, 0x701, secoc.ID_AUTH_PLANT_STATUS,
                                                      secoc.ID_AUTH_CTRL_STATUS}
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


def _ready() -> None:
    """Says on stderr that the rogue is on the bus, listening: a test can start a short run after it
    (:func:`wait_ready`) without the run being over before the rogue has seen it."""
    print("ready", file=sys.stderr, flush=True)


def wait_ready(proc: subprocess.Popen) -> None:
    """Waits for a rogue of :func:`flood` or :func:`trickle` to say it is ready (its stderr's first line)."""
    line = proc.stderr.readline() if proc.stderr is not None else ""
    assert line.strip() == "ready", line + (proc.stderr.read() if proc.stderr is not None else "")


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
    _ready()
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
    _ready()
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


def main(name: str, scenario: str, interface: str, channel: str, port: int, n: int) -> None:
    s = load_scenario(scenario, [f"bus.interface={interface}"])
    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    kwargs = {"port": port, "hop_limit": 1} if interface == "udp_multicast" else {}
    bus = can.Bus(interface=interface, channel=channel, **kwargs)
    rogue = Rogue(bus, codec, interface, channel, port, n)
    try:
        ATTACKS[name](rogue)
    finally:
        bus.shutdown()
    print(json.dumps(dict(rogue.sent)), flush=True)


def launch(name: str, scenario: Path, interface: str, channel: str, port: int, n: int) -> subprocess.Popen:
    """The attack `name` as its own process, on the bus of a run about to start."""
    from inproc_helpers import user_env

    here = Path(__file__).resolve().parent
    return subprocess.Popen([sys.executable, str(here / "adversary.py"), name, str(scenario), interface, channel,
                             str(port), str(n)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(user_env(), PYTHONPATH=str(here)))


def finish(proc: subprocess.Popen, timeout: float = 120) -> dict:
    """What the rogue sent (its JSON), once it has ended; its stderr if it failed."""
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    return json.loads(out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]), int(sys.argv[6]))
