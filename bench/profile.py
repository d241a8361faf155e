"""Flame graphs of mtjsim's tick loops: py-spy samples a whole ``mtjsim run`` (the runner and, over the bus,
both nodes: ``--subprocesses``) and writes an SVG per case into ``--out``:

- ``example1_bus.svg``: the 2-link arm in lockstep over udp_multicast (runner, plant node, controller node);
- ``example1_inproc.svg``: the 2-link arm in the in-process engine (one process);
- ``example2_bus.svg``: the 14-DOF free-flyer in lockstep over udp_multicast.

Each run is ``python -m mtjsim run SCENARIO --no-plots`` of ``--duration`` simulated seconds (default: 10 s
over the bus, 100 s in-process, whose loop is otherwise over before the sampler sees it); the graphs include
the start-up (imports, the FMU's unpacking), the narrow towers beside the tick loop. py-spy needs to ptrace
the processes (root, or CAP_SYS_PTRACE); it comes with the test extra (``pip install -e '.[test]'``).

    python bench/profile.py [--out bench/out] [--duration S] [--rate HZ] [--only NAME,…]

Exits 2 if py-spy is not installed, 1 if a profiled run failed.
"""

# (Run as a script, this file's folder is first on sys.path and its name hides the standard library's
# `profile` module in this process: it imports nothing that needs it.)

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# name → (scenario, --set overrides, default simulated seconds)
CASES = {"example1_bus": ("example1", ["bus.interface=udp_multicast"], 10.0),
         "example1_inproc": ("example1", ["engine=inproc"], 100.0),
         "example2_bus": ("example2", ["bus.interface=udp_multicast"], 10.0)}


def py_spy() -> str | None:
    """py-spy beside this Python (a venv not activated) or on PATH."""
    beside = Path(sys.executable).parent / "py-spy"
    return str(beside) if beside.exists() else shutil.which("py-spy")


def record(spy: str, name: str, out: Path, work: Path, duration: float | None, rate: int) -> bool:
    scenario, sets, default = CASES[name]
    seconds = default if duration is None else duration
    run_dir = work / name
    argv = [sys.executable, "-m", "mtjsim", "run", scenario, *(a for s in sets for a in ("--set", s)),
            "--set", f"timing.duration={seconds:g}", "--out", str(run_dir), "--no-plots"]
    svg = out / f"{name}.svg"
    t0 = time.perf_counter()
    done = subprocess.run([spy, "record", "--subprocesses", "--format", "flamegraph", "--rate", str(rate),
                           "-o", str(svg), "--", *argv], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    summary = run_dir / "summary.json"
    if done.returncode != 0 or not svg.exists() or not summary.exists():
        print(f"{name}: failed (py-spy exit {done.returncode}):\n{done.stdout[-2000:]}{done.stderr[-2000:]}",
              file=sys.stderr)
        return False
    s = json.loads(summary.read_text())
    samples = [line for line in (done.stdout + done.stderr).splitlines() if "Samples:" in line]
    print(f"{name}: {svg} ({scenario}, {seconds:g} s simulated, loop {s['wall_s']:.2f} s, whole run {wall:.1f} s "
          f"under py-spy at {rate} Hz; {samples[-1].split('. ', 1)[-1] if samples else 'samples not reported'})")
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out",
                    help="where the SVGs go (default: bench/out beside this script)")
    ap.add_argument("--duration", type=float, help="simulated seconds of every run (default: per case, 10 or 100)")
    ap.add_argument("--rate", type=int, default=100, help="py-spy's samples per second (default 100)")
    ap.add_argument("--only", metavar="NAME[,NAME]", help=f"these cases only: {', '.join(CASES)}")
    args = ap.parse_args()
    names = args.only.split(",") if args.only else list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"no case {', '.join(unknown)}; cases: {', '.join(CASES)}")
    spy = py_spy()
    if spy is None:
        print("py-spy is not installed (pip install py-spy, or the test extra: pip install -e '.[test]')",
              file=sys.stderr)
        sys.exit(2)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as work:
        ok = [record(spy, name, args.out, Path(work), args.duration, args.rate) for name in names]
    sys.exit(0 if all(ok) else 1)


if __name__ == "__main__":
    main()
