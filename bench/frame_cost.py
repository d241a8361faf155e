"""What a node's per-frame path costs: µs per frame on each side, for the two-link arm (Example 1) and the 14-DOF
free-flyer (Example 2), classical CAN, with E2E only and with authentication (AES-CMAC, scope all).

Send: one tick's set as a node sends it — the plant's SYNC + sensor frames, the controller's command frames:
codec encode + E2E protect (+ securing: the MACs, tag and authenticator frames) + ``Link.send`` to a bus that
drops what it is given + the node's frame records (in memory). Receive: ``Link.receive`` over the peer's frames
replayed from memory (repeat check, length, CRC, authentication, counter supervision, records, decoding),
the plant taking the controller's command sets and the controller the plant's SYNC + sensor sets.

Figures are µs per tick's set divided by its data frames (``/frame``; the authenticated sets carry a tag and an
authenticator frame more per set, see ``wire``), best of ``--repeat`` runs. ``--against REV`` also runs the same figures
with ``bridge/`` as it is at git revision REV (extracted to a temporary directory, first on PYTHONPATH), the two
alternating layout by layout (``--rounds`` times each), and prints them side by side. Prints a table; asserts nothing.

    python bench/frame_cost.py [--ticks 2000] [--repeat 5] [--auth e2e|secoc] [--against REV [--rounds 3]]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from bridge import secoc
from bridge.framelog import FrameRecords
from bridge.link import Link
from mtjsim.engine.plan import codec as make_codec
from mtjsim.engine.plan import initial_q, load_scenario, plant_spec

LAYOUTS = {"2-link": "example1", "14-DOF": "example2"}
MAC = "aes-cmac"


class NullBus:
    """A bus that takes every frame and brings none."""

    def send(self, msg: can.Message) -> None:
        pass

    def recv(self, timeout=None):
        return None


class Replay(NullBus):
    def __init__(self, frames):
        self.frames, self.i = frames, 0

    def recv(self, timeout=None):
        if self.i >= len(self.frames):
            return None
        self.i += 1
        return self.frames[self.i - 1]


def setup(layout: str, auth: bool):
    s = load_scenario(LAYOUTS[layout], [f"security.auth={'secoc' if auth else 'none'}", "bus.fd=false"])
    spec = plant_spec(s, build=False)
    codec = make_codec(s, spec)
    q = np.asarray(initial_q(s, spec), dtype=float)
    return codec, q, np.full(spec.nv, 0.01)


def security(codec, peer_ids):
    if codec.auth is None:
        return None
    key = secoc.Key(MAC, bytes(range(secoc.MACS[MAC])))
    return secoc.make_security(key, "bench", codec.auth, codec.protection, peer_ids)


def tau_of(codec, n: int) -> np.ndarray:
    return 0.1 * codec.tau_limit * np.sin(n + np.arange(codec.layout.nv))


def send_us(codec, q, qd, role: str, ticks: int, repeat: int) -> tuple[float, int, int]:
    """µs per tick to build, protect, secure, send and record one tick's set; data frames and wire frames a tick."""
    best, data, wire = float("inf"), 0, 0
    for _ in range(repeat):
        peer = codec.ctrl_ids if role == "plant" else codec.plant_ids
        link = Link(NullBus(), codec.for_node(), peer, records=FrameRecords(), security=security(codec, peer))
        c = link.codec
        t0 = time.perf_counter()
        if role == "plant":
            for n in range(ticks):
                link.send([c.sync(n), *c.sensors(n, q, qd)])
        else:
            tau = tau_of(codec, 0)
            for n in range(ticks):
                link.send(c.commands(n, tau), tick=n)
        best = min(best, time.perf_counter() - t0)
        data = len(codec.sensor_msgs) + 1 if role == "plant" else len(codec.command_msgs)
        wire = link.tx // ticks
    return best / ticks * 1e6, data, wire


def peer_frames(codec, q, qd, role: str, ticks: int) -> list[can.Message]:
    """What `role` receives over `ticks` ticks, as its peer sends it (secured), stamped as a bus stamps them."""
    sender_peer = codec.plant_ids if role == "plant" else codec.ctrl_ids  # the sender's peer: `role` itself
    sec = security(codec, sender_peer)
    out = []
    for n in range(ticks):
        frames = codec.commands(n, tau_of(codec, n)) if role == "plant" else [codec.sync(n), *codec.sensors(n, q, qd)]
        out.extend(sec.signer.secure(frames, n if role == "plant" else None) if sec is not None else frames)
    for k, m in enumerate(out):
        m.timestamp = 1.8e9 + 1e-4 * k
    return out


def receive_us(codec, q, qd, role: str, ticks: int, repeat: int) -> float:
    frames = peer_frames(codec, q, qd, role, ticks)
    accept = codec.ctrl_ids if role == "plant" else codec.plant_ids
    data = len(codec.command_msgs) if role == "plant" else len(codec.sensor_msgs) + 1
    best = float("inf")
    for _ in range(repeat):
        link = Link(Replay(frames), codec.for_node(), accept, records=FrameRecords(), security=security(codec, accept))
        got = 0
        t0 = time.perf_counter()
        while link.receive(0.0) is not None:
            got += 1
        best = min(best, time.perf_counter() - t0)
        if got != ticks * data:
            raise RuntimeError(f"{role}: {got} frames of {ticks * data}: {link.figures()}")
    return best / ticks * 1e6


CELLS = [(layout, auth) for layout in LAYOUTS for auth in (False, True)]


def measure(ticks: int, repeat: int, cells=CELLS) -> list[dict]:
    rows = []
    for layout, auth in cells:
        codec, q, qd = setup(layout, auth)
        for role in ("plant", "ctrl"):
            tx, data, wire = send_us(codec, q, qd, role, ticks, repeat)
            peer = "ctrl" if role == "plant" else "plant"
            rows.append({"layout": layout, "auth": auth, "side": "send", "node": role, "data": data,
                         "wire": wire, "us": tx})
            rx = receive_us(codec, q, qd, peer, ticks, repeat)
            rows.append({"layout": layout, "auth": auth, "side": "receive", "node": peer, "data": data,
                         "wire": wire, "us": rx})
    return rows


def extract(rev: str) -> str:
    """`bridge/` at git revision `rev`, in a temporary directory (returned, for PYTHONPATH)."""
    root = Path(__file__).resolve().parent.parent
    tmp = tempfile.mkdtemp(prefix="frame_cost_")
    archive = subprocess.run(["git", "-C", str(root), "archive", rev, "bridge"], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
    return tmp


def run_child(pythonpath: str | None, ticks: int, repeat: int, cell: int) -> list[dict]:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, __file__, "--json", "--ticks", str(ticks), "--repeat", str(repeat),
                          "--cell", str(cell)], check=True, capture_output=True, text=True, env=env).stdout
    return json.loads(out)


def key(r: dict) -> tuple:
    return r["layout"], r["auth"], r["side"], r["node"]


def table(rows: list[dict], before: list[dict] | None, rev: str | None) -> None:
    old = {key(r): r["us"] for r in before or []}
    head = f"{'layout':7} {'auth':9} {'side':8} {'node':6} {'data':>4} {'wire':>4} {'µs/tick':>9} {'µs/frame':>9}"
    if before is not None:
        head += f"   {'µs/frame at ' + str(rev):>18} {'ratio':>6}"
    print(head)
    for r in rows:
        per = r["us"] / r["data"]
        line = (f"{r['layout']:7} {'secoc' if r['auth'] else 'E2E only':9} {r['side']:8} {r['node']:6} {r['data']:4d} "
                f"{r['wire']:4d} {r['us']:9.1f} {per:9.2f}")
        if key(r) in old:
            was = old[key(r)] / r["data"]
            line += f"   {was:18.2f} {per / was:6.2f}"
        print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5, help="best of (the machine is shared)")
    ap.add_argument("--against", metavar="REV", help="also measure bridge/ at this git revision, alternating")
    ap.add_argument("--rounds", type=int, default=3, help="--against: rounds of the two, alternating, per cell")
    ap.add_argument("--auth", choices=("e2e", "secoc"), help="only the cells with E2E only, or authenticated")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--cell", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.json:
        print(json.dumps(measure(args.ticks, args.repeat, CELLS if args.cell is None else [CELLS[args.cell]])))
        return
    print(f"per-frame path, classical CAN, {MAC} for secoc, best of {args.repeat} × {args.ticks} ticks; "
          f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}")
    cells = [k for k, (_, auth) in enumerate(CELLS) if args.auth is None or auth == (args.auth == "secoc")]
    if args.against is None:
        table(measure(args.ticks, args.repeat, [CELLS[k] for k in cells]), None, None)
    else:
        old_path = extract(args.against)
        best: list[dict] = []
        was: list[dict] = []
        for cell in cells:  # cell by cell, the two alternating: each figure the best of its rounds
            runs = {"old": [], "new": []}
            for _ in range(args.rounds):
                runs["old"].append(run_child(old_path, args.ticks, args.repeat, cell))
                runs["new"].append(run_child(None, args.ticks, args.repeat, cell))
            for out, rounds in ((was, runs["old"]), (best, runs["new"])):
                out += [dict(rows[0], us=min(r["us"] for r in rows)) for rows in zip(*rounds, strict=True)]
        shutil.rmtree(old_path, ignore_errors=True)
        table(best, was, args.against)
    print(f"data: data frames per tick's set; wire: frames on the bus per set (tag and authenticator frames "
          f"included); µs/frame: µs per tick's set / data frames; load average at the end "
          f"{os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
