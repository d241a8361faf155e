"""Figures for the 14-DOF free-flyer of Example 2, measured side by side (they assert nothing):

1. FMU step cost: µs per 10 ms communication step of free_flyer.fmu (RK4 at h = 1 ms: 10 substeps)
   through FmuStepper, with the arms' torques changing every step;
2. controller µs per tick of TJ, MTJ and CT (``law.compute``, its 14-task model evaluation included;
   CT also builds the 14 × 14 floating-base mass matrix and bias forces and solves with J);
3. lockstep real-time factor of the whole co-simulation (example2, MTJ) over udp_multicast and
   virtual against the in-process loop, same run of this script (target ≥ 10x real time);
4. bus load per frame format (classical CAN and CAN FD at 1 Mbit/s nominal): frames and bits per
   tick counted from one tick's frames as the nodes secure them (authentication's tag and authenticator frames
   included; stuffing included; FD at the nominal rate, an upper bound),
   the worst case of classical frames (135 bits each), and the bus load the runs measured from their logs.

    python bench/free_flyer.py [--ticks 1000] [--repeat 3] [--steps 2000]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from bridge import secoc
from bridge.dbc import NodeFault, NodeState
from bridge.recorder import frame_bits
from mtjsim.engine.execute import run
from mtjsim.engine.plan import initial_q, load_scenario, make_plan, make_reference, plant_spec
from mtjsim.studies.paper_example2 import CASES
from plant_fmu.build import fmu_path
from plant_fmu.stepper import FmuStepper

SCENARIO = "example2"


def fmu_step(steps: int, repeat: int) -> None:
    path = fmu_path("free_flyer")
    times = []
    for _ in range(repeat):
        with FmuStepper(path, 0.01) as plant:
            t0 = time.perf_counter()
            for n in range(steps):
                tau = np.zeros(14)
                tau[6:] = 0.2 * np.sin(0.01 * n + np.arange(8))
                plant.set_inputs(tau=tau)
                plant.do_step(n)
                plant.outputs()
            times.append((time.perf_counter() - t0) / steps)
    print(f"1. FMU step (free_flyer, 10 ms = 10 RK4 substeps of 1 ms, set + doStep + get through FmuStepper), "
          f"{steps} steps x {repeat}: median {statistics.median(times) * 1e6:.1f} µs (best {min(times) * 1e6:.1f})")


def laws(steps: int, repeat: int) -> None:
    print(f"2. controller µs per tick (law.compute incl. the 14-task model), {steps} ticks x {repeat}, median (best):")
    for law, sets in CASES.items():
        s = load_scenario(SCENARIO, ["engine=inproc", *sets])
        plan = make_plan(s, build=False)
        controller = plan.law
        spec = plant_spec(s, build=False)
        ref = make_reference(s, spec)
        rng = np.random.default_rng(0)
        q0 = initial_q(s, spec)
        states = []
        for _ in range(steps):
            q = q0.copy()
            q[7:] += rng.normal(0, 0.05, 8)
            states.append((q, rng.normal(0, 0.01, 14)))
        refs = [ref.sample(0.01 * n) for n in range(steps)]
        times = []
        for _ in range(repeat):
            memory = controller.initial_memory()
            t0 = time.perf_counter()
            for n, ((q, qd), r) in enumerate(zip(states, refs, strict=True)):
                _, memory = controller.compute(0.01 * n, q, qd, r, memory)
            times.append((time.perf_counter() - t0) / steps)
        print(f"   {law:4} {statistics.median(times) * 1e6:8.1f} µs  (best {min(times) * 1e6:.1f})")


def cosim(ticks: int, repeat: int) -> dict:
    duration = f"timing.duration={ticks * 0.01}"
    walls: dict[str, list[float]] = defaultdict(list)
    loads: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for r in range(repeat):
            for name, sets in (("inproc", ["engine=inproc"]), ("udp_multicast", ["bus.interface=udp_multicast"]),
                               ("virtual", ["bus.interface=virtual"]),
                               ("udp_multicast FD", ["bus.interface=udp_multicast", "bus.fd=true"])):
                s = load_scenario(SCENARIO, [*sets, duration])
                summary = run(make_plan(s), tmp / f"{name.replace(' ', '_')}{r}", plots=False).summary
                walls[name].append(summary["wall_s"])
                loads[name] = summary["bus_load"]
    base = statistics.median(walls["inproc"])
    print(f"3. lockstep co-simulation, example2 MTJ, {ticks} ticks of 10 ms, median of {repeat} (loop wall time):")
    for name, w in walls.items():
        m = statistics.median(w)
        print(f"   {name:17} {ticks * 0.01 / m:6.1f}x real time  {m / base:5.2f}x inproc  "
              f"{m / ticks * 1e6:7.0f} µs/tick")
    return loads


def bus_load(measured: dict) -> None:
    print("4. bus load at 1 Mbit/s nominal, per 10 ms tick (frames of one tick, heartbeats every 10 ticks):")
    for fd in (False, True):
        s = load_scenario(SCENARIO, [f"bus.fd={str(fd).lower()}"])
        codec = make_plan(s, build=False).codec
        spec = plant_spec(s, build=False)
        q, qd = initial_q(s, spec), np.zeros(spec.nv)
        plant = [codec.sync(7), *codec.sensors(7, q, qd)]
        ctrl = codec.commands(7, np.zeros(spec.nv))
        beats = [[codec.status("plant", NodeState.RUNNING, NodeFault.NONE, 7, 7)],
                 [codec.status("ctrl", NodeState.RUNNING, NodeFault.NONE, 7, 7)]]
        if codec.auth is not None:  # as each node secures them: its tag and authenticator frames (classical)
            key = secoc.Key("aes-cmac", bytes(16), "bench")
            signers = {side: secoc.make_security(key, "bench", codec.auth, codec.protection, ids).signer
                       for side, ids in (("plant", codec.plant_ids), ("ctrl", codec.ctrl_ids))}
            plant, ctrl = signers["plant"].secure(plant, 7), signers["ctrl"].secure(ctrl, 7)
            beats = [signers["plant"].secure(beats[0]), signers["ctrl"].secure(beats[1])]
        frames = plant + ctrl
        beat_frames = [f for b in beats for f in b]
        bits = sum(frame_bits(f) for f in frames) + sum(frame_bits(f) for f in beat_frames) / 10
        count = len(frames) + len(beat_frames) / 10
        line = (f"   {'CAN FD' if fd else 'classical':9} {count:5.1f} frames  {bits:6.0f} bits  "
                f"{bits / 10_000:6.1%} of 10 ms")
        if not fd:
            line += f"  (worst-case stuffing, 135 bits a frame: {count * 135 / 10_000:.1%})"
        key = "udp_multicast FD" if fd else "udp_multicast"
        if key in measured:
            line += f"; measured over a run: {measured[key]:.1%}"
        print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    fmu_step(args.steps, args.repeat)
    laws(args.steps, args.repeat)
    measured = cosim(args.ticks, args.repeat)
    bus_load(measured)


if __name__ == "__main__":
    main()
