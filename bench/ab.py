"""``python bench/ab.py [--scenario S] [--reps N] [--duration T] "SETS A" "SETS B" …``: configurations side by side.

Each argument is one configuration, a space-separated list of ``key=value`` overrides (``--set`` of
``mtjsim run``; ``""`` for the scenario as it is). The configurations run interleaved, each ``--reps`` times
as ``mtjsim run`` subprocesses (as a user types it), so that they share the machine's state; the table
gives the median loop wall time, × real time, µs a tick and each node's cost breakdown (its own
counters), and the whole command's wall time. E.g. the effect of polling::

    python bench/ab.py "bus.interface=udp_multicast bus.poll_us=0" "bus.interface=udp_multicast"
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_once(scenario: str, sets: list[str], duration: float, folder: Path) -> tuple[dict, float]:
    argv = [sys.executable, "-m", "mtjsim", "run", scenario, *[a for s in sets for a in ("--set", s)],
            "--set", f"timing.duration={duration}", "--no-plots", "--out", str(folder)]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, env=env)
    total = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"bench/ab.py: {' '.join(sets) or '(as it is)'} failed: {proc.stderr.strip()}")
    return json.loads((folder / "summary.json").read_text()), total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="+", metavar="SETS")
    ap.add_argument("--scenario", default="example1")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds a run")
    args = ap.parse_args()
    configs = [c.split() for c in args.configs]
    runs: dict[int, list[tuple[dict, float]]] = {i: [] for i in range(len(configs))}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.reps):
            for i, sets in enumerate(configs):
                runs[i].append(run_once(args.scenario, sets, args.duration, Path(tmp) / f"{i}-{r}"))
    print(f"{args.scenario}, {args.duration:g} s simulated, median of {args.reps} interleaved runs "
          f"(load average {os.getloadavg()[0]:.2f} at the end, {os.cpu_count()} CPUs)")
    for i, sets in enumerate(configs):
        summaries = [s for s, _ in runs[i]]
        wall = statistics.median(s["wall_s"] for s in summaries)
        total = statistics.median(t for _, t in runs[i])
        ticks = summaries[0]["ticks"]
        print(f"{' '.join(sets) or '(as it is)'}: loop {wall:.3f} s, {summaries[0]['sim_s'] / wall:.1f}× real time, "
              f"{wall / ticks * 1e6:.0f} µs a tick; whole command {total:.3f} s")
        for node in ("plant", "controller"):
            costs = summaries[0].get(node, {}).get("cost_us_per_tick")
            if costs:
                parts = ", ".join(f"{k} {statistics.median(s[node]['cost_us_per_tick'][k] for s in summaries):.0f}"
                                  for k in costs)
                print(f"    {node} µs a tick: {parts}")


if __name__ == "__main__":
    main()
