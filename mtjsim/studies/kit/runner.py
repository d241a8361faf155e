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
from mtjsim.engine.progress import Progress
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


def transport(interface: str) -> str:
    """The --set that puts a case on `interface` (``inproc``: the in-process engine, no bus)."""
    return "engine=inproc" if interface == "inproc" else f"bus.interface={interface}"


def pick(summary: dict, keys: tuple[str, ...]) -> dict:
    """The figures of a summary a study keeps of a run (a key the run did not give: None)."""
    return {k: summary.get(k) for k in keys}


class StudyProgress:
    """A study's progress on `stream` (stderr), phase by phase: each phase of cases is one
    :class:`mtjsim.engine.progress.Progress` (the one display of every long job: a bar on a terminal, a line
    per case otherwise), its elapsed time counted from the study's start."""

    def __init__(self, title: str, stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic,
                 bar: bool | None = None):
        self.title, self.stream, self.clock, self.tty = title, stream or sys.stderr, clock, bar
        self.t0 = clock()
        self.phase, self.parallel = "", False
        self._current: Progress | None = None

    def begin(self, phase: str, total: int, parallel: bool = False) -> None:
        """A phase of `total` cases; `parallel`: they run at once (a line as each ends, not as it starts)."""
        if self._current is not None:
            self._current.close()
        self.phase, self.parallel = phase, parallel
        self._current = Progress(total, f"{self.title} {phase}".strip(), self.stream, unit="cases", tty=self.tty,
                                 clock=self.clock, since=self.t0)

    def _phase(self) -> Progress:
        if self._current is None:
            self.begin(self.phase, 1)
        assert self._current is not None
        return self._current

    def start(self, case: str) -> None:
        if not self.parallel:
            self._phase().start(case)

    def finish(self, case: str, ok: bool) -> None:
        self._phase().step(f"{case} {'done' if ok else 'did not complete'}", ok)


@dataclass
class CaseRun:
    """What the runner recorded of one case."""

    key: str
    out: str
    ok: bool
    failure: str | None


class CaseRunner:
    """Runs a study's cases and records which completed; see the module's docstring."""

    def __init__(self, title: str = "mtjsim", progress: StudyProgress | None = None):
        self.progress = progress or StudyProgress(title)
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
