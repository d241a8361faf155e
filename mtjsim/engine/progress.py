"""Progress of a long job on stderr: a bar redrawn in place on a terminal, a line per step otherwise.

Two ways to use one :class:`Progress`:

- a run's ticks: called with the number of ticks done, as often as the loop likes; on a terminal it
  redraws a bar at most ten times a second, elsewhere it writes a line at each tenth of the run;
- a job of a few long steps (a sweep's points, an analysis, a study's cases): ``start(text)`` says what
  runs now, ``step(text)`` that one step finished. On a terminal both redraw the bar; elsewhere (a pipe, a
  CI log) each writes one line with the count done, the total and the elapsed time, so that a log shows
  what ran and how long it took.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable
from typing import TextIO

BAR_WIDTH = 30
REDRAW_S = 0.1  # a terminal bar fed per tick is redrawn at most this often
LINES_PER_RUN = 10  # off a terminal, a run's ticks are said at each tenth


def fmt_elapsed(seconds: float) -> str:
    """A duration for a reader: ``12.3 s``, ``2 min 05 s``, ``1 h 02 min``."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {secs:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


class Progress:
    """Progress of `total` units of work (``unit``: ticks, points, steps) under a `label`.

    `tty` forces the terminal bar on or off (default: whether `stream` is a terminal); `clock` is the
    time source (seconds, monotonic), injectable for tests; `eta` adds an estimate of the time left from
    the mean time per step (for steps of similar length, such as a sweep's points); `since` is when the
    elapsed time starts (default: now; a study's phases count from the study's start)."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None, *, unit: str = "ticks",
                 tty: bool | None = None, clock: Callable[[], float] = time.monotonic, eta: bool = False,
                 since: float | None = None):
        self.total, self.label, self.unit = max(int(total), 1), label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self._isatty(self.stream) if tty is None else tty
        self.clock, self.eta = clock, eta
        self._rate_t0 = clock()
        self.t0 = self._rate_t0 if since is None else since
        self._rate_done = 0
        self.done = self.failed = 0
        self.current = ""
        self._last = float("-inf")
        self._open = False  # a terminal bar is drawn and its line not yet ended
        self._next_line = max(self.total // LINES_PER_RUN, 1)  # off a terminal: the next tick to say

    @staticmethod
    def _isatty(stream) -> bool:
        try:
            return bool(stream.isatty())
        except (AttributeError, ValueError):  # no isatty, or a closed stream
            return False

    @property
    def elapsed(self) -> float:
        return self.clock() - self.t0

    def rate_from_now(self) -> None:
        """Estimates the time left from the steps after now only: e.g. once a cluster has started (the
        elapsed time still counts from the start)."""
        self._rate_t0, self._rate_done = self.clock(), self.done

    # -- a run's ticks -----------------------------------------------------------------------------

    def __call__(self, done: int) -> None:
        """`done` ticks of `total`: redraws the terminal bar; elsewhere (a pipe, a CI log) a line at each
        tenth of the run, so a long run is not silent."""
        if not self.tty:
            if done >= self._next_line:
                self._line(f"{self.label}: {min(done, self.total)}/{self.total} {self.unit}, "
                           f"{fmt_elapsed(self.elapsed)}")
                while self._next_line <= done:
                    self._next_line += max(self.total // LINES_PER_RUN, 1)
            return
        now = self.clock()
        if done < self.total and now - self._last < REDRAW_S:
            return
        self._last = now
        frac = min(done / self.total, 1.0)
        self._draw(f"{self.label} [{'#' * int(BAR_WIDTH * frac):<{BAR_WIDTH}}] {100 * frac:5.1f}% "
                   f"({done}/{self.total} {self.unit})", end=done >= self.total)

    # -- a job of steps ----------------------------------------------------------------------------

    def start(self, text: str) -> None:
        """`text` runs now (e.g. ``linearisation``, ``point 3``)."""
        self.current = text
        if self.tty:
            self._draw(self._bar(text))
        else:
            self._line(f"{self.label}: {text} ... ({self._count()}, {fmt_elapsed(self.elapsed)})")

    def step(self, text: str = "", ok: bool = True) -> None:
        """One step finished (`ok` False: it failed, and is counted as failed); `text` says which. On a
        terminal a failed step keeps a line of its own above the bar (the bar's text is overwritten)."""
        self.done += 1
        self.failed += not ok
        self.current = ""
        if self.tty:
            if not ok:
                self._draw(f"{self.label}: failed: {text}", end=True)
            self._draw(self._bar(text), end=self.done >= self.total)
        else:
            self._line(f"{self.label}: {self._count()}, {fmt_elapsed(self.elapsed)}{self._eta()}"
                       + (f": {text}" if text else ""))

    def close(self) -> None:
        """Ends the terminal bar's line (if one is drawn), e.g. when the job stops before its last step."""
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- drawing -----------------------------------------------------------------------------------

    def _count(self) -> str:
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.done}/{self.total} {self.unit} done{failed}"

    def _eta(self) -> str:
        done = self.done - self._rate_done
        if not self.eta or done <= 0 or self.done >= self.total:
            return ""
        per_step = (self.clock() - self._rate_t0) / done
        return f", about {fmt_elapsed(per_step * (self.total - self.done))} left"

    def _bar(self, text: str) -> str:
        frac = min(self.done / self.total, 1.0)
        return (f"{self.label} [{'#' * int(BAR_WIDTH * frac):<{BAR_WIDTH}}] {self._count()}, "
                f"{fmt_elapsed(self.elapsed)}{self._eta()}" + (f": {text}" if text else ""))

    def _draw(self, text: str, end: bool = False) -> None:
        width = shutil.get_terminal_size((120, 24)).columns - 1
        self.stream.write("\r" + text[:width] + "\x1b[K" + ("\n" if end else ""))
        self.stream.flush()
        self._open = not end

    def _line(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()
