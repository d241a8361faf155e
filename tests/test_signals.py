"""Ctrl-C and SIGTERM at any moment: exit 130 with "interrupted", what was written marked partial, no
study going on with an interrupted case, nothing left running."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

from inproc_helpers import MTJSIM, user_env
from test_cosim import _alive, _children


def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([*MTJSIM, *args], env=user_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_for(predicate, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def _staged(out, *parts) -> list:
    """Where a run writes while it runs: its staging folder beside `out` (mtjsim.engine.outdir)."""
    return [p.joinpath(*parts) for p in out.parent.glob(f".mtjsim-staging-{out.name}-*")]


def _grown(out, size: int, *parts) -> bool:
    return any(p.exists() and p.stat().st_size > size for p in _staged(out, *parts))


def _finish(proc: subprocess.Popen, sig: int, nodes: list[int]) -> str:
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "internal error" not in err and "Traceback" not in err, err
    assert not any(_alive(pid) for pid in nodes)
    return err


def test_ctrl_c_before_the_first_tick(tmp_path):
    proc = _start("run", "example1", "--out", str(tmp_path), "--set", "bus.interface=udp_multicast")
    _wait_for(lambda: len(_children(proc.pid)) >= 2)  # the nodes are starting: no tick yet
    _finish(proc, signal.SIGINT, _children(proc.pid))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["partial"] and summary["interrupted"] and summary["ticks"] < 1000


def test_sigterm_to_the_runner_writes_the_partial_summary(tmp_path):
    proc = _start("run", "example1", "--out", str(tmp_path), "--set", "bus.interface=udp_multicast",
                  "--set", "timing.duration=300")
    _wait_for(lambda: _grown(tmp_path, 20_000, "nodes", "plant_ticks.csv"))  # well into the run
    nodes = _children(proc.pid)
    _finish(proc, signal.SIGTERM, nodes)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["partial"] and summary["interrupted"] and 0 < summary["ticks"] < 30_000
    assert "interrupted" in summary["failure"]
    ticks = (tmp_path / "ticks.csv").read_text().splitlines()
    assert len(ticks) == summary["ticks"] + 1  # what was written is the partial run, marked so


def test_ctrl_c_stops_a_study_and_it_counts_nothing(tmp_path):
    proc = _start("paper", "example1", "--quick", "--out", str(tmp_path), "--interface", "udp_multicast")
    def first_case_running() -> bool:  # the study's staging folder, and in it the first case's
        return any(_grown(study / "runs" / "fig2" / "tj", 5_000, "nodes", "plant_ticks.csv")
                   for study in _staged(tmp_path))

    _wait_for(first_case_running)
    nodes = _children(proc.pid)
    _finish(proc, signal.SIGINT, nodes)
    assert not (tmp_path / "example1.md").exists() and not (tmp_path / "example1.json").exists()
    assert not (tmp_path / "runs" / "fig3").exists()  # the study did not go on
    assert json.loads((tmp_path / "runs" / "fig2" / "tj" / "summary.json").read_text())["partial"]
    assert _children(os.getpid()) == []
