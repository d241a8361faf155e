"""Sweep throughput: points per minute serially (one after the other in this process, no cluster), on
the default LocalCluster (one worker per core) and against the number of workers, for in-process
points and for points over the bus (two node processes each, udp_multicast on fresh ff11:: groups).

    python bench/sweep.py [--points 16] [--duration 5] [--workers 1,2]

Each figure is the whole sweep's wall time (cluster start-up excluded: it is shown apart) for
``--points`` points of ``--duration`` simulated seconds of the paper's Example 1 (MTJ), every point a
different Kp; the points' files are written as ``mtjsim sweep`` writes them. Asserts nothing.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mtjsim.studies.sweep_run import cpu_count, run_sweep
from mtjsim.studies.sweep_spec import load_sweep


def sweep_file(folder: Path, engine: str, points: int, duration: float) -> Path:
    kps = ", ".join(f"{20 + i}" for i in range(points))
    bus = ', "bus.interface=udp_multicast"' if engine == "can" else ""
    path = folder / f"bench_{engine}.toml"
    path.write_text(f'scenario = "example1"\nset = ["engine={engine}", "timing.duration={duration}"{bus}]\n'
                    f'[grid]\n"controller.kp" = [{kps}]\n')
    return path


def measure(folder: Path, engine: str, points: int, duration: float, how: str, workers: int | None) -> dict:
    sweep = load_sweep(sweep_file(folder, engine, points, duration))
    out = folder / f"out-{engine}-{how}-{workers}"
    t0 = time.perf_counter()
    r = run_sweep(sweep, out, serial=how == "serial", workers=workers, progress=False, report=False)
    total = time.perf_counter() - t0
    first = min(rec["started"] for rec in r.records)
    last = max(rec["ended"] for rec in r.records)
    busy = last - first  # from the first point's start to the last one's end: the cluster's start-up excluded
    return {"ok": r.counts["ok"], "points": points, "busy_s": busy, "total_s": total, "per_min": points / busy * 60,
            "executor": r.executor}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--workers", default="1,2", help="LocalCluster sizes to measure besides the default")
    args = ap.parse_args()
    sizes = [int(w) for w in args.workers.split(",") if w]
    cores = cpu_count()
    print(f"{args.points} points × {args.duration:g} s of Example 1 (MTJ) each; this machine: {cores} cores")
    print(f"{'engine':8} {'executor':48} {'points/min':>10} {'busy s':>8} {'total s':>8} {'ok':>4}")
    with tempfile.TemporaryDirectory(prefix="mtjsim-bench-sweep-") as tmp:
        folder = Path(tmp)
        for engine in ("inproc", "can"):
            runs = [("serial", None), ("cluster", None), *(("cluster", n) for n in sizes if n != cores)]
            for how, n in runs:
                m = measure(folder, engine, args.points, args.duration, how, n)
                label = m["executor"] + (" (default)" if how == "cluster" and n is None else "")
                print(f"{engine:8} {label:48} {m['per_min']:10.1f} {m['busy_s']:8.1f} {m['total_s']:8.1f} "
                      f"{m['ok']:>4}", flush=True)


if __name__ == "__main__":
    main()
