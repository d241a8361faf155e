"""``python -m bench [--quick] [--json FILE] [--compare OLD.json] [--only SECTION,…]``: mtjsim's figures, each
ratio measured side by side in one run.

Prints each section's figures as a JSON line, then one table of the headline figures beside issue 15's
targets, met or missed (with ``--compare``, an earlier ``--json`` file's figures in a "before" column, –
where it has none), and writes all figures as JSON (``--json``). Nothing here asserts a speed: ``--quick``
(CI, under a minute) fails only if the program errors. Sections:

- ``loop``: real-time factor of the in-process engine and of the lockstep co-simulation over
  udp_multicast (as ``mtjsim run`` does it: two processes, each recording its frames) and virtual, the
  runs interleaved, medians (``realtime_factor_inproc_2link``, ``realtime_factor_bus_2link``,
  ``bus_over_inproc_2link``); with it, where each node's tick goes over udp_multicast, from the nodes'
  own counters (``per_tick``, summary.json's ``cost_us_per_tick``), and the nodes' peak RSS (``rss_kb``);
- ``loop_14dof``: the same for the 14-DOF free-flyer of Example 2 (in-process and udp_multicast:
  ``realtime_factor_inproc_14dof``, ``realtime_factor_bus_14dof``, ``bus_over_inproc_14dof``);
- ``loop_14dof_fd``: the same with ``bus.fd = true`` (4 frames a tick instead of 23), both runs with it
  (``realtime_factor_inproc_14dof_fd``, ``realtime_factor_bus_14dof_fd``, ``bus_over_inproc_14dof_fd``);
- ``around_loop``: a whole ``mtjsim run`` (a subprocess, as a user types it) minus its tick loop, with and
  without plots, and the peak RSS of its processes;
- ``realtime``: a realtime run idle and with one core loaded: tick jitter, deadline misses, latency; beside
  each, the machine's own floor for as long under the same load (``machine``: the sleep overshoot of a
  drift-free 10 ms WallClock loop doing nothing, the gaps a pure busy loop sees), to tell the program's
  jitter from the machine's;
- ``wire``: what ``bus.timing = "wire"`` costs: the wall time of a lockstep run with it over the same run on the
  ideal bus, in process and over udp_multicast, for the 2-link arm and the free flyer, the runs interleaved,
  medians (``wire_over_ideal_inproc_2link``, ``wire_over_ideal_bus_2link``, ``…_14dof``);
- ``bus_load``: bits per tick on the bus per frame format (classical, FD) against the unstuffed minimum
  of the same frames and the bare signal bits;
- ``controller_cost``: µs per tick of TJ, MTJ and CT on generated planar N-link chains (N = 2 … 64) with
  a square N-row task (the x, y of N/2 sites), split into the law's own arithmetic and the MuJoCo model
  evaluation it asks for, the fitted growth exponents beside the paper's Table I (TJ 3N², MTJ 3N² + 2,
  MB 2N³ + 7N² multiplications); TJ and MTJ on the 2-D task (the end effector's x, y) too.

Runs from the checkout (``python -m bench``) or anywhere (``python path/to/bench/__main__.py``); it
imports only the installed mtjsim packages.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan

SCENARIO = "example1"  # the 2-link arm: the around-the-loop, realtime and bus-load sections run it
NODES = ("plant", "controller")
# the loop sections: label → (scenario, how it is run, settings of every run); "inproc" is the in-process engine,
# the others bus interfaces of the lockstep co-simulation
LOOPS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "2link": ("example1", ("inproc", "udp_multicast", "virtual"), ()),
    "14dof": ("example2", ("inproc", "udp_multicast"), ()),
    "14dof_fd": ("example2", ("inproc", "udp_multicast"), ("bus.fd=true",))}
SHORT = {"inproc": "inproc", "udp_multicast": "bus", "virtual": "virtual"}


def _run(scenario: str, out: Path, *sets: str) -> dict:
    r = run(make_plan(load_scenario(scenario, list(sets))), out, plots=False)
    if not r.ok:
        raise RuntimeError(f"bench run of {scenario} failed: {r.failure}")
    return r.summary


def _engine(kind: str) -> list[str]:
    return ["engine=inproc"] if kind == "inproc" else [f"bus.interface={kind}"]


def loop(tmp: Path, label: str, ticks: int, repeat: int) -> dict:
    """Real-time factor of one scenario in-process and in lockstep over each bus interface, the runs
    interleaved, medians of the tick loops' wall times; where each node's tick goes over udp_multicast
    (the nodes' own counters, the median of the runs part by part) and the nodes' peak RSS (the largest)."""
    scenario, kinds, sets = LOOPS[label]
    sim = ticks * load_scenario(scenario, list(sets)).timing.dt
    walls: dict[str, list[float]] = {k: [] for k in kinds}
    parts: dict[str, dict[str, list[float]]] = {n: {} for n in NODES}
    rss = dict.fromkeys(NODES, 0)
    for r in range(repeat):
        for kind in kinds:
            s = _run(scenario, tmp / f"loop-{label}-{kind}-{r}", *sets, *_engine(kind), f"timing.duration={sim}")
            walls[kind].append(s["wall_s"])
            if kind == "udp_multicast":
                for n in NODES:
                    for part, us in s[n]["cost_us_per_tick"].items():
                        parts[n].setdefault(part, []).append(us)
                    rss[n] = max(rss[n], s[n]["max_rss_kb"])
    med = {k: statistics.median(v) for k, v in walls.items()}
    per_tick = {n: {part: statistics.median(v) for part, v in by_part.items()} for n, by_part in parts.items()}
    return {"scenario": scenario, "ticks": ticks, "repeat": repeat,
            **{f"realtime_factor_{SHORT[k]}_{label}": sim / med[k] for k in kinds},
            f"bus_over_inproc_{label}": med["udp_multicast"] / med["inproc"],
            "us_per_tick": {k: v / ticks * 1e6 for k, v in med.items()},
            "per_tick": per_tick, "per_tick_accounted_us": {n: sum(p.values()) for n, p in per_tick.items()},
            "rss_kb": rss}


def wire(tmp: Path, ticks: int, repeat: int) -> dict:
    """bus.timing = wire against the ideal bus: the tick loops' wall times, interleaved runs, medians."""
    out: dict = {"ticks": ticks, "repeat": repeat}
    for label, scenario in (("2link", "example1"), ("14dof", "example2")):
        sim = ticks * load_scenario(scenario).timing.dt
        for kind in ("inproc", "udp_multicast"):
            walls: dict[str, list[float]] = {"ideal": [], "wire": []}
            for r in range(repeat):
                for timing in walls:
                    s = _run(scenario, tmp / f"wire-{label}-{kind}-{timing}-{r}", *_engine(kind),
                             f"bus.timing={timing}", f"timing.duration={sim}")
                    walls[timing].append(s["wall_s"])
            med = {k: statistics.median(v) for k, v in walls.items()}
            out[f"wire_over_ideal_{SHORT[kind]}_{label}"] = med["wire"] / med["ideal"]
            out[f"us_per_tick_{SHORT[kind]}_{label}"] = {k: v / ticks * 1e6 for k, v in med.items()}
    return out


# Runs argv[2:] and writes "seconds peak_rss_kb" to argv[1]: the peak of the process tree from wait4, taken here in
# a small process because a child's ru_maxrss starts at its spawner's RSS (Linux carries it over the exec), which
# for a child of the bench would be the bench's own.
_MEASURE = """import os, subprocess, sys, time
t0 = time.perf_counter()
p = subprocess.Popen(sys.argv[2:], stdin=subprocess.DEVNULL)
_, status, usage = os.wait4(p.pid, 0)
seconds = time.perf_counter() - t0
open(sys.argv[1], "w").write(f"{seconds} {usage.ru_maxrss}")
sys.exit(os.waitstatus_to_exitcode(status))
"""


def _mtjsim(argv: list[str]) -> tuple[float, int]:
    """Runs ``python -m mtjsim ARGV`` as a user types it (no PYTHONPATH); its wall seconds and the peak RSS (kB)
    of its process tree (the runner's or a node's, whichever was largest)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    with tempfile.TemporaryDirectory() as work:
        figures = Path(work) / "measured"
        done = subprocess.run([sys.executable, "-c", _MEASURE, str(figures), sys.executable, "-m", "mtjsim", *argv],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"mtjsim {' '.join(argv)} exited {done.returncode}: "
                               f"{done.stderr.decode(errors='replace')[-2000:]}")
        seconds, rss = figures.read_text().split()
    return float(seconds), int(rss)


def around_loop(tmp: Path, ticks: int) -> dict:
    """A whole `mtjsim run` as a subprocess, minus the tick loop it reports; the peak RSS of its processes."""
    out = {}
    for label, sets in (("inproc", ["--set", "engine=inproc"]), ("bus", ["--set", "bus.interface=udp_multicast"])):
        for plots in (False, True):
            folder = tmp / f"around-{label}-{plots}"
            total, rss = _mtjsim(["run", SCENARIO, *sets, "--set", f"timing.duration={ticks * 0.01}",
                                  "--out", str(folder), *([] if plots else ["--no-plots"])])
            s = json.loads((folder / "summary.json").read_text())
            case = f"{label}{'_plots' if plots else ''}"
            out[f"around_loop_s_{case}"] = total - s["wall_s"]
            out[f"total_s_{case}"] = total
            out[f"peak_rss_kb_{case}"] = rss
    return out


def _spin() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def machine_floor(ticks: int, dt: float, *, wall_clock=None, clock=time.perf_counter) -> dict:
    """The machine itself over as long as a realtime run, with no program in the way: (a) a drift-free dt
    loop on bridge.clock's WallClock that does no work, as the plant node waits for its ticks: how late each
    tick wakes (the sleep's overshoot) and the ticks a whole period late (a deadline miss, as the node counts
    them); (b) a pure busy loop reading perf_counter: the gaps between consecutive reads (the process or the
    vCPU descheduled), how many exceed 0.5 ms, and per dt window the largest gap (p99 and max over the windows,
    comparable with the tick jitter). `wall_clock` (a WallClock(dt) by default) and `clock` (perf_counter) are
    injectable for tests."""
    from bridge.clock import WallClock

    wall_clock = wall_clock or WallClock(dt)
    late = np.array([wall_clock.wait(n) for n in range(ticks)])
    clock_now = clock
    start = prev = clock_now()
    end = start + ticks * dt
    gaps = []  # (since start, gap) of the gaps above 10 µs: below that the loop is just running
    while prev < end:
        now = clock_now()
        if now - prev > 1e-5:
            gaps.append((now - start, now - prev))
        prev = now
    worst = np.zeros(ticks)
    for at, gap in gaps:
        w = min(int(at / dt), ticks - 1)
        worst[w] = max(worst[w], gap)
    return {"seconds": ticks * dt,
            "sleep_overshoot_p50_ms": float(np.percentile(late, 50)) * 1e3,
            "sleep_overshoot_p99_ms": float(np.percentile(late, 99)) * 1e3,
            "sleep_overshoot_max_ms": float(late.max()) * 1e3, "sleep_deadline_misses": int(np.sum(late > dt)),
            "busy_gaps_over_0_5ms": sum(g > 5e-4 for _, g in gaps),
            "busy_gap_p99_ms": float(np.percentile(worst, 99)) * 1e3, "busy_gap_max_ms": float(worst.max()) * 1e3}


def realtime(tmp: Path, ticks: int) -> dict:
    """A realtime run of the 2-link arm over udp_multicast, idle and with one core kept busy by a spinning
    process: the plant's tick jitter, deadline misses, latency; and beside each, the machine's own floor
    under the same load for the same time (:func:`machine_floor`)."""
    dt = load_scenario(SCENARIO).timing.dt
    out = {}
    for label in ("idle", "one_core_loaded"):
        spinner = _spin() if label != "idle" else None
        try:
            s = run(make_plan(load_scenario(SCENARIO, ["bus.interface=udp_multicast", "timing.mode=realtime",
                                                       f"timing.duration={ticks * dt}"])),
                    tmp / f"rt-{label}", plots=False).summary
            floor = machine_floor(ticks, dt)
        finally:
            if spinner is not None:
                spinner.kill()
                spinner.wait()
        t = s["timing"]
        out[label] = {"ticks": s["ticks"], "tick_jitter_p50_ms": t["plant_tick_lateness_us"].get("p50", math.nan) / 1e3,
                      "tick_jitter_p99_ms": t["plant_tick_lateness_us"].get("p99", math.nan) / 1e3,
                      "tick_jitter_max_ms": t["plant_tick_lateness_us"].get("max", math.nan) / 1e3,
                      "deadline_misses": s["deadline_misses"], "late_commands": s.get("late_commands", 0),
                      "latency_p50_ms": t["latency_us"].get("p50", math.nan) / 1e3,
                      "latency_p99_ms": t["latency_us"].get("p99", math.nan) / 1e3, "degraded": s["degraded"],
                      "machine": floor}
    return out


def bus_load(tmp: Path) -> dict:
    from bridge.framelog import merge, read_records
    from bridge.recorder import frame_bits

    out = {}
    for fd in (False, True):
        s = _run(SCENARIO, tmp / f"load-{fd}", "bus.interface=virtual", "timing.duration=1",
                 f"bus.fd={str(fd).lower()}")
        recs = merge({n: read_records(tmp / f"load-{fd}" / "nodes" / f"{n}_frames.bin")
                      for n in ("plant", "controller")}).frames
        ticks = s["ticks"]
        bits = sum(frame_bits(r.message()) for r in recs) / ticks
        unstuffed = sum((47 if not r.is_fd else 67) + 8 * len(r.data) for r in recs) / ticks
        out["fd" if fd else "classical"] = {"bus_load": s["bus_load"], "bits_per_tick": bits,
                                            "unstuffed_bits_per_tick": unstuffed, "frames_per_tick": len(recs) / ticks}
    # the bare signals of one tick: SYNC's 32-bit tick, q (28 bit) and qd (20 bit) of 2 joints, 2 torques of 24
    out["signal_bits_per_tick"] = 32 + 2 * (28 + 20) + 2 * 24
    return out


def _chain_xml(n: int) -> str:
    """A planar chain of n hinges, 2 m long, a site at the end of every second link (s0, s1, …: the square
    task's points) and the end effector at the tip (the 2-D task's)."""
    link = 2.0 / n
    bodies, close = [], []
    for i in range(n):
        site = f'<site name="s{i // 2}" pos="{link} 0 0"/>' if i % 2 else ""
        bodies.append(f'<body name="l{i}" pos="{0 if i == 0 else link} 0 0"><joint name="j{i}" type="hinge" '
                      f'axis="0 0 1"/><geom type="capsule" fromto="0 0 0 {link} 0 0" size="0.02" mass="1"/>{site}')
        close.append("</body>")
    site = f'<site name="end_effector" pos="{link} 0 0"/>'
    return (f'<mujoco model="chain{n}"><option gravity="0 0 0"/><worldbody>{"".join(bodies)}{site}'
            f'{"".join(close)}</worldbody></mujoco>')


def square_task(n: int) -> str:
    """N task rows from the registered blocks: the x, y positions of the N/2 sites along the chain. J is block
    lower-triangular, its 2 × 2 diagonal blocks those of a 2-link arm (regular when the odd joints are bent)."""
    return "; ".join(f"position s{k} xy" for k in range(n // 2))


class _Replay:
    """A robot model that hands back evaluations made beforehand (x, J, J̇q̇, H, C of each state): a law timed
    on it costs its own arithmetic only, none of MuJoCo's."""

    def __init__(self, model, states):
        self.nv, self.ntask = model.nv, model.ntask
        self.evals = {id(q): model.evaluate(q, qd, dynamics=True) for q, qd in states}

    def evaluate(self, q, qd, *, dynamics=False):
        return self.evals[id(q)]


def _us_per_call(step, states, calls: int) -> float:
    """Best of 3 of µs per call of step(q, q̇, memory) → memory over `calls` calls, cycling the states."""
    best = math.inf
    for _ in range(3):
        memory = None
        t0 = time.perf_counter()
        for i in range(calls):
            q, qd = states[i % len(states)]
            memory = step(q, qd, memory)
        best = min(best, (time.perf_counter() - t0) / calls * 1e6)
    return best


def _str_keys(v):
    """JSON's keys: the sizes N as strings."""
    return {str(k): _str_keys(x) for k, x in v.items()} if isinstance(v, dict) else v


def _exponents(by_n: dict[int, float]) -> dict[str, float]:
    """The slope of log(µs) against log(N) fitted over N ≥ 8 (all N if fewer than two are), and between
    the two largest N (the growth where the overhead of a numpy call matters least)."""
    ns = np.array(sorted(by_n))
    big = ns[ns >= 8] if np.sum(ns >= 8) >= 2 else ns
    us = np.log([by_n[k] for k in ns])
    return {"fit": float(np.polyfit(np.log(big), np.log([by_n[k] for k in big]), 1)[0]),
            "largest_pair": float((us[-1] - us[-2]) / (np.log(ns[-1]) - np.log(ns[-2])))}


PAPER_TABLE_I = {"tj": {"multiplications": "3N²", "additions": "3N² − 2N", "growth": 2},
                 "mtj": {"multiplications": "3N² + 2", "additions": "3N² − N + 1", "growth": 2},
                 "mb (ct)": {"multiplications": "2N³ + 7N²", "additions": "2N³ + 5N² − 4N", "growth": 3},
                 "note": "J⁻¹ and J̇ taken as available symbolically, not counted"}


def controller_cost(tmp: Path, sizes: tuple[int, ...], calls: int) -> dict:
    """µs per tick of the laws on generated planar N-link chains. On the square task (N rows) TJ, MTJ and CT:
    the whole law.compute, the law's own arithmetic (on replayed model evaluations) and the MuJoCo model
    evaluation the law asks for (kinematics: x, J, J̇q̇; dynamics: those and H, C); on the 2-D task (the end
    effector's x, y) TJ and MTJ whole. Exponents fitted over N ≥ 8."""
    from controller.ct import CtOptions
    from controller.law import LawConfig
    from controller.laws import make_law
    from controller.robot_model import RobotModel
    from controller.trajectory import Hold

    rng = np.random.default_rng(0)
    square = {"law_us": {"tj": {}, "mtj": {}, "ct": {}}, "arithmetic_us": {"tj": {}, "mtj": {}, "ct": {}},
              "model_us": {"kinematics": {}, "dynamics": {}}, "cond_J_max": {}, "ct_ill_conditioned_states": {}}
    task_2d: dict[str, dict[int, float]] = {"tj": {}, "mtj": {}}
    for n in sizes:
        path = tmp / f"chain{n}.xml"
        path.write_text(_chain_xml(n))
        states = []
        for _ in range(50):
            q = rng.normal(0, 0.3, n)
            q[1::2] = rng.choice([-1.0, 1.0], n // 2) * rng.uniform(0.5, 1.2, n // 2)  # the 2 × 2 blocks regular
            states.append((q, rng.normal(0, 0.5, n)))
        for task, laws, by_law in ((square_task(n), ("tj", "mtj", "ct"), square["law_us"]),
                                   ("", ("tj", "mtj"), task_2d)):
            model = RobotModel(path, task=task)
            ref = Hold(tuple(np.full(model.ntask, 0.5))).sample(0.0)
            config = LawConfig(kp=np.full(model.ntask, 30.0), kd=np.full(model.ntask, 60.0))
            for name in laws:
                law = make_law(name, model, config)
                by_law[name][n] = _us_per_call(lambda q, qd, m, law=law, ref=ref: law.compute(0.0, q, qd, ref, m)[1],
                                               states, calls)
            if not task:
                continue
            replay = _Replay(model, states)
            for name in laws:
                law = make_law(name, replay, config)
                square["arithmetic_us"][name][n] = _us_per_call(
                    lambda q, qd, m, law=law, ref=ref: law.compute(0.0, q, qd, ref, m)[1], states, calls)
            for kind, dynamics in (("kinematics", False), ("dynamics", True)):
                square["model_us"][kind][n] = _us_per_call(
                    lambda q, qd, m, d=dynamics, model=model: model.evaluate(q, qd, dynamics=d), states, calls)
            conds = [np.linalg.cond(ev.J) for ev in replay.evals.values()]
            square["cond_J_max"][n] = float(max(conds))
            square["ct_ill_conditioned_states"][n] = int(sum(not c <= CtOptions().ct_cond_max for c in conds))
    exponents = {f"{group}_{k}": _exponents(d) for group in ("law_us", "arithmetic_us", "model_us")
                 for k, d in square[group].items()}
    fit_over = [n for n in sizes if n >= 8] if sum(n >= 8 for n in sizes) >= 2 else list(sizes)
    return {"square_task": {**_str_keys(square), "exponents": exponents, "fit_over": fit_over},
            "task_2d": {"law_us": _str_keys(task_2d), "exponents": {k: _exponents(d) for k, d in task_2d.items()}},
            "paper_table_I": PAPER_TABLE_I,
            "what": {"law_us": "the whole law.compute per tick: MuJoCo model evaluation + the law's arithmetic",
                     "arithmetic_us": "the law's own arithmetic on given x, J, J̇q̇ (and H, C for CT): CT's "
                                      "includes cond(J) (an SVD) and the LU solve with J, both O(N³), which "
                                      "Table I leaves out",
                     "model_us": "RobotModel.evaluate: kinematics (TJ, MTJ: x, J, J̇q̇ of N/2 position blocks) "
                                 "and dynamics (CT: those and H, C)",
                     "square_task": "N rows: the x, y of N/2 sites along the chain (CT needs a square J)",
                     "task_2d": "2 rows: the end effector's x, y (J is 2 × N: the law's arithmetic is O(N))",
                     "exponents": "slope of log µs against log N, fitted over N ≥ 8 and between the two largest N: "
                                  "Table I's growth is 2 (TJ, MTJ) and 3 (MB/CT) in the arithmetic; the "
                                  "overhead of each numpy call (µs) flattens it at these N"}}


# The headline figures, with issue 15's targets: (label, where in the figures, (comparison, value) or None)
HEADLINES = (
    ("2-link in-process, × real time", ("loop", "realtime_factor_inproc_2link"), (">=", 200)),
    ("2-link lockstep over udp_multicast, × real time", ("loop", "realtime_factor_bus_2link"), (">=", 60)),
    ("2-link bus wall time / in-process", ("loop", "bus_over_inproc_2link"), ("<=", 2)),
    ("14-DOF in-process, × real time", ("loop_14dof", "realtime_factor_inproc_14dof"), None),
    ("14-DOF lockstep over udp_multicast, × real time", ("loop_14dof", "realtime_factor_bus_14dof"), (">=", 15)),
    ("14-DOF bus wall time / in-process", ("loop_14dof", "bus_over_inproc_14dof"), None),
    ("14-DOF, bus.fd = true: lockstep over udp_multicast, × real time",
     ("loop_14dof_fd", "realtime_factor_bus_14dof_fd"), None),
    ("14-DOF, bus.fd = true: bus wall time / in-process", ("loop_14dof_fd", "bus_over_inproc_14dof_fd"), ("<=", 2)),
    ("bus.timing = wire / ideal, 2-link in-process", ("wire", "wire_over_ideal_inproc_2link"), ("<=", 1.10)),
    ("bus.timing = wire / ideal, 2-link over udp_multicast", ("wire", "wire_over_ideal_bus_2link"), ("<=", 1.10)),
    ("bus.timing = wire / ideal, 14-DOF in-process", ("wire", "wire_over_ideal_inproc_14dof"), ("<=", 1.10)),
    ("bus.timing = wire / ideal, 14-DOF over udp_multicast", ("wire", "wire_over_ideal_bus_14dof"), ("<=", 1.10)),
    ("realtime idle: tick jitter p99, ms", ("realtime", "idle", "tick_jitter_p99_ms"), ("<=", 0.5)),
    ("realtime idle: deadline misses", ("realtime", "idle", "deadline_misses"), ("==", 0)),
    ("  machine idle: 10 ms sleep overshoot p99, ms", ("realtime", "idle", "machine", "sleep_overshoot_p99_ms"),
     None),
    ("  machine idle: sleep loop's deadline misses", ("realtime", "idle", "machine", "sleep_deadline_misses"), None),
    ("  machine idle: busy-loop gap max, ms", ("realtime", "idle", "machine", "busy_gap_max_ms"), None),
    ("realtime one core loaded: tick jitter p99, ms", ("realtime", "one_core_loaded", "tick_jitter_p99_ms"), None),
    ("realtime one core loaded: deadline misses", ("realtime", "one_core_loaded", "deadline_misses"), None),
    ("  machine loaded: 10 ms sleep overshoot p99, ms",
     ("realtime", "one_core_loaded", "machine", "sleep_overshoot_p99_ms"), None),
    ("around the loop, in-process (no plots), s", ("around_loop", "around_loop_s_inproc"), ("<=", 0.5)),
    ("around the loop, over the bus (no plots), s", ("around_loop", "around_loop_s_bus"), ("<=", 1.0)),
    ("around the loop, in-process with plots, s", ("around_loop", "around_loop_s_inproc_plots"), None),
    ("around the loop, over the bus with plots, s", ("around_loop", "around_loop_s_bus_plots"), None),
    ("TJ arithmetic growth exponent, N ≥ 8 (Table I: 2)",
     ("controller_cost", "square_task", "exponents", "arithmetic_us_tj", "fit"), None),
    ("MTJ arithmetic growth exponent, N ≥ 8 (Table I: 2)",
     ("controller_cost", "square_task", "exponents", "arithmetic_us_mtj", "fit"), None),
    ("CT arithmetic growth exponent, N ≥ 8 (Table I MB: 3)",
     ("controller_cost", "square_task", "exponents", "arithmetic_us_ct", "fit"), None),
)
COMPARE = {">=": lambda a, b: a >= b, "<=": lambda a, b: a <= b, "==": lambda a, b: a == b}
SIGN = {">=": "≥", "<=": "≤", "==": "="}


def _at(figures: dict | None, path: tuple[str, ...]):
    for key in path:
        if not isinstance(figures, dict) or key not in figures:
            return None
        figures = figures[key]
    return figures


def _cell(v) -> str:
    if v is None:
        return "–"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def table(figures: dict, before: dict | None = None) -> str:
    """The headline figures beside their targets, met or missed (– where a figure is missing); with `before`
    (an earlier ``--json``), its figures in a column of their own."""
    head = ["figure", *(["before"] if before is not None else []), "now", "target", "met"]
    rows = []
    for label, path, target in HEADLINES:
        now = _at(figures, path)
        met = aim = ""
        if target is not None:
            op, value = target
            met = "–" if now is None else "met" if COMPARE[op](now, value) else "missed"
            aim = f"{SIGN[op]} {value:g}"
        rows.append([label, *([_cell(_at(before, path))] if before is not None else []), _cell(now), aim, met])
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]

    def line(cells):
        return "  ".join(c.ljust(w) if i == 0 or i == len(cells) - 1 else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True))).rstrip()

    return "\n".join([line(head), line(["-" * w for w in widths]), *(line(r) for r in rows)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI-sized: under a minute, fails only on an error")
    ap.add_argument("--json", metavar="FILE", help="write the figures here")
    ap.add_argument("--compare", metavar="OLD.json", help="an earlier --json: the table's 'before' column")
    ap.add_argument("--only", metavar="SECTION[,SECTION]", help="run these sections only")
    args = ap.parse_args()
    before = None
    if args.compare:
        try:
            before = json.loads(Path(args.compare).read_text())
        except (OSError, ValueError) as exc:
            ap.error(f"--compare {args.compare}: {exc}")
    q = args.quick
    figures: dict = {"quick": q, "cpus": os.cpu_count(), "load_average": os.getloadavg()}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        steps = [("loop", lambda: loop(tmp, "2link", 200 if q else 2000, 1 if q else 3)),
                 ("loop_14dof", lambda: loop(tmp, "14dof", 100 if q else 1000, 1 if q else 3)),
                 ("loop_14dof_fd", lambda: loop(tmp, "14dof_fd", 100 if q else 1000, 1 if q else 3)),
                 ("wire", lambda: wire(tmp, 100 if q else 1000, 1 if q else 3)),
                 ("around_loop", lambda: around_loop(tmp, 100 if q else 1000)),
                 ("realtime", lambda: realtime(tmp, 200 if q else 6000)),
                 ("bus_load", lambda: bus_load(tmp)),
                 ("controller_cost", lambda: controller_cost(tmp, (2, 8, 16) if q else (2, 4, 8, 16, 32, 64),
                                                             100 if q else 2000))]
        only = set(args.only.split(",")) if args.only else {key for key, _ in steps}
        unknown = only - {key for key, _ in steps}
        if unknown:
            ap.error(f"no section {', '.join(sorted(unknown))}; sections: {', '.join(key for key, _ in steps)}")
        for key, fn in steps:
            if key not in only:
                continue
            t0 = time.perf_counter()
            figures[key] = fn()
            figures[key]["bench_s"] = time.perf_counter() - t0
            print(f"{key} ({figures[key]['bench_s']:.1f} s): " + json.dumps(_rounded(figures[key]),
                                                                             ensure_ascii=False), flush=True)
    figures["load_average_end"] = os.getloadavg()
    figures["bench_s"] = time.perf_counter() - started
    load = figures["load_average"][0], figures["load_average_end"][0]
    title = (f"\npython -m bench{' --quick' if q else ''}: {figures['bench_s']:.0f} s on {figures['cpus']} CPUs, "
             f"load average {load[0]:.2f} before, {load[1]:.2f} after")
    if before is not None:
        title += f"; before: {args.compare}{' (--quick)' if before.get('quick') else ''}"
    print(title)
    if q:
        print("--quick: short runs, the figures are indicative; a missed target is never a failure")
    print(table(figures, before))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2, ensure_ascii=False) + "\n")


def _rounded(v):
    if isinstance(v, float):
        return float(f"{v:.4g}")
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_rounded(x) for x in v]
    return v


if __name__ == "__main__":
    main()
