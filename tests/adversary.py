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


def main(name: str, scenario: str, interface: str, channel: str, port: int, n: int, result: str) -> int:
    s = load_scenario(scenario, [f"bus.interface={interface}"])
    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    kwargs = {"port": port, "hop_limit": 1} if interface == "udp_multicast" else {}
    bus = can.Bus(interface=interface, channel=channel, **kwargs)
    rogue = Rogue(bus, codec, interface, channel, port, n)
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
