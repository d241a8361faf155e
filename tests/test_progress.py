"""The nodes' progress boards: what the CAN engine supervises the nodes by, instead of listening on the bus."""

from __future__ import annotations

import time

from inproc_helpers import EXAMPLE1

from bridge.dbc import NodeFault, NodeState
from bridge.progress import BoardReader, ProgressBoard
from mtjsim.engine.engine_can import Boards, run_can
from mtjsim.engine.plan import load_scenario, make_plan


def test_a_board_says_tick_state_fault_and_how_long_ago(tmp_path):
    reader = BoardReader(tmp_path / "plant.progress")
    assert reader.read() is None  # the node has not made it yet
    board = ProgressBoard(tmp_path / "plant.progress")
    tick, age, state, fault = reader.read()
    assert (tick, state, fault) == (-1, NodeState.INIT, NodeFault.NONE) and 0 <= age < 1.0
    board.write(41, NodeState.RUNNING, NodeFault.WATCHDOG)
    time.sleep(0.05)
    tick, age, state, fault = reader.read()
    assert (tick, state, fault) == (41, NodeState.RUNNING, NodeFault.WATCHDOG)
    assert age >= 0.05  # the beat is when it was written, not when it was read
    board.write(42, NodeState.DONE, NodeFault.NONE)
    assert reader.read()[0] == 42 and reader.read()[1] < 0.05
    board.close()
    reader.close()
    ProgressBoard(None).write(1, NodeState.RUNNING, NodeFault.NONE)  # no folder: no board, no error


def test_the_engine_counts_ticks_only_once_the_plant_runs(tmp_path):
    boards = Boards(tmp_path)
    boards.poll()
    assert boards.tick == -1 and boards.state("plant") == NodeState.INIT and boards.plant_silent_s() == 0.0
    plant = ProgressBoard(tmp_path / "plant.progress")
    plant.write(0, NodeState.READY, NodeFault.NONE)
    boards.poll()
    assert boards.tick == -1 and boards.state("plant") == NodeState.READY
    plant.write(7, NodeState.RUNNING, NodeFault.NONE)
    time.sleep(0.03)
    boards.poll()
    assert boards.tick == 7 and boards.plant_silent_s() >= 0.03 and boards.state("controller") == NodeState.INIT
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
