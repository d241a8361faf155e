"""What the plant node and the controller node share: the node shell.

A node has a role (``plant`` or ``ctrl``), a state and a fault (:class:`~bridge.dbc.NodeState`,
:class:`~bridge.dbc.NodeFault`) that its heartbeat carries every ``HEARTBEAT_TICKS`` ticks (and every
``HEARTBEAT_S`` while it waits for its peer), the peer's last heartbeat, a drain loop that hands every
valid frame to :meth:`NodeShell.handle`, a per-tick column log and its frame records, both streamed to
its output folder, and one way to end: :meth:`NodeShell.run` calls :meth:`NodeShell.main` and turns a
stop (SIGTERM → :class:`~bridge.link.NodeStop`, Ctrl-C) or a start-up timeout into an ending, says
the end on the bus, flushes the logs and writes its figures. The ending is ``done`` or the reason.

A node ends only by its own decision or its own fault, never because of what a third party put on the bus:

- at start-up it stops for another node of its role only on a heartbeat that verifies under its key and
  that it never sent (:mod:`bridge.twins`), and for a key mismatch only when its start-up time is up
  (frames that fail authentication may be anyone's: a warning says so meanwhile), and for a peer of another
  interface version (its heartbeats' ``Version``) at once where they are authenticated, else once no heartbeat
  of this node's version has come for CLAIM_SILENCE_S after one of another (a forgery beside a live peer is
  contradicted within HEARTBEAT_S);
- the peer's word that it has ended (its heartbeat's State) is believed at once only where the peer's
  heartbeats are authenticated (:attr:`NodeShell.peer_trusted`); elsewhere (``security.auth = "none"``, and the
  plant's heartbeats under ``security.scope = "commands"``) only once the peer has then sent nothing for
  CLAIM_SILENCE_S (:meth:`NodeShell.peer_over`; the controller also believes a "done" after it has answered the
  run's last tick).
"""

from __future__ import annotations

import contextlib
import resource
import sys
import time
from abc import ABC, abstractmethod
from pathlib import Path

from bridge.codec import Codec, Decoded
from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, INTERFACE_VERSION, NodeFault, NodeState
from bridge.errors import RunFailed
from bridge.link import STOP_SIGNAL, Link, NodeStop
from bridge.nodelog import FLUSH_EVERY, ColumnLog, write_figures
from bridge.progress import ProgressBoard
from bridge.secoc import ENV_KEY_FILE, KEY_MISMATCH_FAILURES, KeyMismatch

HEARTBEAT_TICKS = 10  # a heartbeat every 10 ticks while running
HEARTBEAT_S = 0.1  # and every 100 ms while waiting for the peer
END_REPEATS = 3  # the end of the run is said this often: a frame can be lost
CLAIM_SILENCE_S = 1.0  # an unauthenticated "I have ended" is believed once the peer has then been silent this long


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


class VersionMismatch(RunFailed):
    """The peer speaks another version of the interface (its heartbeats' ``Version``)."""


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
        # the peer's heartbeats verify under the key: what they say is the peer's (else anyone's: see peer_over)
        self.peer_trusted = link.authenticated(ID_CTRL_STATUS if self.role == "plant" else ID_PLANT_STATUS)
        self._claim_at: float | None = None  # when the peer's heartbeats started to say it has ended
        self._key_warned = False
        self.status_count = 0
        self.interface_version = INTERFACE_VERSION  # what this node's heartbeats say (a test may say another)
        self.version_refused = 0  # the peer's heartbeats of another interface version (never taken)
        self._other_version: tuple[int, float] | None = None  # (version, since): no heartbeat of ours since
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            self.log.stream(out / f"{name}_ticks.csv")
            self.link.records.open(out / f"{name}_frames.bin")
        self.board = ProgressBoard(None if out is None else out / f"{name}.progress")  # for the supervisor

    # -- frames -----------------------------------------------------------------------------------

    def heartbeat(self, tick: int, fault: NodeFault | None = None) -> None:
        self.link.send([self.codec.status(self.role, self.state, self.fault if fault is None else fault, tick,
                                          self.status_count, self.interface_version)], inject=False)
        self.status_count += 1

    def drain(self, timeout: float = 0.0) -> bool:
        """Handles every frame that arrives within `timeout` (then whatever is queued); True if any came.
        Every node waits here, so it is here that it tells its progress board it is alive."""
        self.board.write(self.progress_tick, self.state, self.fault)
        frame = self.link.receive(timeout)
        got = frame is not None
        while frame is not None:
            if frame.kind.endswith("status"):
                if frame.version != self.interface_version:
                    self.version_refused += 1
                    if self._other_version is None:
                        self._other_version = (frame.version, time.perf_counter())
                elif not frame.repeat:
                    self._other_version = None
                    self.peer_state, self.peer_fault, self.peer_tick = frame.state, frame.fault, frame.tick
                    self.peer_seen = True
                    if not frame.state.over:
                        self._claim_at = None
                    elif self._claim_at is None:
                        self._claim_at = time.perf_counter()
                    self.on_status(frame)
            else:
                self.handle(frame)
            frame = self.link.receive(0.0)
        return got

    def peer_over(self) -> bool:
        """The peer has ended, as far as this node may believe it: its heartbeat says so and either its heartbeats
        are authenticated, or (anyone could have sent that one) it has sent nothing since for CLAIM_SILENCE_S — a
        forged claim beside a live peer is never believed."""
        if not self.peer_state.over:
            return False
        return self.peer_trusted or self._claim_silence() >= CLAIM_SILENCE_S

    def _claim_silence(self) -> float:
        """Seconds since the peer's heartbeats said it has ended, and since its last frame of any kind."""
        if self._claim_at is None:
            return 0.0
        return time.perf_counter() - max(self._claim_at, self.link.last_rx_time)

    def claim_wait(self) -> float:
        """How long a wait may last before :meth:`peer_over` should be asked again (inf: no claim pending)."""
        if self.peer_trusted or not self.peer_state.over:
            return float("inf")
        return max(CLAIM_SILENCE_S - self._claim_silence(), 0.0) + 0.01

    def on_status(self, frame: Decoded) -> None:  # noqa: B027 (a hook; most nodes need nothing more)
        """A heartbeat of the peer arrived (its state is in peer_state already)."""

    @abstractmethod
    def handle(self, frame: Decoded) -> None:
        """A valid data frame of the peer arrived."""

    def await_peer(self, done, timeout: float, what: str) -> None:
        """Until `done()`: a heartbeat every HEARTBEAT_S and the frames in between; StartupTimeout naming `what`
        after `timeout` seconds (KeyMismatch if the peer's frames came but failed authentication), or as soon as a
        twin proves itself (:mod:`bridge.twins`). Frames on our own IDs are otherwise only counted."""
        deadline = time.perf_counter() + timeout
        next_beat = 0.0
        self.link.watch_twins = True
        try:
            while not done():
                now = time.perf_counter()
                version = self.version_mismatch()
                if version:
                    raise VersionMismatch(version)
                mismatch = self.key_mismatch()
                if now > deadline:
                    if mismatch:
                        raise KeyMismatch(f"key mismatch: {mismatch} (none within the start-up time, {timeout:g} s)")
                    raise StartupTimeout(f"no {what} within {timeout:g} s")
                if mismatch and not self._key_warned:
                    self._key_warned = True
                    print(f"mtjsim: warning: {self.name}: {mismatch} (or a third party sends forgeries); waiting "
                          f"for the {self.peer_name} up to {timeout:g} s", file=sys.stderr, flush=True)
                if now >= next_beat:
                    self.heartbeat(0)
                    next_beat = now + HEARTBEAT_S
                self.drain(0.02)
                if self.link.twin_seen:
                    raise StartupTimeout(f"another {self.name} is on this bus (a heartbeat on this node's status ID "
                                         "verified under its key, which it never sent): two pairs of nodes on one "
                                         "bus would mix their frames; give each pair its own bus.channel (and "
                                         "bus.port), or its own key")
        finally:
            self.link.watch_twins = False
        self.link.costs.reset()  # the ticks' costs from here: the wait for the peer to start is none of them

    def version_mismatch(self) -> str:
        """Start-up: the peer's heartbeats carry another interface version — believed at once where they are
        authenticated, else once none of this node's version has come for CLAIM_SILENCE_S since; "" if not so."""
        if self._other_version is None:
            return ""
        version, since = self._other_version
        if not self.peer_trusted and time.perf_counter() - since < CLAIM_SILENCE_S:
            return ""
        return (f"interface version mismatch: the {self.peer_name}'s heartbeats carry interface version {version}, "
                f"this {self.name} speaks version {self.interface_version} (docs/interface.md §4.3); run both "
                "nodes from one mtjsim release, or bring the other node to this version")

    def key_mismatch(self) -> str:
        """Start-up: the peer's frames arrive but none verifies, while several fail authentication — what two nodes
        without a shared key see (naming this node's key by its id, never the key); "" if not so. Frames that fail
        authentication may be anyone's, so this never stops a node before its start-up time is up."""
        sec = self.link.security
        if sec is None or self.peer_seen:
            return ""
        v = sec.verifier
        if v.verified == 0 and v.mac_failures >= KEY_MISMATCH_FAILURES:
            return (f"{v.mac_failures} frames of the {self.peer_name} failed authentication and none verified: the "
                    f"two nodes do not share a key (this node's key id {sec.key.key_id}, "
                    f"{sec.key_origin}{' ' + sec.key.source if sec.key.source else ''}); give both nodes the same "
                    f"security.key_file (or {ENV_KEY_FILE})")
        return ""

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
        return {**self.link.figures(), "peer_status_authenticated": self.peer_trusted,
                "status_other_version": self.version_refused,
                "rows": self.log.rows, "state": self.state.name, "fault": self.fault.name,
                "cost_us_per_tick": self.link.costs.per_tick_us(self.log.rows),
                "max_rss_kb": peak_rss_kb(), "frame_records": self.link.records.figures()}

    def run(self) -> tuple[str, dict]:
        """Runs the node to its end (or until stopped) and writes its logs; returns (ending, figures)."""
        try:
            ending = self.main()
            STOP_SIGNAL.ending()  # from here a stop signal cannot cut the logs short
            if self.state not in (NodeState.FAULT, NodeState.STOPPED):
                self.state = NodeState.DONE if ending == "done" else NodeState.FAULT
        except (NodeStop, KeyboardInterrupt):
            STOP_SIGNAL.ending()
            ending = f"stopped at tick {self.progress_tick}"
            self.state = NodeState.STOPPED
        except (StartupTimeout, KeyMismatch, VersionMismatch) as exc:
            STOP_SIGNAL.ending()
            ending = f"startup: {exc}"
            self.state = NodeState.FAULT
            self.fault = (NodeFault.VERSION_MISMATCH if isinstance(exc, VersionMismatch) else
                          NodeFault.KEY_MISMATCH if isinstance(exc, KeyMismatch) else NodeFault.STARTUP_TIMEOUT)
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
