"""Figures for the CAN co-simulation of the 2-link arm (Example 1, MTJ), measured side by side:

1. lockstep real-time factor over udp_multicast (and virtual) against the in-process loop, same
   scenario, same run of this script (targets: ≥ 30x real time, ≤ 3x the in-process wall time);
2. realtime mode over N ticks (default 6000): plant tick lateness (jitter) p50/p99/max, controller
   wake-up lateness, sensor-to-command latency, sample age, deadline misses (target: p99 ≤ 1 ms, no
   misses on an idle machine);
3. bus load on classical CAN at 1 Mbit/s, with the bits of each frame counted (stuffing included).

    python bench/can_cosim.py [--ticks 1000] [--rt-ticks 6000] [--repeat 3]

Wall times are the tick loop's (the plant node's, from tick 0 to the end; process start-up excluded,
shown separately).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from collections import defaultdict
from pathlib import Path

import can

from bridge.recorder import frame_bits
from cosim.execute import run
from cosim.plan import load_scenario, make_plan

SCENARIO = "example1"  # the shipped scenario, found by name


def one(tmp: Path, name: str, *sets: str) -> dict:
    s = load_scenario(SCENARIO, list(sets))
    return run(make_plan(s), tmp / name, plots=False).summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=1000)
    ap.add_argument("--rt-ticks", type=int, default=6000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    duration = f"timing.duration={args.ticks * 0.01}"
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        walls: dict[str, list[float]] = defaultdict(list)
        starts: dict[str, list[float]] = defaultdict(list)
        for r in range(args.repeat):
            for iface in ("inproc", "udp_multicast", "virtual"):
                summary = one(tmp, f"{iface}{r}", f"bus.interface={iface}", duration)
                walls[iface].append(summary["wall_s"])
                starts[iface].append(summary.get("run_wall_s", summary["wall_s"]) - summary["wall_s"])
        base = statistics.median(walls["inproc"])
        print(f"1. lockstep, {args.ticks} ticks of 10 ms, median of {args.repeat} (loop wall time):")
        for iface, w in walls.items():
            m = statistics.median(w)
            print(f"   {iface:14} {m * 1e3:7.1f} ms  {args.ticks * 0.01 / m:6.1f}x real time  {m / base:5.2f}x inproc"
                  f"  {m / args.ticks * 1e6:6.1f} µs/tick  (+{statistics.median(starts[iface]):.2f} s start-up)")

        rt = one(tmp, "rt", "bus.interface=udp_multicast", "timing.mode=realtime",
                 f"timing.duration={args.rt_ticks * 0.01}")
        t = rt["timing"]
        print(f"2. realtime over udp_multicast, {rt['ticks']} ticks ({rt['wall_s']:.1f} s wall), µs p50 / p99 / max:")
        for key, label in (("plant_tick_lateness_us", "plant tick lateness (jitter)"),
                           ("controller_wake_lateness_us", "controller wake-up lateness"),
                           ("latency_us", "sensor-to-command latency"), ("sample_age_us", "sample age at the law"),
                           ("controller_compute_us", "controller tick (law + frames)")):
            v = t[key]
            print(f"   {label:32} {v['p50']:8.1f} {v['p99']:8.1f} {v['max']:8.1f}")
        print(f"   deadline misses {rt['deadline_misses']}, late commands {rt['plant'].get('late_commands')}, "
              f"skipped controller ticks {t['controller_skipped_ticks']}")

        log = tmp / "udp_multicast0" / "bus.blf"
        per_id: dict[int, list[int]] = defaultdict(list)
        for msg in can.LogReader(str(log)):
            per_id[msg.arbitration_id].append(frame_bits(msg))
        names = {0x080: "SYNC", 0x101: "SENSOR_1", 0x102: "SENSOR_2", 0x201: "COMMAND_1", 0x700: "PLANT_STATUS",
                 0x701: "CTRL_STATUS"}
        total = sum(sum(b) for b in per_id.values())
        sim_s = args.ticks * 0.01
        print(f"3. bus load, classical CAN, 1 Mbit/s: {total / sim_s / 1e6 * 100:.2f} % "
              f"({total / sim_s:.0f} bit/s of traffic at real-time rate)")
        for fid in sorted(per_id):
            b = per_id[fid]
            print(f"   {names.get(fid, hex(fid)):13} {len(b) / sim_s:6.1f} frames/s  bits/frame min {min(b)} "
                  f"mean {statistics.mean(b):.1f} max {max(b)} (111 unstuffed for 8 bytes)")


if __name__ == "__main__":
    main()
