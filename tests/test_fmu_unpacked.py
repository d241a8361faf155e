"""A built FMU is unpacked once beside its file and shared by every instance; any other FMU per instance."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from plant_fmu import unpacked
from plant_fmu.build import fmu_path
from plant_fmu.stepper import FmuStepper


def _step(stepper: FmuStepper) -> list[float]:
    stepper.set_inputs(tau=[0.3, -0.2])
    stepper.do_step(0)
    return list(stepper.outputs()["q"])


def test_a_built_fmu_is_shared_unpacked_and_steps_as_a_private_copy(tmp_path):
    built = fmu_path("two_link")
    folder = unpacked.shared(built)
    assert folder == built.with_suffix(".unpacked") and (folder / "modelDescription.xml").is_file()
    with FmuStepper(built, 0.01) as a, FmuStepper(built, 0.01) as b:
        assert Path(a._unzipdir) == folder == Path(b._unzipdir)
        shared_q = _step(a)
        assert _step(b) == shared_q
    assert folder.is_dir()  # never deleted by an instance
    copy = tmp_path / "elsewhere.fmu"  # a user's FMU: no folder beside it, unpacked per instance
    shutil.copy(built, copy)
    with FmuStepper(copy, 0.01) as c:
        own = Path(c._unzipdir)
        assert own.parent != tmp_path and own != folder
        assert _step(c) == shared_q
    assert not own.exists()


def test_a_stale_folder_is_not_used_and_is_replaced_when_unpacked_again(tmp_path):
    fmu = tmp_path / "two_link.fmu"
    shutil.copy(fmu_path("two_link"), fmu)
    folder = unpacked.unpack_beside(fmu)
    assert unpacked.shared(fmu) == folder
    os.utime(fmu, ns=(1, 1))  # the file changed under it (a rebuild in place)
    assert unpacked.shared(fmu) is None
    with FmuStepper(fmu, 0.01) as s:
        assert Path(s._unzipdir) != folder
    assert unpacked.unpack_beside(fmu) == folder and unpacked.shared(fmu) == folder
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no half-made folder left
