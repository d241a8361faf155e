"""An FMU unpacked once, beside the file, for every instance to share.

Unpacking the two-link FMU (MuJoCo's library is 7.5 MB of it) takes ≈ 50 ms, paid by every run in
process and by every plant node. The FMUs mtjsim builds are immutable files in its cache (named by
their content hash), so the builder unpacks each once into ``NAME.unpacked/`` beside ``NAME.fmu``, with a
stamp of the file it came from (size and modification time); an instance uses that folder only while
the stamp still matches the file, and never deletes it. Any other FMU is unpacked per instance into a
temporary folder, as before. Several instances (threads, processes) sharing one unpacked FMU load one
binary, which the FMU supports (tests/test_fmu_threads.py).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from fmpy import extract

STAMP = ".unpacked-from"


def _stamp(fmu: Path) -> str:
    st = fmu.stat()
    return f"{st.st_size} {st.st_mtime_ns}\n"


def folder_for(fmu: Path) -> Path:
    return fmu.with_suffix(".unpacked")


def shared(fmu: Path) -> Path | None:
    """The unpacked folder of `fmu` if there is one and it was unpacked from this very file, else None."""
    folder = folder_for(fmu)
    try:
        return folder if (folder / STAMP).read_text() == _stamp(fmu) else None
    except OSError:
        return None


def unpack_beside(fmu: Path) -> Path:
    """Unpacks `fmu` into its folder (atomically: a rename; a concurrent unpacker's folder is as good)."""
    done = shared(fmu)
    if done is not None:
        return done
    folder = folder_for(fmu)
    tmp = Path(tempfile.mkdtemp(prefix=f".{fmu.stem}-", dir=fmu.parent))
    try:
        extract(str(fmu), str(tmp))
        (tmp / STAMP).write_text(_stamp(fmu))
        if folder.exists():  # a stale one (the file was rebuilt): replaced
            shutil.rmtree(folder, ignore_errors=True)
        with contextlib.suppress(OSError):  # another process got there first: its folder is as good
            os.rename(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return folder
