"""The attack table: each attack class of tests/adversary.py against a short run of Example 1 over udp_multicast (a
group of its own), beside the unattacked in-process run of the same scenario. Prints, per attack: the frames
(or datagrams) the rogue sent, how the run ended, whether its ticks.csv is the unattacked one byte for byte (a
lockstep run; "–" where the attack is meant to change it or the run is realtime), what the nodes counted of it
(authentication's rejections, malformations, foreign frames on their own IDs, second senders), whether the run
was marked under attack, its wall time and the runner's and nodes' peak memory (the runner is this process, over
all the runs so far; the nodes are forked from it). "sent" is all the rogue sent, after the run too (a flood
goes on until N): what reached the nodes is what they counted. Asserts nothing.

    python bench/attacks.py [--duration 2] [--only bury,flood]

The same classes are the tests (tests/test_hostile_rx.py, test_verifier.py, test_security.py, test_flood.py),
which check each outcome; this prints the figures for a note.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import adversary

from bridge.bus import fresh_multicast
from mtjsim import scenarios
from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan

EXAMPLE1 = scenarios.path("example1")
# attack -> (frames of each kind it sends, extra scenario keys, whether ticks.csv must be the unattacked one, the
# kinds of what it sent that add up to all it sent)
ATTACKS = {
    "malformed_datagrams": (500, (), True, ("datagrams",)),
    "malformed_frames": (500, (), True, adversary.MALFORMED_FRAMES),
    "startup_frames": (2000, (), True, ("to_plant_ids", "to_controller_ids")),
    "status_spoof": (2000, ("security.scope=commands",), True, ("done", "bad_enum")),
    "sensor_spoof": (10_000, ("security.scope=commands",), False, ("forged",)),
    "forge_replay": (10_000, (), True, ("forged", "replayed")),
    "bury": (6000, (), True, ("forged_sync", "forged_sensor")),
    "replay_flood": (15_000, (), True, ("replayed",)),
    "old_set": (10_000, ("timing.mode=realtime", "bus.rx_loss=0.1"), False, ("old_sets",)),  # (sets: 3 frames each)
    "flood": (100_000, (), True, ("flood",)),
}


def attacked(name: str, n: int, sets: tuple[str, ...], duration: float, folder: Path) -> tuple[dict, dict, float]:
    channel, port = fresh_multicast()
    s = load_scenario(EXAMPLE1, ["bus.interface=udp_multicast", f"bus.channel={channel}", f"bus.port={port}",
                                 f"timing.duration={duration:g}", "timing.startup_timeout=20", *sets])
    path = folder / f"{name}.json"
    path.write_text(json.dumps(s.to_dict(), indent=2))
    with adversary.beside(name, path, "udp_multicast", channel, port, n) as rogue:
        t0 = time.perf_counter()
        result = run(make_plan(load_scenario(path)), folder / name, plots=False)
        wall = time.perf_counter() - t0
        sent = adversary.finish(rogue)
    return result.summary, sent, wall


def counted(summary: dict) -> str:
    auth = summary.get("auth_rejected", 0)
    malformed = sum(summary.get("malformed_rx", {}).values())
    foreign = sum(summary.get("foreign_frames", {}).values())
    conflicts = sum(summary.get("sender_conflicts", {}).values())
    return f"auth {auth}, malformed {malformed}, foreign {foreign}, conflicts {conflicts}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--only", default="", help="comma-separated attacks (default: all)")
    args = ap.parse_args()
    names = [a for a in args.only.split(",") if a] or list(ATTACKS)
    folder = Path(tempfile.mkdtemp(prefix="mtjsim-attacks-"))
    reference = {}
    for sets in {ATTACKS[a][1] for a in names if ATTACKS[a][2]}:  # (only lockstep runs are compared)
        out = folder / f"unattacked-{len(reference)}"
        run(make_plan(load_scenario(EXAMPLE1, ["engine=inproc", f"timing.duration={args.duration:g}", *sets])), out,
            plots=False)
        reference[sets] = (out / "ticks.csv").read_bytes()
    print(f"Example 1, {args.duration:g} s over udp_multicast, lockstep unless said; each attack beside one run")
    print(f"{'attack':20} {'sent':>7} {'ended':26} {'ticks.csv':9} {'under attack':12} {'wall s':>6} "
          f"{'RSS MB runner/plant/ctrl':>24}  counted")
    for name in names:
        n, sets, same, kinds = ATTACKS[name]
        summary, sent, wall = attacked(name, n, sets, args.duration, folder)
        total = sum(sent.get(k, 0) for k in kinds)
        ended = f"{summary['ticks']} ticks" + (", partial" if summary.get("partial") else ", complete")
        ticks = (folder / name / "ticks.csv").read_bytes()
        identical = ("same" if ticks == reference[sets] else "DIFFERS") if same else "–"
        rss = [summary.get("runner_max_rss_kb") or 0] + [summary.get(node, {}).get("max_rss_kb") or 0
                                                         for node in ("plant", "controller")]
        print(f"{name:20} {total:7d} {ended:26} {identical:9} {summary.get('under_attack')!s:12} {wall:6.1f} "
              f"{'/'.join(f'{kb / 1024:.0f}' for kb in rss):>24}  {counted(summary)}")
    print(f"(runs in {folder})")


if __name__ == "__main__":
    main()
