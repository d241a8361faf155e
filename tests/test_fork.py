"""The CAN engine forks its nodes when it can (no imports to pay for) and spawns them otherwise; either way
the nodes run the same entry point (mtjsim.engine.node) and the run is the same."""

from __future__ import annotations

import os
import signal
import subprocess
import threading

import pytest
from inproc_helpers import EXAMPLE1

import mtjsim.engine.engine_can as engine_can
from mtjsim.engine.fork import can_fork, fork_call
from mtjsim.engine.node import node_main
from mtjsim.engine.plan import load_scenario, make_plan

SETS = ["bus.interface=udp_multicast", "timing.duration=1", "noise.q_std=1e-5", "noise.seed=3"]


def _run(tmp_path, name, monkeypatch) -> tuple[bytes, list[str]]:
    how: list[str] = []
    real_fork, real_popen = engine_can.fork_call, engine_can.subprocess.Popen

    def fork(*a, **k):
        how.append("fork")
        return real_fork(*a, **k)

    def popen(argv, *a, **k):
        if engine_can.NODE_MODULE in argv:  # a node (the engine runs other commands too, e.g. to look for vcan0)
            how.append("spawn")
        return real_popen(argv, *a, **k)

    monkeypatch.setattr(engine_can, "fork_call", fork)
    monkeypatch.setattr(engine_can.subprocess, "Popen", popen)
    log, figures = engine_can.run_can(make_plan(load_scenario(EXAMPLE1, SETS)), tmp_path / name)
    assert "failure" not in figures and log.rows == 100
    out = tmp_path / name / "t.csv"
    log.write_csv(out)
    return out.read_bytes(), how


def test_nodes_forked_alone_spawned_beside_a_thread_and_the_runs_agree(tmp_path, monkeypatch):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert threading.active_count() == 1 and can_fork()
    forked, how_a = _run(tmp_path, "a", monkeypatch)
    assert how_a == ["fork", "fork"]
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)  # as in a Dask worker: forking would be unsafe
    other.start()
    try:
        assert not can_fork()
        spawned, how_b = _run(tmp_path, "b", monkeypatch)
    finally:
        stop.set()
        other.join()
    assert how_b == ["spawn", "spawn"]
    assert forked == spawned


def test_a_forked_child_ends_in_the_child_and_reports_in_its_log(tmp_path):
    log = (tmp_path / "node.stderr").open("w")
    marks = tmp_path / "marks"
    child = fork_call(lambda: node_main("plant", tmp_path / "missing.json"), log.fileno(), lambda: None)
    with marks.open("a") as f:  # only the parent gets here: the child never returns from fork_call
        f.write(f"{os.getpid()}\n")
    assert child.wait(30) == 2  # bad input, as `mtjsim plant missing.json` exits
    log.close()
    assert marks.read_text() == f"{os.getpid()}\n"
    assert "missing.json" in (tmp_path / "node.stderr").read_text()
    release = threading.Event()  # never set: the child waits until it is killed
    busy = fork_call(lambda: release.wait() and 0, os.open(os.devnull, os.O_WRONLY), lambda: None)
    assert busy.poll() is None
    with pytest.raises(subprocess.TimeoutExpired):
        busy.wait(0.2)
    busy.kill()
    assert busy.wait(30) == -signal.SIGKILL and busy.poll() == -signal.SIGKILL  # as Popen says it
