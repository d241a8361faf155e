"""A hostile third node on the bus, as its own process: ``python adversary.py ATTACK SCENARIO INTERFACE CHANNEL PORT
N RESULT`` (or forked from a test: :func:`launch`).

Each attack class is one function registered in :data:`ATTACKS` (``@attack("name")``) that gets a
:class:`Rogue`: the bus, the run's codec, a seeded RNG, what the genuine nodes sent so far (their
frames, the newest tick of SYNC seen) and ``sent``, the counts of what it sent by kind, which the process
writes as JSON to RESULT at the end. The rogue's own frames are tagged with channel "rogue" on
udp_multicast (which loops them back) so that it skips its own echoes. Tests start one beside a run with
:func:`launch` and read what it sent with :func:`finish`.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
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
from mtjsim.engine.fork import Forked, can_fork, fork_call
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


# -- burying, flooding with replays, an old set as a new one (the verifier: bridge/secoc.py) --------------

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
        if tick == acted:
            continue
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
                *getattr(secoc, "STATUS_TAG_IDS", ())}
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
        acted = r.tick
        old = by_tick.get(r.tick - OLD_SET_AGE)
        for t in [t for t in by_tick if t < r.tick - 2 * OLD_SET_AGE]:
            del by_tick[t]
        if old:
            for m in old:
                r.send(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False,
                                   is_fd=m.is_fd, bitrate_switch=m.bitrate_switch), "old_set_frames")
            r.sent["old_sets"] += 1


def main(name: str, scenario: str, interface: str, channel: str, port: int, n: int, result: str) -> int:
    s = load_scenario(scenario, [f"bus.interface={interface}"])
    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    kwargs = {"port": port, "hop_limit": 1} if interface == "udp_multicast" else {}
    bus = can.Bus(interface=interface, channel=channel, **kwargs)
    rogue = Rogue(bus, codec, interface, channel, port, n)
    print(READY, file=sys.stderr, flush=True)  # its bus is open: see wait_ready
    try:
        ATTACKS[name](rogue)
    finally:
        bus.shutdown()
    Path(result).write_text(json.dumps(dict(rogue.sent)))
    return 0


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


READY = "rogue ready"


def wait_ready(launched: Launched, timeout: float = 60) -> Launched:
    """Waits until the rogue has its bus open (a run much shorter than the rogue's start-up would otherwise be
    over before the rogue sees it); its output if it ended first."""
    deadline = time.monotonic() + timeout
    while READY not in launched.log.read_text():
        assert launched.proc.poll() is None and time.monotonic() < deadline, launched.log.read_text()
        time.sleep(0.01)
    return launched


def finish(launched: Launched, timeout: float = 120) -> dict:
    """What the rogue sent, once it has ended; its output if it failed."""
    try:
        code = launched.proc.wait(timeout)
    finally:
        launched.kill()
    assert code == 0 and launched.result.exists(), launched.log.read_text()
    return json.loads(launched.result.read_text())


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:5], int(sys.argv[5]), int(sys.argv[6]), sys.argv[7]))
