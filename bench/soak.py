"""Soak: one long realtime co-simulation over the bus (default 1 h; not in CI), with authentication on.

Reports deadline misses, late commands, watchdog trips, frames lost or rejected, the latency and jitter
percentiles, and the memory of both node processes sampled every --sample seconds (RSS from /proc):
start, end, peak and the growth per hour. Part of the growth is by design: each node keeps its per-tick
log in preallocated arrays whose pages the kernel commits as they are written (about 100–200 bytes per
tick and node), and the timing samples (a float per tick); the report prints that expectation beside
the measurement, so that a leak shows as the difference.

    python bench/soak.py                      # 1 h
    python bench/soak.py --minutes 10 --out out/soak

The law is TJ by default (``--set controller.law=mtj`` for the scenario's own): a realtime run on a
loaded machine applies many commands a tick late, and MTJ at the paper's Table II gains is unstable with
one tick of delay (spectral radius 1.256, ``mtjsim analyze example1 --delay``) — its arm diverges until
the readings clip at the frames' range, which says nothing about the rig's plumbing this measures.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time
from pathlib import Path

from mtjsim import scenarios
from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> dict[int, str]:
    """Living child processes of `pid`: their pid and command line."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            found[int(entry)] = cmd
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--out", default="out/soak")
    ap.add_argument("--sample", type=float, default=10.0, help="seconds between memory samples")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    out = Path(args.out)
    s = load_scenario(scenarios.path("example1"), ["timing.mode=realtime", f"timing.duration={args.minutes * 60:g}",
                                                   "bus.interface=auto", "controller.law=tj", *args.set])
    plan = make_plan(s)
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(r=run(plan, out, plots=False)), daemon=True)
    t0 = time.monotonic()
    thread.start()
    samples: dict[str, list[tuple[float, int]]] = {"plant": [], "controller": []}
    while thread.is_alive():
        thread.join(args.sample)
        now = time.monotonic() - t0
        for pid, cmd in children(os.getpid()).items():
            role = "plant" if " plant " in cmd else "controller" if " controller " in cmd else None
            kib = rss_kib(pid)
            if role and kib is not None:
                samples[role].append((now, kib))
    r = result["r"]
    summary = r.summary
    ticks = max(summary["ticks"], 1)
    memory = {}
    for role, xs in samples.items():
        if len(xs) < 2:
            continue
        (t_a, a), (t_b, b) = xs[1], xs[-1]  # from the second sample: after start-up (imports, FMU, buffers)
        hours = max(t_b - t_a, 1e-9) / 3600
        memory[role] = {"rss_start_MiB": a / 1024, "rss_end_MiB": b / 1024,
                        "rss_peak_MiB": max(k for _, k in xs) / 1024,
                        "growth_MiB_per_h": (b - a) / 1024 / hours, "samples": len(xs)}
    lost = {"e2e_lost": summary.get("frames_lost", 0), "transport_discarded": summary.get("transport_discarded", 0),
            "e2e_rejected": summary.get("e2e_rejected", 0), "auth_rejected": summary.get("auth_rejected", 0)}
    report = {
        "completed": r.ok, "failure": r.failure, "law": summary["law"], "sim_s": summary["sim_s"],
        "ticks": summary["ticks"], "rms_error_steady_m": summary.get("rms_error_steady_m"),
        "sensor_clipped_ticks": summary.get("sensor_clipped_ticks"),
        "stuck_sensor_ticks": summary.get("stuck_sensor_ticks"),
        "run_wall_s": summary.get("run_wall_s"), "interface": summary.get("interface"),
        "security": summary.get("security"),
        "deadline_misses": summary.get("deadline_misses"),
        "deadline_miss_share": summary.get("deadline_misses", 0) / ticks,
        "late_commands": summary.get("late_commands"), "watchdog_trips": summary.get("watchdog_trips"),
        "frames_tx": summary.get("frames_tx"), "frames_rx": summary.get("frames_rx"), "frames": lost,
        "timing": summary.get("timing"), "memory": memory,
        "expected_log_growth_MiB_per_h": 200 * 100 * 3600 / 2**20,  # ~200 B a tick and node at 100 ticks/s
        "degraded_reasons": summary.get("degraded_reasons"),
    }
    (out / "soak.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
