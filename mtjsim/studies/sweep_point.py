"""One point of a sweep as a worker runs it: from the resolved scenario it carries (never a path on the
client's disk) to the run's files and figures, through the engine's entry point.

A worker needs only mtjsim installed: shipped plants are found by name (``plant.fmu = "two_link"``,
built into the worker's own FMU cache). The point runs in a temporary folder; its files come back
zipped with the result and the client writes them into the sweep's ``points/NNNN/``, so that a
cluster on other hosts works like a local one.

Isolation: every point is a full co-simulation of its own. In-process runs share nothing; over
``udp_multicast`` each run gets a fresh random interface-local group and port (:func:`bridge.bus.resolve`)
when the scenario leaves ``bus.channel``/``bus.port`` empty, and ``virtual`` a fresh channel; those run in
parallel. A bus that points would share — SocketCAN (``vcan0``, also what ``auto`` picks where it is up),
a fixed udp_multicast group and port, a fixed virtual channel, a hardware adapter — is taken one point at
a time: the point holds a cluster-wide ``distributed.Lock`` named by the host and the bus for its run.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import socket
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from bridge import bus as busmod

GROWTH_WINDOWS = 20  # the error envelope: the largest |e| in each twentieth of the run
# The linear range of a run perturbed from rest, relative to its initial error |e(0)|: below FLOOR the
# error is down in the channel's quantisation, above CEILING it has left the neighbourhood the
# linearisation describes (and saturates at the arm's reach or the command frames' range).
GROWTH_FLOOR = 1e-2
GROWTH_CEILING = 1e2


def shared_bus(plan) -> str | None:
    """The bus a point would share with others running at the same time on this host (None: its own)."""
    s = plan.scenario
    if s.engine == "inproc":
        return None
    config = plan.bus
    kind = config.interface
    if kind == "auto":
        if not busmod.interface_up("vcan0"):
            return None  # a fresh udp_multicast group of its own
        return "socketcan:vcan0"
    if kind == "udp_multicast":
        return f"udp_multicast:{config.channel}:{config.port}" if config.channel and config.port else None
    if kind == "virtual":
        return f"virtual:{os.getpid()}:{config.channel}" if config.channel else None
    if kind == "socketcan":
        return f"socketcan:{config.channel or 'vcan0'}"
    return f"{kind}:{config.channel}"  # a hardware adapter is one bus


@contextlib.contextmanager
def bus_lock(name: str | None, use_cluster: bool):
    """Holds the cluster-wide lock of a shared bus for the point's run (nothing when it has its own)."""
    if name is None or not use_cluster:
        yield None
        return
    from distributed import Lock

    lock = Lock(f"mtjsim-bus:{socket.gethostname()}:{name}")
    lock.acquire()
    try:
        yield name
    finally:
        lock.release()


def point_metrics(log) -> dict:
    """Figures of a run's task error |e| beyond summary.json, for stability drawn from simulation.

    The envelope is the largest |e| in each twentieth of the run (``err_early_m`` the first,
    ``err_late_m`` the last). ``growth_per_tick`` (below 1: the error decays), over ``span_ticks``:

    - the envelope reaches :data:`GROWTH_CEILING` × |e(0)|: unstable; the mean growth from |e(0)| to
      the end of the first window that does;
    - else, the second half of the run has three or more windows above :data:`GROWTH_FLOOR` × |e(0)|:
      exp of the slope of log(envelope) fitted over them — the mode that dominates late, which decides
      stability even where faster decaying modes hide a slowly growing one for a while;
    - else it decayed into the channel's floor: the mean decay from |e(0)| to the first window below
      the floor (an upper bound of the true rate when the floor is reached within the window).

    Also over a partial run (a diverging plant)."""
    n = log.rows
    out: dict = {"err_early_m": None, "err_late_m": None, "growth_per_tick": None, "growth_rate_per_s": None,
                 "span_ticks": None}
    if n < 2:
        return out
    err = np.linalg.norm(log.data["e"][:n], axis=1)
    windows = min(GROWTH_WINDOWS, n)  # a short (partial) run: one tick per window
    w = n // windows
    env = np.array([np.max(err[k * w:(k + 1) * w]) for k in range(windows)])
    out.update(err_early_m=float(env[0]), err_late_m=float(env[-1]))
    e0 = float(err[0])
    if not e0 > 0:
        return out
    if not np.all(np.isfinite(env)):
        env = np.where(np.isfinite(env), env, np.inf)
    floor, ceiling = GROWTH_FLOOR * e0, GROWTH_CEILING * e0
    big = np.nonzero(env >= ceiling)[0]
    late = [k for k in range(windows // 2, windows) if env[k] > floor]
    if big.size:
        span = int((big[0] + 1) * w)
        slope = float(np.log(min(env[big[0]], 1e300) / e0) / span)
    elif len(late) >= 3:
        ticks = (np.array(late) + 0.5) * w
        slope = float(np.polyfit(ticks, np.log(env[late]), 1)[0])
        span = int(ticks[-1] - ticks[0])
    elif (below := np.nonzero(env <= floor)[0]).size:
        first = int(below[0])
        span = first * w
        slope = float(np.log(max(env[first], 1e-300) / e0) / span)
    else:  # too short a run for the late fit: from |e(0)| to the end of the last window
        span = len(env) * w
        slope = float(np.log(env[-1] / e0) / span)
    out.update(growth_per_tick=float(np.exp(slope)), growth_rate_per_s=slope / log.dt, span_ticks=span)
    return out


def zip_folder(folder: Path) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(folder).as_posix())
    return buf.getvalue()


def unzip_into(data: bytes, folder: Path) -> None:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        for name in zf.namelist():
            if name.startswith("/") or ".." in Path(name).parts:
                raise ValueError(f"refusing a path outside the point's folder: {name!r}")
        zf.extractall(folder)


def run_point(task: dict) -> dict:
    """Runs one point: ``task`` holds ``index``, ``scenario`` (the resolved scenario, a dict), ``source``
    (the base scenario's path, for the record), ``sets`` (its overrides, for the record), ``plots`` and
    ``cluster`` (running on dask: take the lock of a shared bus). Never raises for a failed run: the
    result says ``status`` ok | failed | interrupted with the ``error``, the ``summary``, ``metrics``,
    the zipped run folder (``files``), and where and when it ran."""
    from mtjsim.engine.execute import run
    from mtjsim.engine.plan import load_scenario, make_plan

    started = time.time()
    result: dict = {"index": task["index"], "status": "failed", "error": None, "summary": None, "metrics": {},
                    "files": None, "host": socket.gethostname(), "pid": os.getpid(), "started": started,
                    "ended": None, "bus_lock": None, "run_started": None, "run_ended": None}
    tmp = Path(tempfile.mkdtemp(prefix=f"mtjsim-point-{task['index']:04d}-"))
    try:
        src = tmp / "point-scenario.json"
        src.write_text(json.dumps(task["scenario"], indent=2) + "\n")
        s = load_scenario(src)
        s.source, s.overrides = task["source"], list(task["sets"])  # what mtjsim run SOURCE --set ... records
        plan = make_plan(s)
        with bus_lock(shared_bus(plan), task.get("cluster", False)) as held:
            result["bus_lock"] = held
            result["run_started"] = time.time()  # after the wait for a shared bus
            r = run(plan, tmp / "run", plots=bool(task.get("plots")))
            result["run_ended"] = time.time()
        result["summary"] = r.summary
        result["metrics"] = point_metrics(r.log)
        result["files"] = zip_folder(tmp / "run")
        result["status"] = "interrupted" if r.interrupted else ("ok" if r.ok else "failed")
        result["error"] = r.failure
    except Exception as exc:  # a bad point, a bug, a missing file on this worker: recorded, the sweep goes on
        result["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        result["ended"] = time.time()
        shutil.rmtree(tmp, ignore_errors=True)
    return result
