"""Running a sweep on dask.distributed: a LocalCluster by default (one worker process per core, one
point at a time each), or an existing cluster by its scheduler's address; ``serial`` runs the points in
this process one after the other (no cluster: for debugging and as the benchmark's baseline).

Each point travels as its resolved scenario (:mod:`mtjsim.studies.sweep_point`) and comes back with its run's
files, which are written into ``OUT/points/NNNN/`` with ``point.json`` last: a point whose ``point.json``
says ``ok`` for the same resolved scenario is finished, and a re-run of the sweep into the same folder
skips it (resume). A failed point is recorded with its error and the others go on. Ctrl-C (or SIGTERM)
cancels what is left, stops the LocalCluster (its worker processes and their co-simulation nodes) and
writes what was done; on an existing cluster our tasks are cancelled and the cluster is left running
(a point already running there finishes its run, and its result is dropped).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from mtjsim.engine.errors import BadInput, RunFailed
from mtjsim.engine.progress import Progress
from mtjsim.studies.kit.outcome import Outcome
from mtjsim.studies.sweep_point import run_point, unzip_into
from mtjsim.studies.sweep_spec import Point, Sweep

WORKERS_TIMEOUT_S = 60.0  # an existing cluster must have a worker within this
CONNECT_TIMEOUT_S = 15.0


@dataclass
class SweepOutcome:
    records: list[dict | None]
    executor: str
    wall_s: float
    interrupted: bool = False
    skipped: int = 0
    counts: dict = field(default_factory=dict)

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.records if r is not None and r["status"] != "ok"]


def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def point_label(p: Point) -> str:
    """Which point, for a reader: its block (but the default one), its case and its swept values."""
    from mtjsim.engine.report import fmt_value

    parts = [f"block {p.block}"] if p.block != "main" else []
    if p.case:
        parts.append(f"case {p.case}")
    parts += [f"{k}={fmt_value(v)}" for k, v in p.values.items()]
    return ", ".join(parts) or "the base scenario"


def point_done(p: Point, result: dict) -> str:
    status = result["status"]
    error = f": {str(result.get('error') or '')[:120]}" if status != "ok" else ""
    return f"point {p.index} ({point_label(p)}) {status}{error}"


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


def finished_record(out: Path, p: Point) -> dict | None:
    """The point's record if it is finished for the same resolved scenario (else None: run it)."""
    path = out / p.folder / "point.json"
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if rec.get("hash") != p.hash or rec.get("status") != "ok" or not (out / p.folder / "summary.json").is_file():
        return None
    rec["resumed"] = True
    return rec


def task_of(sweep: Sweep, p: Point, *, plots: bool, cluster: bool) -> dict:
    return {"index": p.index, "scenario": p.resolved, "source": str(sweep.scenario), "sets": list(p.sets),
            "plots": plots, "cluster": cluster}


def _record(p: Point, result: dict, worker: str) -> dict:
    return {"index": p.index, "block": p.block, "case": p.case, "draw": p.draw, "values": p.values, "set": p.sets,
            "hash": p.hash, "folder": p.folder, "status": result["status"], "error": result["error"],
            "metrics": result.get("metrics") or {}, "host": result.get("host"), "pid": result.get("pid"),
            "worker": worker, "started": result.get("started"), "ended": result.get("ended"),
            "bus_lock": result.get("bus_lock"), "run_started": result.get("run_started"),
            "run_ended": result.get("run_ended")}


def store(out: Path, p: Point, result: dict, worker: str = "") -> dict:
    """Writes a point's run folder from its result, then ``point.json`` (last: it marks the point done)."""
    folder = out / p.folder
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    if result.get("files"):
        unzip_into(result["files"], folder)
    rec = _record(p, result, worker)
    _write_json(folder / "point.json", rec)
    return rec


def sweep_json(sweep: Sweep, records: list[dict | None], meta: dict) -> dict:
    """sweep.json (DESIGN.md's contract: ``scenario`` and the ``points`` in order, each with its ``set``)."""
    points = []
    for p, rec in zip(sweep.points, records, strict=True):
        points.append({"index": p.index, "block": p.block, "case": p.case, "draw": p.draw, "values": p.values,
                       "set": p.sets, "hash": p.hash, "folder": p.folder,
                       "status": rec["status"] if rec else "pending", "error": rec["error"] if rec else None})
    blocks = [{"name": b.name, "description": b.description, "points": b.size, "set": list(b.sets),
               "cases": {k: list(v) for k, v in b.cases.items()}, "grid": {k: v for k, v in b.grid},
               "random": {k: {kind: args} for k, kind, args in b.random}, "n": b.n, "seed": b.seed,
               "options": b.options} for b in sweep.blocks]
    return {"sweep": str(sweep.path), "name": sweep.name, "description": sweep.description,
            "scenario": str(sweep.scenario), "set": list(sweep.sets), "cli_set": list(sweep.cli_sets),
            "blocks": blocks, **meta, "points": points}


@contextlib.contextmanager
def _no_sigint():
    """Ctrl-C ignored while a cluster shuts down (a second one must not leave its processes behind)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _prebuild(todo: list[Point]) -> None:
    """Builds each shipped plant's FMU (and each variant's, plant.edits) once here, before local workers all
    start building it."""
    from mtjsim.engine.plan import plant_spec
    from plant_fmu.build import available_models

    seen: set[tuple[str, str, tuple[str, ...]]] = set()
    for p in todo:
        s = p.scenario
        if s is None or s.plant.fmu not in available_models():
            continue
        key = (s.plant.fmu, s.plant.model, tuple(s.plant.edits))
        if key not in seen:
            seen.add(key)
            plant_spec(s)  # builds and caches the FMU


def run_sweep(sweep: Sweep, out: Path, *, scheduler: str | None = None, workers: int | None = None,
              serial: bool = False, plots: bool = False, progress: bool = True, report: bool = True) -> SweepOutcome:
    """Runs the sweep's unfinished points into ``out`` and writes sweep.json, the results table and the
    report. Raises nothing for failed points (they are in the outcome); KeyboardInterrupt is handled
    (the outcome says ``interrupted``)."""
    if scheduler and workers is not None:
        raise BadInput("--workers is for the local cluster; an existing cluster (--scheduler) has its own workers")
    if serial and (scheduler or workers is not None):
        raise BadInput("--serial runs in this process: no --scheduler, no --workers")
    if workers is not None and workers < 1:
        raise BadInput(f"--workers: expected at least 1, got {workers}")
    out.mkdir(parents=True, exist_ok=True)
    records: list[dict | None] = [finished_record(out, p) for p in sweep.points]
    skipped = sum(r is not None for r in records)
    todo = [p for p, r in zip(sweep.points, records, strict=True) if r is None]
    started = time.time()
    meta: dict = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started))}
    _write_json(out / "sweep.json", sweep_json(sweep, records, {**meta, "state": "running"}))
    bar = Progress(len(todo), f"sweep {sweep.name}", unit="points", eta=True) if progress else None
    if bar and skipped:
        bar.start(f"{skipped} of {len(sweep.points)} points finished before (skipped), {len(todo)} to run")
    interrupted = False
    executor = "serial (this process)"
    t0 = time.perf_counter()
    try:
        if todo and scheduler is None:
            if bar:
                bar.start("building the plants' FMUs (once, before the workers start)")
            _prebuild(todo)
        if not todo:
            executor = "nothing to run (every point done before)"
        elif serial:
            for p in todo:
                if bar:
                    bar.start(f"point {p.index} ({point_label(p)})")
                result = run_point(task_of(sweep, p, plots=plots, cluster=False))
                records[p.index] = store(out, p, result, "serial")
                if result["status"] == "interrupted":
                    raise KeyboardInterrupt
                if bar:
                    bar.step(point_done(p, result), ok=result["status"] == "ok")
        else:
            executor = _run_dask(sweep, out, todo, records, scheduler, workers, plots, bar)
    except KeyboardInterrupt:
        interrupted = True
        if bar:
            bar.close()
    wall = time.perf_counter() - t0
    counts = {"points": len(sweep.points), "ok": sum(1 for r in records if r and r["status"] == "ok"),
              "failed": sum(1 for r in records if r and r["status"] != "ok"),
              "pending": sum(1 for r in records if r is None), "skipped_done_before": skipped}
    meta.update(state="interrupted" if interrupted else "done", executor=executor, wall_s=wall, counts=counts)
    with _no_sigint():
        _write_json(out / "sweep.json", sweep_json(sweep, records, meta))
        if report:
            from mtjsim.studies.sweep_report import write_outputs

            if bar:
                bar.start("writing the results table and the report")
            write_outputs(sweep, out, records, meta)
        if bar:
            bar.close()
    return SweepOutcome(records, executor, wall, interrupted, skipped, counts)


def _run_dask(sweep: Sweep, out: Path, todo: list[Point], records: list, scheduler: str | None,
              workers: int | None, plots: bool, bar: Progress | None) -> str:
    from distributed import Client, LocalCluster, as_completed

    cluster = client = None
    futures: list = []
    try:
        if scheduler is None:
            n = workers or cpu_count()
            if bar:
                bar.start(f"starting a local dask cluster of {n} worker process{'es' if n != 1 else ''}")
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   host="127.0.0.1", silence_logs=logging.ERROR,
                                   preload=["mtjsim.studies.sweep_worker"])
            client = Client(cluster)
            executor = f"dask LocalCluster ({n} worker process{'es' if n != 1 else ''}, 1 thread each)"
        else:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as exc:
                raise BadInput(f"--scheduler {scheduler}: cannot connect: {exc}") from None
            try:
                client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
            except TimeoutError:
                raise RunFailed(f"--scheduler {scheduler}: no worker connected within {WORKERS_TIMEOUT_S:g} s"
                                ) from None
            info = client.scheduler_info()
            nthreads = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
            executor = f"dask cluster at {scheduler} ({len(info.get('workers', {}))} workers, {nthreads} threads)"
        if bar:
            bar.rate_from_now()  # the time per point from here: the cluster's start-up excluded
            bar.start(f"{len(todo)} points submitted to {executor}")
        tag = uuid.uuid4().hex[:8]
        by_key = {}
        for p in todo:
            fut = client.submit(run_point, task_of(sweep, p, plots=plots, cluster=True),
                                key=f"mtjsim-point-{p.index:04d}-{tag}", pure=False, retries=0)
            by_key[fut.key] = p
            futures.append(fut)
        for fut in as_completed(futures):
            p = by_key[fut.key]
            try:
                result = fut.result()
                worker = ""
            except Exception as exc:  # the worker died running it (KilledWorker), or the task could not run
                result = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
                worker = ""
            fut.release()
            records[p.index] = store(out, p, result, worker)
            if bar:
                bar.step(point_done(p, result), ok=result["status"] == "ok")
        return executor
    finally:
        with _no_sigint():
            if client is not None:
                with contextlib.suppress(Exception):
                    client.cancel(futures)
                with contextlib.suppress(Exception):
                    client.close(timeout=10)
            if cluster is not None:
                with contextlib.suppress(Exception):
                    cluster.close(timeout=20)


def main(args) -> Outcome:
    """``mtjsim sweep SWEEP``: the points, then one line of counts; KeyboardInterrupt when interrupted (the
    same command resumes), RunFailed when a point failed (the others completed)."""
    import sys

    from mtjsim.studies.registry import default_out
    from mtjsim.studies.sweep_spec import load_sweep

    sweep = load_sweep(args.sweep, args.set)
    out = Path(args.out) if args.out else default_out(args.sweep)
    print(f"mtjsim sweep {sweep.name}: {len(sweep.points)} points -> {out}/", file=sys.stderr, flush=True)
    r = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers, serial=args.serial, plots=args.plots)
    c = r.counts
    print(f"{out}: {c['ok']} of {c['points']} points ok, {c['failed']} failed, {c['pending']} not run "
          f"({c['skipped_done_before']} done before); {r.executor}, {r.wall_s:.1f} s; "
          f"report {out / 'report.md'}, table {out / 'results.parquet'}", flush=True)
    if r.interrupted:
        raise KeyboardInterrupt(f"{c['pending']} points not run; run the same command again to resume")
    failed = None
    if r.failed:
        first = r.failed[0]
        failed = (f"{len(r.failed)} of {c['points']} points failed (recorded in sweep.json, results and report; the "
                  f"others completed), e.g. point {first['index']}: {first['error']}")
    return Outcome(failed=failed)
