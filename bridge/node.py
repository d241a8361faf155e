"""What the plant node and the controller node share: the node shell.

A node has a role (``plant`` or ``ctrl``), a state and a fault (:class:`~bridge.dbc.NodeState`,
:class:`~bridge.dbc.NodeFault`) that its heartbeat carries every ``HEARTBEAT_TICKS`` ticks (and every
``HEARTBEAT_S`` while it waits for its peer), the peer's last heartbeat, a drain loop that hands every
valid frame to :meth:`NodeShell.handle`, a per-tick column log and its frame records, both streamed to
its output folder, and one way to end: :meth:`NodeShell.run` calls :meth:`NodeShell.main` and turns a
stop (SIGTERM → :class:`~bridge.link.NodeStop`, Ctrl-C) or a start-up timeout into an ending, says
the end on the bus, flushes the logs and writes its figures. The ending is ``done`` or the reason.
"""

from __future__ import annotations

import contextlib
import resource
import time
from abc import ABC, abstractmethod
from pathlib import Path

from bridge.codec import Codec, Decoded
from bridge.dbc import NodeFault, NodeState
from bridge.errors import RunFailed
from bridge.link import Link, NodeStop
from bridge.nodelog import FLUSH_EVERY, ColumnLog, write_figures
from bridge.progress import ProgressBoard
from bridge.secoc import ENV_KEY_FILE, KEY_MISMATCH_FAILURES, KeyMismatch

HEARTBEAT_TICKS = 10  # a heartbeat every 10 ticks while running
HEARTBEAT_S = 0.1  # and every 100 ms while waiting for the peer
END_REPEATS = 3  # the end of the run is said this often: a frame can be lost


def peak_rss_kb() -> int:
    """This process's peak resident memory in kB: Linux's VmHWM, the high-water mark of its own memory since it
    started. (getrusage's ru_maxrss starts from the RSS of the process that spawned this one, as Linux carries
    it over the exec: a node spawned by a large runner or bench would report the spawner's. A node forked from
    the runner (mtjsim.engine.fork) counts the runner's pages it shares, resident in both: its own imports it
    has not.)"""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


class StartupTimeout(RunFailed, TimeoutError):
    """The peer did not show up in time, or another node of this role is on the bus."""


class NodeShell(ABC):
    role: str  # plant | ctrl
    peer_name: str  # for messages: "controller" | "plant"

    def __init__(self, codec: Codec, link: Link, log: ColumnLog, out: Path | None, name: str):
        self.codec, self.link, self.log, self.out, self.name = codec, link, log, out, name
        self.state, self.fault = NodeState.INIT, NodeFault.NONE
        self.peer_state = NodeState.INIT
        self.peer_fault = NodeFault.NONE
        self.peer_tick = -1
        self.peer_seen = False
        self.status_count = 0
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            self.log.stream(out / f"{name}_ticks.csv")
            self.link.records.open(out / f"{name}_frames.bin")
        self.board = ProgressBoard(None if out is None else out / f"{name}.progress")  # for the supervisor

    # -- frames -----------------------------------------------------------------------------------

    def heartbeat(self, tick: int, fault: NodeFault | None = None) -> None:
        self.link.send([self.codec.status(self.role, self.state, self.fault if fault is None else fault, tick,
                                          self.status_count)], inject=False)
        self.status_count += 1

    def drain(self, timeout: float = 0.0) -> bool:
        """Handles every frame that arrives within `timeout` (then whatever is queued); True if any came.
        Every node waits here, so it is here that it tells its progress board it is alive."""
        self.board.write(self.progress_tick, self.state, self.fault)
        frame = self.link.receive(timeout)
        got = frame is not None
        while frame is not None:
            if frame.kind.endswith("status"):
                if not frame.repeat:
                    self.peer_state, self.peer_fault, self.peer_tick = frame.state, frame.fault, frame.tick
                    self.peer_seen = True
                    self.on_status(frame)
            else:
                self.handle(frame)
            frame = self.link.receive(0.0)
        return got

    def on_status(self, frame: Decoded) -> None:  # noqa: B027 (a hook; most nodes need nothing more)
        """A heartbeat of the peer arrived (its state is in peer_state already)."""

    @abstractmethod
    def handle(self, frame: Decoded) -> None:
        """A valid data frame of the peer arrived."""

    def await_peer(self, done, timeout: float, what: str) -> None:
        """Until `done()`: a heartbeat every HEARTBEAT_S and the frames in between;
        StartupTimeout naming `what` after `timeout` seconds."""
        deadline = time.perf_counter() + timeout
        next_beat = 0.0
        self.link.watch_twins = True
        try:
            while not done():
                now = time.perf_counter()
                self.check_key()
                if now > deadline:
                    raise StartupTimeout(f"no {what} within {timeout:g} s")
                if now >= next_beat:
                    self.heartbeat(0)
                    next_beat = now + HEARTBEAT_S
                self.drain(0.02)
                if self.link.twin_seen:
                    raise StartupTimeout(f"another {self.name} is on this bus: two pairs of nodes on one bus would mix "
                                         "their frames; give each pair its own bus.channel (and bus.port)")
        finally:
            self.link.watch_twins = False
        self.link.costs.reset()  # the ticks' costs from here: the wait for the peer to start is none of them

    def check_key(self) -> None:
        """Start-up: the peer's frames arrive but none verifies, while several fail authentication — the two
        nodes do not share a key (KeyMismatch, naming this node's key by its id, never the key)."""
        sec = self.link.security
        if sec is None or self.peer_seen:
            return
        v = sec.verifier
        if v.verified == 0 and v.mac_failures >= KEY_MISMATCH_FAILURES:
            raise KeyMismatch(
                f"key mismatch: {v.mac_failures} frames of the {self.peer_name} failed authentication and none "
                f"verified: the two nodes do not share a key (this node's key id {sec.key.key_id}, "
                f"{sec.key_origin}{' ' + sec.key.source if sec.key.source else ''}); give both nodes the same "
                f"security.key_file (or {ENV_KEY_FILE})")

    # -- logs -------------------------------------------------------------------------------------

    def record(self, row: int, **values) -> None:
        t = time.perf_counter()
        self.log.record(row, **values)
        self.link.costs.add("record", t)
        if row % FLUSH_EVERY == FLUSH_EVERY - 1:
            self.log.flush()
            self.link.records.flush()

    # -- the run ------------------------------------------------------------------------------------

    @abstractmethod
    def main(self) -> str:
        """The node's run; returns its ending: ``done`` or why it ended."""

    @property
    def progress_tick(self) -> int:
        return self.log.rows

    def figures(self) -> dict:
        return {**self.link.figures(), "rows": self.log.rows, "state": self.state.name, "fault": self.fault.name,
                "cost_us_per_tick": self.link.costs.per_tick_us(self.log.rows),
                "max_rss_kb": peak_rss_kb(), "frame_records": self.link.records.figures()}

    def run(self) -> tuple[str, dict]:
        """Runs the node to its end (or until stopped) and writes its logs; returns (ending, figures)."""
        try:
            ending = self.main()
            if self.state not in (NodeState.FAULT, NodeState.STOPPED):
                self.state = NodeState.DONE if ending == "done" else NodeState.FAULT
        except (NodeStop, KeyboardInterrupt):
            ending = f"stopped at tick {self.progress_tick}"
            self.state = NodeState.STOPPED
        except (StartupTimeout, KeyMismatch) as exc:
            ending = f"startup: {exc}"
            self.state = NodeState.FAULT
        with contextlib.suppress(Exception):  # the bus may be gone already: the logs matter more
            for _ in range(END_REPEATS):
                self.heartbeat(self.progress_tick)
                time.sleep(0.002)
        self.board.write(self.progress_tick, self.state, self.fault)
        self.board.close()
        self.log.close()
        self.link.records.close()
        figures = {**self.figures(), "ending": ending}
        if self.out is not None:
            write_figures(self.out / f"{self.name}.json", figures)
        return ending, figures
