"""What a study hands the command line, and its one printer: the claims matrix, the notes, where the
report is; and the study's output folder, staged, said before the first case runs."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mtjsim.engine.errors import RunFailed
from mtjsim.engine.outdir import staged
from mtjsim.studies.kit.claims import ClaimsMatrix, matrix_lines


@dataclass
class Outcome:
    matrix: ClaimsMatrix | None = None
    notes: list[str] = field(default_factory=list)  # lines printed after the matrix (why, diagnoses, targets)
    report: str = ""  # where the report is
    incomplete: list[str] = field(default_factory=list)  # the cases that did not complete, and why
    failed: str | None = None  # the study could say nothing: RunFailed with this reason (exit 1)


def print_outcome(o: Outcome) -> None:
    """Prints a study's outcome (stdout; the incomplete cases on stderr); RunFailed if it could say nothing."""
    lines = matrix_lines(o.matrix) if o.matrix is not None and o.matrix.ids() else []
    lines += o.notes
    if o.report:
        lines.append(f"report: {o.report}")
    if lines:
        print("\n".join(lines), flush=True)
    if o.incomplete:
        print(f"mtjsim: {len(o.incomplete)} case(s) did not complete: " + "; ".join(o.incomplete), file=sys.stderr)
    if o.failed:
        raise RunFailed(o.failed)


@contextlib.contextmanager
def study_folder(out: Path, announce: str) -> Iterator[Path]:
    """The study's folder, staged (mtjsim.engine.outdir.staged: moved into place when the study ends); the
    first line says what runs, where the results will appear and where they are written meanwhile."""
    with staged(Path(out)) as tmp:
        print(f"{announce} -> {out}/ (written meanwhile in {tmp}/, moved there at the end) ...", flush=True)
        yield tmp
