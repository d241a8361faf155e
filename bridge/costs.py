"""Where a node's time goes: wall seconds accumulated per part of its tick (FMU step, codec, frame
protection, sending, receiving and waiting, recording, the law), reported as µs per tick in the node's
figures (``cost_us_per_tick``) for ``python -m bench``. Two perf_counter reads per measured part, fewer where
the parts follow one another (one reading ends a part and starts the next)."""

from __future__ import annotations

import time
from collections import defaultdict

PARTS = ("fmu", "law", "codec", "protection", "send", "receive", "record")


class Costs:
    def __init__(self) -> None:
        # seconds by part: one dict for the counter's life (reset empties it in place), so that the per-frame
        # paths (bridge.link, bridge.codec) add to it directly, ``seconds[part] += now - since``, with the
        # perf_counter readings they take anyway, instead of a call to add and a reading more per part
        self.seconds: defaultdict[str, float] = defaultdict(float)

    def add(self, part: str, since: float, _clock=time.perf_counter) -> float:
        """Adds the time since `since` (a perf_counter reading) to `part`; returns now."""
        now = _clock()
        self.seconds[part] += now - since
        return now

    def reset(self) -> None:
        """Forgets what was counted so far: a node calls it when its start-up handshake is over, so that the
        wait for the peer to start is not put down to the ticks."""
        self.seconds.clear()

    def per_tick_us(self, ticks: int) -> dict[str, float]:
        n = max(ticks, 1)
        return {part: self.seconds[part] / n * 1e6 for part in (*PARTS, *sorted(set(self.seconds) - set(PARTS)))
                if part in self.seconds}
