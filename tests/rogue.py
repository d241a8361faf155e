"""A rogue third node on the bus, as its own process: ``python rogue.py SCENARIO INTERFACE CHANNEL PORT N``.

It listens to the run, and for every SYNC(n) it sees sends

- forged command frames, to the plant, with a valid E2E profile 2 protection — the right CRC and the counter the plant
  expects for tick n (n mod 16) — and made-up torques (nobody can compute their MAC without the key);
- replays of authentic frames it captured earlier in the run (both nodes' per-tick frames and their
  authenticators, to the plant and to the controller, at least REPLAY_AGE ticks old, so never a copy
  of the newest accepted one; each once, so that every copy is a frame of its own to count),

FORGED_PER_TICK and REPLAYS_PER_TICK at a time (on the newest tick it has seen: a burst the receivers'
sockets hold), until it has sent N of each; then it prints what it sent as JSON on stdout. Its frames are
tagged with channel "rogue" (udp_multicast) so that it can skip its own echoes.
"""

from __future__ import annotations

import json
import sys
import time

import can
import numpy as np

from bridge import secoc
from bridge.dbc import ID_SYNC
from mtjsim.engine import plan as assembly
from mtjsim.engine.plan import load_scenario

FORGED_PER_TICK = 20
REPLAYS_PER_TICK = 20
REPLAY_AGE = 20  # ticks
START_AFTER = 20  # ticks of the run before the attack starts (authentic frames to capture)


def main(scenario: str, interface: str, channel: str, port: int, n: int) -> None:
    s = load_scenario(scenario, [f"bus.interface={interface}"])
    codec = assembly.codec(s, assembly.plant_spec(s, build=False))
    kwargs = {"port": port, "hop_limit": 1} if interface == "udp_multicast" else {}
    bus = can.Bus(interface=interface, channel=channel, **kwargs)
    rng = np.random.default_rng(99)
    captured: list[tuple[int, can.Message]] = []  # (tick seen when captured, frame)
    sent = {"forged": 0, "replayed": 0, "replayed_authenticators": 0, "replayed_frames": 0,
            "replayed_to_plant": 0, "replayed_to_controller": 0}
    tick = -1
    auth_ids = set(secoc.AUTH_IDS)
    # the per-tick frames and their authenticators; not the heartbeats (one every 10 ticks: 20 ticks back is
    # among the last 8 a stream verified, where a byte-identical copy counts as a repeat, not a rejection)
    data_ids = (codec.plant_ids | codec.ctrl_ids) - {0x700, 0x701, secoc.ID_AUTH_PLANT_STATUS,
                                                      secoc.ID_AUTH_CTRL_STATUS}
    deadline = time.monotonic() + 600
    udp = interface == "udp_multicast"
    acted = -1
    last_sync = time.monotonic()
    replayed: set[tuple[int, bytes]] = set()
    try:
        while (sent["forged"] < n or sent["replayed"] < n) and time.monotonic() < deadline:
            msg = bus.recv(0.5)
            while msg is not None:  # everything queued: act on the newest tick only
                if msg.channel != "rogue" and msg.arbitration_id in data_ids:
                    captured.append((tick, msg))
                    if msg.arbitration_id == ID_SYNC:
                        tick = max(tick, int(codec.sync_msg.decode(bytes(msg.data))["Tick"]))
                        last_sync = time.monotonic()
                msg = bus.recv(0.0)
            del captured[:-8000]
            if tick >= 0 and time.monotonic() - last_sync > 5.0:
                break  # the run is over
            if tick < START_AFTER or tick == acted:
                continue
            acted = tick
            for _ in range(min(FORGED_PER_TICK, n - sent["forged"])):
                tau = rng.uniform(-50, 50, codec.layout.nv)
                frame = codec.commands(tick, tau)[0]  # valid E2E: CRC and the counter tick n carries
                if udp:
                    frame.channel = "rogue"
                bus.send(frame)
                sent["forged"] += 1
            old = [m for t, m in captured if t <= tick - REPLAY_AGE
                   and (m.arbitration_id, bytes(m.data)) not in replayed]
            for _ in range(min(REPLAYS_PER_TICK, n - sent["replayed"], len(old))):
                m = old.pop(int(rng.integers(len(old))))
                if (m.arbitration_id, bytes(m.data)) in replayed:  # each authentic frame replayed once
                    continue
                replayed.add((m.arbitration_id, bytes(m.data)))
                copy = can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False,
                                   is_fd=m.is_fd, bitrate_switch=m.bitrate_switch, channel="rogue" if udp else None)
                bus.send(copy)
                sent["replayed"] += 1
                sent["replayed_authenticators" if m.arbitration_id in auth_ids else "replayed_frames"] += 1
                sent["replayed_to_plant" if m.arbitration_id in codec.ctrl_ids else "replayed_to_controller"] += 1
    finally:
        bus.shutdown()
    print(json.dumps(sent), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
