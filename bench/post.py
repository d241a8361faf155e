"""The runner's cost after the tick loop of a run over the bus: what ``mtjsim run`` does with the nodes' logs.

    python bench/post.py [--ticks N] [--run-ticks M] [--interface virtual|udp_multicast] [--repeat R]

One short run (M ticks) gives the nodes' logs; they are repeated, times shifted, into the logs of an N-tick
run (each copy's frame records after the last, its ticks numbered on), and the runner's steps are timed on
them, best of R: reading both nodes' frame records, merging them into the bus log, writing bus.blf, the
bits on the wire of every sent frame (the bus load), and the whole of ``mtjsim.engine.engine_can.collect`` (those
and the tick logs' join); then the task columns of ticks.csv, ticks.csv itself and the summary. Each step
in s for the N ticks, µs per record, frame or tick, and s per 300 s run (scaled from N).

Side by side: the bits on the wire counted by bridge.recorder's table-driven CRC and stuffing (the
runner's) and by the bit lists it replaced (tests/bitlist_reference.py, from the checkout), on the same
frames (the old one on the first few thousand: ~20 µs a frame); both counts must agree. Figures, not
assertions of speed.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import tempfile
import time
from pathlib import Path

from bridge import bus as busmod
from bridge.framelog import FrameRecords, merge, read_records, write_log
from bridge.nodelog import ColumnLog, read_columns
from bridge.recorder import frame_bits, wire_bits
from mtjsim.engine.engine_can import collect
from mtjsim.engine.execute import run
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.results import column_units, fill_task_columns, summarize

SCENARIO = "example1"
NODES = ("plant", "controller")
RUN_300S = 300.0  # s: the run the figures are scaled to
INT_COLUMNS = ("tick", "cmd_tick", "cmd_age")
REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "bitlist_reference.py"


def old_frame_bits():
    """The bit-list frame_bits that the table-driven one replaced, as the tests keep it."""
    spec = importlib.util.spec_from_file_location("bitlist_reference", REFERENCE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.frame_bits


def plan_for(ticks: int, interface: str):
    dt = load_scenario(SCENARIO).timing.dt
    return make_plan(load_scenario(SCENARIO, [f"bus.interface={interface}", f"timing.duration={round(ticks * dt, 9)}"]))


def repeated_nodes(src: Path, dst: Path, copies: int, dt: float) -> None:
    """The nodes' logs of `src` repeated `copies` times into `dst`, as one run's."""
    dst.mkdir(parents=True)
    for name in NODES:
        recs = read_records(src / f"{name}_frames.bin")
        span = recs[-1].timestamp - recs[0].timestamp + 1e-3 if recs else 0.0
        out = FrameRecords(dst / f"{name}_frames.bin")
        for k in range(copies):
            for r in recs:
                out.add(r.message(), r.tx, r.timestamp + k * span)
        out.close()
        cols = read_columns(src / f"{name}_ticks.csv")
        rows = len(next(iter(cols.values())))
        log = ColumnLog(rows * copies, dict.fromkeys(cols, 0), ints=INT_COLUMNS)
        for k in range(copies):
            for column, values in cols.items():
                shift = k * rows * dt if column == "t" else k * rows if column in ("tick", "cmd_tick") else 0
                log.data[column][k * rows:(k + 1) * rows] = values + shift
        log.rows = rows * copies
        log.write(dst / f"{name}_ticks.csv")
        figures = json.loads((src / f"{name}.json").read_text())
        for key in ("frames_tx", "frames_rx"):
            figures[key] = figures.get(key, 0) * copies
        (dst / f"{name}.json").write_text(json.dumps(figures))


def best(fn, repeat: int):
    """(best seconds, value) of `repeat` calls."""
    times, value = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return min(times), value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=6000, help="ticks of the run timed (6000: 60 s)")
    ap.add_argument("--run-ticks", type=int, default=500, help="ticks of the run whose logs are repeated")
    ap.add_argument("--interface", default="virtual", help="the bus of that run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--old-frames", type=int, default=4000, help="frames the old bit count is timed on")
    args = ap.parse_args()
    copies = max(1, round(args.ticks / args.run_ticks))
    ticks = copies * args.run_ticks
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        result = run(plan_for(args.run_ticks, args.interface), tmp / "run", plots=False)
        if not result.ok:
            raise SystemExit(f"the run failed: {result.failure}")
        plan = plan_for(ticks, args.interface)
        dt = plan.scenario.timing.dt
        nodes = tmp / "nodes"
        repeated_nodes(tmp / "run" / "nodes", nodes, copies, dt)
        config = busmod.BusConfig(interface=args.interface)
        r = args.repeat

        t_read, records = best(lambda: {n: read_records(nodes / f"{n}_frames.bin") for n in NODES}, r)
        t_merge, merged = best(lambda: merge(records), r)
        frames = merged.frames
        sent = [f for f in frames if f.tx]
        t_blf, _ = best(lambda: write_log(tmp / "bus.blf", frames), r)
        t_bits, bits = best(lambda: sum(wire_bits(f.arbitration_id, f.data, fd=f.is_fd) for f in sent), r)
        t_collect, (log, figures) = best(lambda: collect(plan, nodes, tmp / "bus.blf", config, 1.0), r)
        truth, reference = plan.truth, plan.reference
        t_fill, _ = best(lambda: fill_task_columns(log, truth, reference), r)
        spec = plan.spec
        units = column_units(log, spec.units_q, spec.units_qd, spec.units_tau)
        t_csv, _ = best(lambda: log.write_csv(tmp / "ticks.csv", units), r)
        t_sum, _ = best(lambda: summarize(log, law=plan.law_name, t_settle=plan.scenario.metrics.t_settle,
                                          wall_s=1.0, has_k=plan.has_regulating_factor, extra=figures), r)

        sample = sent[: args.old_frames]
        msgs = [f.message() for f in sample]
        old = old_frame_bits()
        t_old_runner, old_bits = best(lambda: sum(old(f.message()) for f in sample), 1)  # the runner before
        t_old, _ = best(lambda: sum(old(m) for m in msgs), 1)
        t_new, new_bits = best(lambda: sum(frame_bits(m) for m in msgs), r)
        t_new_runner, _ = best(lambda: sum(wire_bits(f.arbitration_id, f.data, fd=f.is_fd) for f in sample), r)
        if old_bits != new_bits or figures["bus_bits"] != bits:
            raise SystemExit(f"the bit counts disagree: old {old_bits}, new {new_bits} on {len(sample)} frames; "
                             f"collect {figures['bus_bits']}, here {bits}")

    ticks_300s = RUN_300S / dt
    scale = ticks_300s / ticks
    n_frames, n_sent, n_records = len(frames), len(sent), sum(len(v) for v in records.values())
    print(f"{SCENARIO} over {args.interface}: the logs of a {args.run_ticks}-tick run x {copies} = {ticks} ticks, "
          f"{n_records} records, {n_frames} frames on the bus ({n_sent} sent), best of {r}")
    print(f"{'step':44} {'s':>7} {'µs each':>9} {'s / 300 s run':>14}")
    rows = [("read both nodes' frame records", t_read, n_records, "record"),
            ("merge them into the bus log", t_merge, n_frames, "frame"),
            ("write bus.blf (python-can BLFWriter)", t_blf, n_frames, "frame"),
            ("bits on the wire, table-driven (bus load)", t_bits, n_sent, "frame"),
            ("collect: the above + the tick logs' join", t_collect, ticks, "tick"),
            ("ticks.csv's task columns (x, x_des, e)", t_fill, ticks, "tick"),
            ("write ticks.csv", t_csv, ticks, "tick"),
            ("summary figures", t_sum, ticks, "tick")]
    for label, seconds, count, per in rows:
        print(f"{label:44} {seconds:7.3f} {seconds / count * 1e6:9.2f} {seconds * scale:14.2f}   per {per}")
    total = t_collect + t_fill + t_csv + t_sum
    print(f"{'after the loop, in all':44} {total:7.3f} {total / ticks * 1e6:9.2f} {total * scale:14.2f}   per tick")
    per_300 = n_sent / ticks * ticks_300s / 1e6  # s per 300 s run from µs a frame
    print(f"bits on the wire of {len(sample)} sent frames, the same count ({new_bits} bits) both ways, µs a frame "
          f"(s per 300 s run):")
    print(f"{'':22} {'bit lists (before)':>20} {'table-driven (now)':>20}")
    for label, before, now in (("frame_bits(msg)", t_old, t_new),
                               ("the runner's count", t_old_runner, t_new_runner)):
        b, n = before / len(sample) * 1e6, now / len(sample) * 1e6
        print(f"{label:22} {b:8.2f} ({b * per_300:6.2f} s) {n:8.2f} ({n * per_300:6.2f} s)   {b / n:5.1f}x")
    print("the runner's count: before, frame_bits of a can.Message built from each record; now, wire_bits of "
          "the record's fields")

if __name__ == "__main__":
    main()
