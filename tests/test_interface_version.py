"""The interface version in every heartbeat (docs/interface.md §4.3): nodes of different versions refuse each other
at start-up, each saying why, and a forged heartbeat of another version cannot stop a node beside a live peer."""

from __future__ import annotations

import itertools
import json
import time

import pytest
from test_hostile_rx import _links, _Shell
from test_security import _split

from bridge import node as nodemod
from bridge import secoc
from bridge.dbc import INTERFACE_VERSION, NodeFault, NodeState
from bridge.nodelog import ColumnLog


class _Waits(_Shell):
    """A controller shell whose run is its start-up: it waits for the plant to be RUNNING."""

    def main(self):
        self.state = NodeState.READY
        self.await_peer(lambda: self.peer_state == NodeState.RUNNING, 20.0, "plant")
        return "done"


def _beats(link, codec, version, count, state=NodeState.READY):
    """`count` heartbeats of the plant, each with the next count (a second sender is told by a repeated one)."""
    counts = _COUNTS.setdefault(id(link), itertools.count())
    for _ in range(count):
        link.send([codec.status("plant", state, NodeFault.NONE, 0, next(counts), version)], inject=False)


_COUNTS: dict[int, itertools.count] = {}


def _heard(link) -> list:
    out = []
    while (f := link.receive(0.05)) is not None:
        out.append(f)
    return out


def test_the_heartbeats_carry_the_interface_version():
    codec, (ctrl, plant), _ = _links()
    try:
        shell = _Shell(codec, ctrl, ColumnLog(1, {"x": 0}), None, "controller")
        shell.heartbeat(0)
        (beat,) = _heard(plant)
        assert beat.kind == "ctrl_status" and beat.version == INTERFACE_VERSION == 1
    finally:
        ctrl.bus.shutdown()
        plant.bus.shutdown()


def test_an_authenticated_heartbeat_of_another_version_ends_the_start_up_at_once_and_says_so_on_the_bus():
    codec, (ctrl, plant), _ = _links()
    try:
        shell = _Waits(codec, ctrl, ColumnLog(1, {"x": 0}), None, "controller")
        assert shell.peer_trusted
        _beats(plant, codec, INTERFACE_VERSION + 1, 1, NodeState.RUNNING)
        t = time.perf_counter()
        ending, figures = shell.run()
        assert time.perf_counter() - t < 10  # not the start-up timeout (20 s)
        assert ending.startswith("startup: interface version mismatch"), ending
        assert f"interface version {INTERFACE_VERSION + 1}" in ending and f"version {INTERFACE_VERSION} " in ending
        assert shell.peer_state == NodeState.INIT  # its State was never taken: RUNNING would have ended the wait
        assert figures["status_other_version"] == 1 and figures["fault"] == "VERSION_MISMATCH"
        ends = [f for f in _heard(plant) if f.state == NodeState.FAULT]
        assert len(ends) == nodemod.END_REPEATS
        assert {(f.fault, f.version) for f in ends} == {(NodeFault.VERSION_MISMATCH, INTERFACE_VERSION)}
    finally:
        ctrl.bus.shutdown()
        plant.bus.shutdown()


def test_an_unauthenticated_heartbeat_of_another_version_is_believed_only_without_one_of_ours(monkeypatch):
    monkeypatch.setattr(nodemod, "CLAIM_SILENCE_S", 60.0)  # (no machine stalls that long: no wall-clock race)
    codec, (ctrl, plant), _ = _links(auth=False)
    try:
        shell = _Shell(codec, ctrl, ColumnLog(1, {"x": 0}), None, "controller")
        assert not shell.peer_trusted
        _beats(plant, codec, 7, 1)  # a forgery (or the peer): not believed yet
        shell.drain(0.05)
        assert shell.version_mismatch() == "" and shell.version_refused == 1
        _beats(plant, codec, INTERFACE_VERSION, 1)  # the live peer contradicts it
        shell.drain(0.05)
        assert shell.peer_state == NodeState.READY
        monkeypatch.setattr(nodemod, "CLAIM_SILENCE_S", 0.0)
        assert shell.version_mismatch() == ""  # contradicted: never believed
        _beats(plant, codec, 7, 1)  # only heartbeats of another version since: believed once CLAIM_SILENCE_S passed
        shell.drain(0.05)
        assert "interface version 7" in shell.version_mismatch()
    finally:
        ctrl.bus.shutdown()
        plant.bus.shutdown()


@pytest.mark.parametrize("auth", [True, False])
def test_a_heartbeat_of_another_version_never_moves_a_running_node(auth):
    codec, (ctrl, plant), _ = _links(auth=auth)
    try:
        shell = _Shell(codec, ctrl, ColumnLog(1, {"x": 0}), None, "controller")
        _beats(plant, codec, INTERFACE_VERSION, 1, NodeState.RUNNING)
        shell.drain(0.05)
        _beats(plant, codec, 0, 1, NodeState.DONE)  # version 0
        shell.drain(0.05)
        assert shell.peer_state == NodeState.RUNNING and not shell.peer_over()
        assert shell.figures()["status_other_version"] == 1
    finally:
        ctrl.bus.shutdown()
        plant.bus.shutdown()


# a controller that speaks interface version 2: the product's controller, the version patched before it starts
_VERSION_2 = ("-c", "import sys; import bridge.node; bridge.node.INTERFACE_VERSION = 2; from mtjsim.cli import main; "
                    "sys.argv[0] = 'mtjsim'; sys.exit(main())")


def test_nodes_of_two_interface_versions_both_stop_at_start_up_naming_the_mismatch(tmp_path):
    """A real plant process (version 1) and a controller process speaking version 2 (authenticated heartbeats):
    each ends at start-up, FAULT / VERSION_MISMATCH, naming both versions — long before the start-up time."""
    k = str(secoc.new_key_file(tmp_path / "run.key"))
    t = time.perf_counter()
    plant, ctrl_rc, ctrl_err = _split(tmp_path, k, k, startup="60", ctrl_python=_VERSION_2)
    assert time.perf_counter() - t < 50, "ended by the start-up timeout, not by the version"
    for rc, err, mine, theirs in ((plant.returncode, plant.stderr, 1, 2), (ctrl_rc, ctrl_err, 2, 1)):
        assert rc == 1, err
        assert f"carry interface version {theirs}, " in err and f"speaks version {mine} " in err, err
    for side in ("p/plant.json", "c/controller.json"):
        figures = json.loads((tmp_path / side).read_text())
        assert figures["fault"] == "VERSION_MISMATCH" and figures["status_other_version"] >= 1, figures
        assert figures["ending"].startswith("startup: interface version mismatch")
    assert json.loads((tmp_path / "p/plant.json").read_text())["rows"] == 0  # the FMU never stepped
