"""The one case runner of a study: each case a plan run through :func:`mtjsim.engine.execute.run`.

- :func:`execute` is the one place a study runs a plan: an interrupted run (Ctrl-C, SIGTERM) stops the
  study with ``KeyboardInterrupt`` naming the folder that holds its partial results; a run that failed
  is returned (its summary ``partial``, with ``failure``), for the study to say so.
- :class:`CaseRunner` runs a study's cases one after the other (:meth:`CaseRunner.run`) or independent
  in-process jobs in a pool of worker processes (:meth:`CaseRunner.map`), records which cases completed
  and which did not (:attr:`CaseRunner.incomplete`: case → why) and reports progress on stderr for every
  case: which runs, how many are done, the time since the study started (a bar on a terminal, a line per
  case otherwise).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from mtjsim.engine.execute import run
from mtjsim.engine.results import RunResult


def execute(plan, out: Path, *, plots: bool = False) -> RunResult:
    """Runs `plan` into `out`; KeyboardInterrupt if the run was interrupted (its partial results stay in `out`)."""
    r = run(plan, Path(out), plots=plots)
    if r.interrupted:
        raise KeyboardInterrupt(f"interrupted in {out}: partial results there")
    return r


def did_not_complete(summary: dict) -> str:
    """ "did not complete (reason, at t = …)" for a run that failed."""
    return f"did not complete ({summary.get('failure', 'unknown reason')}, at t = {summary.get('sim_s', 0):.2f} s)"


def completed(summary: dict) -> bool:
    return not summary.get("partial")


def _clock_text(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    return f"{m}:{s:02d}" if m < 60 else f"{m // 60}:{m % 60:02d}:{s:02d}"


class Progress:
    """A study's progress on `stream` (stderr): per phase, the case that runs, how many are done and the
    time since the study started. On a terminal one bar line redrawn; otherwise one line per case."""

    def __init__(self, title: str, stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic,
                 bar: bool | None = None):
        self.title, self.stream, self.clock = title, stream or sys.stderr, clock
        self.bar = self.stream.isatty() if bar is None else bar
        self.t0 = clock()
        self.phase, self.total, self.done, self.parallel = "", 0, 0, False

    def elapsed(self) -> str:
        return _clock_text(self.clock() - self.t0)

    def begin(self, phase: str, total: int, parallel: bool = False) -> None:
        """A phase of `total` cases; `parallel`: they run at once (a line as each ends, not as it starts)."""
        self.phase, self.total, self.done, self.parallel = phase, total, 0, parallel

    def _say(self, text: str, final: bool = False) -> None:
        if self.bar:
            frac = self.done / self.total if self.total else 1.0
            bar = "#" * int(20 * frac)
            self.stream.write(f"\r\x1b[K{self.title} {self.phase} [{bar:<20}] {self.done}/{self.total} "
                              f"{self.elapsed()} {text}")
            if final:
                self.stream.write("\n")
        else:
            self.stream.write(f"{self.title}: {self.phase} {text} ({self.done}/{self.total} done, "
                              f"{self.elapsed()} elapsed)\n")
        self.stream.flush()

    def start(self, case: str) -> None:
        if not self.parallel:
            self._say(f"running {case}")

    def finish(self, case: str, ok: bool) -> None:
        self.done += 1
        status = "done" if ok else "did not complete"
        if self.bar:
            self._say(f"{case} {status}", final=self.done >= self.total)
        elif self.parallel or not ok:
            self._say(f"{case} {status}")


@dataclass
class CaseRun:
    """What the runner recorded of one case."""

    key: str
    out: str
    ok: bool
    failure: str | None


class CaseRunner:
    """Runs a study's cases and records which completed; see the module's docstring."""

    def __init__(self, title: str = "mtjsim", progress: Progress | None = None):
        self.progress = progress or Progress(title)
        self.cases: dict[str, CaseRun] = {}

    @property
    def incomplete(self) -> dict[str, str]:
        """case → "did not complete (…)" for every case recorded that did not."""
        return {k: c.failure or "did not complete" for k, c in self.cases.items() if not c.ok}

    def record(self, key: str, out: Path | str, summary: dict) -> None:
        ok = completed(summary)
        self.cases[key] = CaseRun(key, str(out), ok, None if ok else did_not_complete(summary))

    def phase(self, name: str, total: int) -> None:
        """The next `total` cases run one after the other, under `name`."""
        self.progress.begin(name, total)

    def run(self, key: str, plan, out: Path, *, plots: bool = False) -> RunResult:
        """One case: its progress line, the run (interrupt: the study stops), its completion recorded."""
        self.progress.start(key)
        r = execute(plan, out, plots=plots)
        self.record(key, out, r.summary)
        self.progress.finish(key, r.ok)
        return r

    def map(self, fn: Callable[[Any], dict], jobs: Sequence, workers: int, *, keys: Sequence[str] | None = None,
            phase: str | None = None) -> list:
        """fn over independent jobs, results in order: in this process (workers ≤ 1) or in a pool of worker
        processes; each job's end reported (`keys`: its name). fn returns a summary; its completion is
        recorded under its key."""
        keys = list(keys) if keys is not None else [str(getattr(j, "out", i)) for i, j in enumerate(jobs)]
        parallel = workers > 1 and len(jobs) > 1
        self.progress.begin(phase or self.progress.phase, len(jobs), parallel)
        if not parallel:
            out = []
            for key, job in zip(keys, jobs, strict=True):
                self.progress.start(key)
                s = fn(job)
                self._done(key, s)
                out.append(s)
            return out
        results: list = [None] * len(jobs)
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
            try:
                for f in as_completed(futures):
                    i = futures[f]
                    results[i] = f.result()
                    self._done(keys[i], results[i])
            except KeyboardInterrupt:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        return results

    def _done(self, key: str, s: Any) -> None:
        ok = completed(s) if isinstance(s, dict) else True
        if isinstance(s, dict):
            self.record(key, s.get("out", ""), s)
        self.progress.finish(key, ok)
