"""Output folders: a run owns its folder.

A run (or a study) writes into a fresh staging folder beside the one asked for and moves it into place
when it ends, whether it completed, failed or was interrupted: the folder then holds one run, whole —
never the files of an earlier run beside the new ones, and two runs given the same folder never write
into each other's (the last to finish is the one left). A folder that exists and is not an mtjsim
output folder is not replaced: that is bad input (exit 2), said before anything runs.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from mtjsim.engine.errors import BadInput

MARKER = ".mtjsim-output"  # in every folder this module puts in place
STAGING_PREFIX = ".mtjsim-staging-"


def _is_ours(path: Path) -> bool:
    try:
        entries = {p.name for p in path.iterdir()}
    except OSError:
        return False
    # an empty folder, one of ours, or an earlier run's from before the marker (its summary or report)
    return not entries or MARKER in entries or bool(entries & {"summary.json", "analysis.json", "example1.json"})


def writable_folder(out: Path, what: str = "--out") -> None:
    """Refuses (BadInput naming the path) a folder that is, or lies below, a file, or cannot be written."""
    out = Path(out)
    for parent in (out, *out.parents):
        if parent.exists():
            if not parent.is_dir():
                raise BadInput(f"{what} {out}: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise BadInput(f"{what} {out}: {parent} is not writable (permission denied)")
            return


def make_folder(out: Path, what: str = "--out") -> Path:
    """`out` created with its parents (BadInput naming it if it cannot be)."""
    writable_folder(out, what)
    try:
        Path(out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"{what} {out}: cannot create it: {exc.strerror or exc}") from None
    return Path(out)


def check(out: Path, what: str = "--out") -> None:
    """Refuses (BadInput naming the path) a folder that cannot be written or would replace something else."""
    out = Path(out)
    writable_folder(out, what)
    if out.exists() and not _is_ours(out):
        raise BadInput(f"{what} {out}: the folder exists and is not an mtjsim output folder (it has other "
                       "files): choose another folder or remove it")


@contextlib.contextmanager
def staged(out: Path, what: str = "--out") -> Iterator[Path]:
    """Yields a fresh folder to write into; moves it to `out` at the end (replacing an earlier run's)."""
    out = Path(out)
    check(out, what)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{out.name}-", dir=out.parent))
    except OSError as exc:
        raise BadInput(f"{what} {out}: cannot create it: {exc.strerror or exc}") from None
    (tmp / MARKER).write_text("written by mtjsim: replaced whole by the next run given this folder\n")
    try:
        yield tmp
    finally:
        _put_in_place(tmp, out)


def _put_in_place(tmp: Path, out: Path) -> None:
    for _ in range(20):  # another run given the same folder may be doing the same
        trash = None
        if out.exists():
            trash = out.parent / f"{STAGING_PREFIX}old-{out.name}-{os.getpid()}-{id(tmp)}"
            with contextlib.suppress(FileNotFoundError):
                out.rename(trash)
        try:
            tmp.rename(out)
        except OSError:
            continue  # the other run put its folder there in between: replace it in turn
        finally:
            if trash is not None:
                shutil.rmtree(trash, ignore_errors=True)
        return
    raise OSError(f"could not put {tmp} in place of {out}")
