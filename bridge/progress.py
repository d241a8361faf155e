"""A node's progress board: a few bytes in a file the node keeps current and its supervisor reads.

The node writes its tick (the ticks it has done), its state and fault, and when it last ran its loop
(``time.monotonic`` ns: a node that waits for its peer still drains the bus, so still beats); a write is a
``struct.pack_into`` on a shared memory map, no system call. The CAN engine reads both nodes' boards to
show progress, to time a fault injection to a tick and to tell a hung node, instead of listening on the
bus itself: a third receiver of every frame costs the two nodes a delivery and a core's share per frame
(the lockstep co-simulation ran 1.7× slower with one).

Each field is an aligned 64-bit word of its own, written and read whole (one store, one load: a reader
never sees half of a write, even when the writer is preempted in the middle of a board's update — on
this VM that can last 50 ms). A read may see a new tick beside the previous beat, which is harmless.
"""

from __future__ import annotations

import mmap
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bridge.dbc import NodeFault, NodeState

TICK, BEAT, STATE, FAULT = range(4)  # the words: tick, last beat (monotonic ns), state, fault
SIZE = 4 * 8


class ProgressBoard:
    """The node's side: create the board at `path` (or none at all: ``path=None``) and keep it current.
    `clock` (ns) stamps the beats: ``time.monotonic_ns``, the reader's too (injectable for tests)."""

    def __init__(self, path: Path | None, clock: Callable[[], int] = time.monotonic_ns):
        self._clock = clock
        self._map = self._words = None
        if path is not None:
            with open(path, "w+b") as f:
                f.write(bytes(SIZE))
                f.flush()
                self._map = mmap.mmap(f.fileno(), SIZE)
            self._words = np.frombuffer(self._map, dtype=np.int64)
            self.write(-1, NodeState.INIT, NodeFault.NONE)

    def write(self, tick: int, state: NodeState, fault: NodeFault) -> None:
        w = self._words
        if w is not None:
            w[TICK] = tick
            w[BEAT] = self._clock()
            w[STATE] = state
            w[FAULT] = fault

    def close(self) -> None:
        if self._map is not None:
            self._words = None  # the view first: a map with a view on it cannot close
            self._map.close()
            self._map = None


class BoardReader:
    """The supervisor's side: what the board at `path` says (nothing yet, until the node has made it).
    `clock` (ns) must be the one the node stamps its beats with: ``time.monotonic_ns`` (injectable for tests)."""

    def __init__(self, path: Path, clock: Callable[[], int] = time.monotonic_ns):
        self.path = path
        self._clock = clock
        self._map: mmap.mmap | None = None
        self._words: np.ndarray | None = None

    def read(self) -> tuple[int, float, NodeState, NodeFault] | None:
        """(tick, seconds since the last beat, state, fault), or None if the node has not made its board."""
        w = self._words
        if w is None:
            try:
                with open(self.path, "rb") as f:
                    if f.seek(0, 2) < SIZE:
                        return None
                    self._map = mmap.mmap(f.fileno(), SIZE, access=mmap.ACCESS_READ)
                    self._words = w = np.frombuffer(self._map, dtype=np.int64)
            except FileNotFoundError:
                return None
        tick, beat, state, fault = int(w[TICK]), int(w[BEAT]), int(w[STATE]), int(w[FAULT])
        return tick, max(0.0, (self._clock() - beat) * 1e-9), NodeState(state), NodeFault(fault)

    def close(self) -> None:
        if self._map is not None:
            self._words = None
            self._map.close()
            self._map = None
