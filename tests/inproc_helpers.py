"""Running scenarios from tests, against the installed package (no paths into the checkout)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bridge.bus import interface_up
from mtjsim import scenarios
from mtjsim.engine.errors import RunFailed
from mtjsim.engine.execute import run as execute
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.results import read_ticks
from mtjsim.engine.scenario import Scenario

EXAMPLE1 = scenarios.path("example1")
MTJSIM = [sys.executable, "-m", "mtjsim"]


def run(s: Scenario, out: Path, progress: bool = False, plots: bool = True) -> dict:
    """One run through the engine's entry point; its summary, or RunFailed (the CLI's exit 1)."""
    r = execute(make_plan(s), out, plots=plots)
    if not r.ok:
        raise RunFailed(f"{r.failure}; partial results ({r.log.rows} ticks) written to {out}")
    return r.summary


def run_case(out: Path, *overrides: str, scenario: Path = EXAMPLE1) -> tuple[dict, dict]:
    """Runs a scenario in the in-process engine; returns (summary, ticks columns)."""
    s = load_scenario(scenario, ["engine=inproc", *overrides])
    summary = run(s, out)
    return summary, read_ticks(out / "ticks.csv")


def mtjsim(*args: str, timeout: float = 600, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    """The command line as users get it (the installed package; no PYTHONPATH)."""
    return subprocess.run([*MTJSIM, *args], capture_output=True, text=True, timeout=timeout,
                          env=user_env(**(env or {})), **kw)


def user_env(**extra: str) -> dict:
    """The environment of a user's shell: no PYTHONPATH into the checkout."""
    environ = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    environ.update(extra)
    return environ


def resent(frames: list[tuple[int, bytes]]) -> list[bool]:
    """For each (ID, bytes) of a bus log: is it a copy of a frame sent before it on its ID since that ID's previous
    set (a retransmission)? A set has one frame on each data ID, and on its tag frames' ID one per two of its frames
    (each tag frame carries its FV: never equal to another set's), so a copy is of the frame before it on a data ID,
    of one of the last few on a tag frames' ID."""
    from bridge import secoc

    recent: dict[int, list[bytes]] = {}
    out = []
    for ident, data in frames:
        seen = recent.setdefault(ident, [])
        out.append(data in seen)
        seen.append(data)
        del seen[:-(len(secoc.chunks(secoc.TAG_CHUNK * 16)) if ident in secoc.TAG_OF.values() else 1)]
    return out


def assert_tables_consistent(md: str) -> None:
    """Every row of every Markdown table has its header's number of cells (a | inside a cell escaped)."""
    from mtjsim.engine.report import split_row

    header = None
    for line in md.splitlines():
        if not line.startswith("|"):
            header = None
            continue
        cells = split_row(line)
        if header is None:
            header = len(cells)
        assert len(cells) == header, line


def running_plants(boards) -> list[int]:
    """The ticks done of each running plant among these progress board files (bridge.progress), as a
    supervisor sees them: what a test waits on instead of a sleep."""
    from bridge.dbc import NodeState
    from bridge.progress import BoardReader

    done = []
    for board in boards:
        reader = BoardReader(board)
        try:
            seen = reader.read()
        except (OSError, ValueError):  # the board going away with its run
            seen = None
        finally:
            reader.close()
        if seen is not None and seen[2] == NodeState.RUNNING:
            done.append(seen[0])
    return done


def wait_for(predicate, timeout: float = 120.0, what: str = "") -> None:
    """Waits for something the test can observe, polling, with a deadline far beyond what it takes."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what or predicate}"
        time.sleep(0.05)


def require_interface(name: str) -> None:
    """Skips the test where the CAN interface `name` is not up (fails it where it must be: the VM stage)."""
    if interface_up(name):
        return
    reason = (f"no {name} up on this kernel (modprobe vcan && ip link add {name} type vcan && "
              f"ip link set up {name}); CI runs these inside a VM: ci/vcan-vm.sh")
    if os.environ.get("MTJSIM_REQUIRE_VCAN"):
        pytest.fail(reason)
    pytest.skip(reason)
