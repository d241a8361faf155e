"""The nodes' progress boards: what the CAN engine supervises the nodes by, instead of listening on the bus.
The boards' clock is the test's (it moves only when the test moves it): every age is exact."""

from __future__ import annotations

import pytest
from inproc_helpers import EXAMPLE1

from bridge.dbc import NodeFault, NodeState
from bridge.progress import BoardReader, ProgressBoard
from mtjsim.engine.engine_can import Boards, run_can
from mtjsim.engine.plan import load_scenario, make_plan


class Clock:
    """A monotonic clock in ns that moves only when the test moves it."""

    def __init__(self) -> None:
        self.ns = 5_000_000_000

    def __call__(self) -> int:
        return self.ns


def test_a_board_says_tick_state_fault_and_how_long_ago(tmp_path):
    clock = Clock()
    reader = BoardReader(tmp_path / "plant.progress", clock)
    assert reader.read() is None  # the node has not made it yet
    board = ProgressBoard(tmp_path / "plant.progress", clock)
    assert reader.read() == (-1, 0.0, NodeState.INIT, NodeFault.NONE)
    board.write(41, NodeState.RUNNING, NodeFault.WATCHDOG)
    clock.ns += 250_000_000
    # the beat is when it was written, not when it was read
    assert reader.read() == (41, pytest.approx(0.25, abs=1e-12), NodeState.RUNNING, NodeFault.WATCHDOG)
    clock.ns += 500_000_000
    assert reader.read()[1] == pytest.approx(0.75, abs=1e-12)
    board.write(42, NodeState.DONE, NodeFault.NONE)
    assert reader.read() == (42, 0.0, NodeState.DONE, NodeFault.NONE)
    board.close()
    reader.close()
    ProgressBoard(None).write(1, NodeState.RUNNING, NodeFault.NONE)  # no folder: no board, no error


def test_a_board_never_reports_a_negative_age(tmp_path):
    """The reader's clock behind the node's (another process's view of the same clock, read a moment
    earlier): an age of 0, never below."""
    node, supervisor = Clock(), Clock()
    board = ProgressBoard(tmp_path / "plant.progress", node)
    reader = BoardReader(tmp_path / "plant.progress", supervisor)
    node.ns += 1_000
    board.write(3, NodeState.RUNNING, NodeFault.NONE)
    assert reader.read() == (3, 0.0, NodeState.RUNNING, NodeFault.NONE)
    board.close()
    reader.close()


def test_the_engine_counts_ticks_only_once_the_plant_runs(tmp_path):
    clock = Clock()
    boards = Boards(tmp_path, clock)
    boards.poll()
    assert boards.tick == -1 and boards.state("plant") == NodeState.INIT and boards.plant_silent_s() == 0.0
    plant = ProgressBoard(tmp_path / "plant.progress", clock)
    plant.write(0, NodeState.READY, NodeFault.NONE)
    boards.poll()
    assert boards.tick == -1 and boards.state("plant") == NodeState.READY
    plant.write(7, NodeState.RUNNING, NodeFault.NONE)
    clock.ns += 30_000_000
    boards.poll()
    assert boards.tick == 7 and boards.plant_silent_s() == pytest.approx(0.03, abs=1e-12)
    assert boards.state("controller") == NodeState.INIT
    clock.ns += 2_000_000_000  # a plant that stopped beating: silent for as long
    boards.poll()
    assert boards.plant_silent_s() == pytest.approx(2.03, abs=1e-12) and boards.tick == 7
    plant.close()
    boards.close()
    assert not (tmp_path / "plant.progress").exists()  # gone with the run


def test_progress_of_a_real_run_comes_from_the_plant_and_reaches_the_end(tmp_path):
    plan = make_plan(load_scenario(EXAMPLE1, ["bus.interface=udp_multicast", "timing.duration=1.5"]))
    seen: list[int] = []
    log, figures = run_can(plan, tmp_path, seen.append)
    assert "failure" not in figures and log.rows == 150
    assert seen and seen == sorted(seen) and seen[-1] == 150  # ticks done, never going back
    assert not list((tmp_path / "nodes").glob("*.progress"))
