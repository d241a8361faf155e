"""A second, independent FMI importer (libcosim, through libcosimpy) runs the FMU like FMPy does."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description

from plant_fmu.stepper import FmuStepper

libcosimpy = pytest.importorskip("libcosimpy", reason="libcosimpy is part of the test extra")
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimManipulator import CosimManipulator  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

DT = 0.01
TICKS = 300


def torque(n: int) -> list[float]:
    t = n * DT
    return [2.0 * np.sin(3.0 * t) + 0.5, 1.5 * np.cos(2.0 * t)]


def test_libcosim_matches_fmpy(two_link_fmu):
    log_output_level(CosimLogLevel.WARNING)
    vr = {v.name: v.valueReference for v in read_model_description(str(two_link_fmu)).modelVariables}
    outputs = [vr[n] for n in ("q[1]", "q[2]", "qd[1]", "qd[2]")]
    execution = CosimExecution.from_step_size(round(DT * 1e9))  # nanoseconds
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(two_link_fmu), instance_name="plant"))
    override = CosimManipulator.create_override()
    execution.add_manipulator(override)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    cosim_rows = []
    for n in range(TICKS):
        override.slave_real_values(index, [vr["tau[1]"], vr["tau[2]"]], torque(n))
        assert execution.step(1), execution.status()
        cosim_rows.append(observer.last_real_values(index, outputs))

    with FmuStepper(two_link_fmu, DT) as plant:
        fmpy_rows = []
        for n in range(TICKS):
            plant.set_inputs(tau=torque(n))
            plant.do_step(n)
            o = plant.outputs()
            fmpy_rows.append([*o["q"], *o["qd"]])
    cosim, fmpy = np.array(cosim_rows), np.array(fmpy_rows)
    assert np.abs(cosim[-1] - cosim[0]).max() > 0.5  # it moved
    # libcosim passes time as integer nanoseconds, FMPy as k*dt: the same steps, the same numbers
    np.testing.assert_allclose(cosim, fmpy, rtol=0, atol=1e-12)
    print(f"max |libcosim - FMPy| over {TICKS} ticks: {np.abs(cosim - fmpy).max():.1e}")
