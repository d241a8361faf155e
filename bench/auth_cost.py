"""The cost of authenticating the frames (bridge/secoc.py): µs per frame on each side, and bus load.

Sender: securing one tick's set (the plant's SYNC + sensor frames, the controller's command frames) —
computing the MAC and building the authenticator frame (classical CAN) or filling the trailer (CAN FD).
Receiver: a node's whole receiving path per frame (``Link.receive``: repeat check, CRC, hold and MAC
verification, E2E counter supervision, decoding) with and without authentication, so the difference is
what authentication adds. Bus load: the bits on the wire per tick (exact, with stuffing, for classical
CAN; ISO 11898-1's layout for FD) of the frames the two-link arm's run sends, at 100 ticks/s on 1 Mbit/s,
heartbeats (one per node every 10 ticks) included. Prints a table; asserts nothing.

    python bench/auth_cost.py
"""

from __future__ import annotations

import time

import can
import numpy as np
from frame_cost import Replay  # (bench/, beside this script)

from bridge import secoc
from bridge.codec import Codec
from bridge.dbc import ID_COMMAND, ID_SENSOR, Layout, NodeFault, NodeState, dbc_text
from bridge.link import Link
from bridge.recorder import frame_bits

N = 4000
REPEATS = 5  # best of: the machine is shared
TICKS_PER_S = 100
BITRATE = 1_000_000


def codec_for(fd: bool, auth: str | None) -> Codec:
    trailer = 8 * secoc.TRAILER_BYTES if fd and auth else 0
    layout = Layout(2, 2, fd, (1000.0, 1000.0), sensor_trailer_bits=trailer if auth == "all" else 0,
                    command_trailer_bits=trailer)
    streams = None if auth is None else secoc.Streams.of(
        auth, fd, [ID_SENSOR + k for k in range(1, len(layout.sensor_frames) + 1)],
        [ID_COMMAND + k for k in range(1, len(layout.command_frames) + 1)])
    return Codec(layout, dbc_text(layout, ["rad"] * 2, ["rad/s"] * 2, ["N.m"] * 2, auth=streams), auth=streams)


def security(codec: Codec, algorithm: str, peer_ids) -> secoc.Security:
    key = secoc.Key(algorithm, bytes(range(secoc.MACS[algorithm])))
    return secoc.make_security(key, "bench", codec.auth, codec.protection, peer_ids)


def tick_sets(codec: Codec, sec: secoc.Security | None, ticks: int):
    """The controller's secured command sets for `ticks` ticks (what the plant receives)."""
    out = []
    for n in range(ticks):
        frames = codec.commands(n, np.array([np.sin(n), np.cos(n)]))
        out.extend(sec.signer.secure(frames) if sec is not None else frames)
    return out


def sender_us(codec: Codec, sec: secoc.Security, role: str) -> float:
    q, qd = np.array([0.1, 1.2]), np.array([0.3, -0.4])
    frames = ([codec.sync(5), *codec.sensors(5, q, qd)] if role == "plant"
              else codec.commands(5, np.array([1.0, -2.0])))
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(N):
            sec.signer.secure(frames)
        best = min(best, time.perf_counter() - t0)
    return best / N * 1e6 / len(frames)


def receiver_us(codec: Codec, make_sec) -> tuple[float, int]:
    """µs per tick's command set received (the whole path), and frames per set."""
    best, per_set = float("inf"), 1
    for _ in range(REPEATS):
        frames = tick_sets(codec, make_sec(), N)
        link = Link(Replay(frames), codec, codec.ctrl_ids, security=make_sec())
        got = 0
        t0 = time.perf_counter()
        while link.receive(0.0) is not None:
            got += 1
        best = min(best, time.perf_counter() - t0)
        assert got == N, (got, link.figures())
        per_set = len(frames) // N
    return best / N * 1e6, per_set


def mac_us(algorithm: str) -> float:
    mac = secoc.Mac(secoc.Key(algorithm, bytes(secoc.MACS[algorithm])))
    data = bytes(24)
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(N):
            mac.tag(data)
        best = min(best, time.perf_counter() - t0)
    return best / N * 1e6


def bits_per_second(codec: Codec, sec: secoc.Security | None, sec_plant: secoc.Security | None) -> float:
    q, qd = np.array([0.1, 1.2]), np.array([0.3, -0.4])
    bits = 0
    for n in range(100):
        plant = [codec.sync(n), *codec.sensors(n, q, qd)]
        ctrl = codec.commands(n, np.array([1.0, -2.0]))
        if n % 10 == 0:
            plant.append(codec.status("plant", NodeState.RUNNING, NodeFault.NONE, n, n // 10))
            ctrl.append(codec.status("ctrl", NodeState.RUNNING, NodeFault.NONE, n, n // 10))
        if sec is not None:  # one secure() per batch, heartbeats apart as the nodes send them
            plant = sec_plant.signer.secure(plant[:-1] if n % 10 == 0 else plant) + (
                sec_plant.signer.secure(plant[-1:]) if n % 10 == 0 else [])
            ctrl = sec.signer.secure(ctrl[:-1] if n % 10 == 0 else ctrl) + (
                sec.signer.secure(ctrl[-1:]) if n % 10 == 0 else [])
        bits += sum(frame_bits(m) for m in plant + ctrl)
    return bits / 100 * TICKS_PER_S


def main() -> None:
    print(f"two-link arm, best of {REPEATS} × {N} ticks per figure ({can.__name__} {can.__version__})")
    for algorithm in secoc.MACS:
        print(f"  one truncated MAC over 24 bytes, {algorithm}: {mac_us(algorithm):.2f} µs")
    print(f"{'frames':9} {'scope':9} {'MAC':12} {'sign plant':>11} {'sign ctrl':>10} {'recv/tick':>11} "
          f"{'(E2E only)':>10} {'frames/set':>10} {'bus load':>9} {'(E2E only)':>10}")
    for fd in (False, True):
        plain = codec_for(fd, None)
        base_rx, _ = receiver_us(plain, lambda: None)
        base_load = bits_per_second(plain, None, None) / BITRATE
        for scope in ("all", "commands"):
            codec = codec_for(fd, scope)
            for algorithm in secoc.MACS:
                sec_ctrl = security(codec, algorithm, codec.plant_ids)
                sec_plant = security(codec, algorithm, codec.ctrl_ids)
                sign_p = sender_us(codec, sec_plant, "plant") if scope == "all" else 0.0
                sign_c = sender_us(codec, sec_ctrl, "ctrl")
                rx, per_set = receiver_us(codec, lambda c=codec, a=algorithm: security(c, a, c.ctrl_ids))
                load = bits_per_second(codec, security(codec, algorithm, codec.plant_ids),
                                       security(codec, algorithm, codec.ctrl_ids)) / BITRATE
                print(f"{'CAN FD' if fd else 'classical':9} {scope:9} {algorithm:12} {sign_p:11.1f} {sign_c:10.1f} "
                      f"{rx:11.1f} {base_rx:10.1f} {per_set:10d} {load:9.2%} {base_load:10.2%}")
    print("sign: µs per data frame to secure a tick's set (MAC + authenticator frame or trailer); recv/tick: µs for "
          "the plant's whole receiving path per tick's command set (authenticator frame included); bus load at "
          f"{TICKS_PER_S} ticks/s, {BITRATE / 1e6:g} Mbit/s nominal (CAN FD: the nominal bitrate throughout, an "
          "upper bound)")


if __name__ == "__main__":
    main()
