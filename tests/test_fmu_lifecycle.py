"""Reset, re-instantiation, several instances, FMU state get/set/serialise, the wrapper's contract."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from plant_fmu.stepper import FmuStepper, PlantError

DT = 0.01


def tau(n: int) -> np.ndarray:
    return np.array([np.sin(0.05 * n), 0.5 * np.cos(0.03 * n)])


def run(plant: FmuStepper, start: int, stop: int) -> np.ndarray:
    rows = []
    for n in range(start, stop):
        plant.set_inputs(tau=tau(n))
        plant.do_step(n)
        o = plant.outputs()
        rows.append(np.concatenate([o["q"], o["qd"]]))
    return np.array(rows)


def test_reset_and_reinstantiation_reproduce_bit_for_bit(two_link_fmu):
    with FmuStepper(two_link_fmu, DT) as plant:
        first = run(plant, 0, 300)
        plant.reset()
        after_reset = run(plant, 0, 300)
    with FmuStepper(two_link_fmu, DT) as plant:
        fresh = run(plant, 0, 300)
    assert np.array_equal(first, after_reset)
    assert np.array_equal(first, fresh)


def test_reset_restores_default_parameters(two_link_fmu):
    with FmuStepper(two_link_fmu, DT, start_values={"q0": [1.0, 0.0]}) as plant:
        plant.reset()
        np.testing.assert_array_equal(plant.outputs()["q"], [0.03, np.pi / 2])


def test_two_instances_interleaved_are_independent(two_link_fmu):
    with FmuStepper(two_link_fmu, DT) as solo:
        alone = run(solo, 0, 200)
    a = FmuStepper(two_link_fmu, DT, instance_name="a")
    b = FmuStepper(two_link_fmu, DT, instance_name="b", start_values={"q0": [1.0, -1.0]})
    try:
        rows_a, rows_b = [], []
        for n in range(200):
            a.set_inputs(tau=tau(n))
            b.set_inputs(tau=-3 * tau(n))
            a.do_step(n)
            b.do_step(n)
            rows_a.append(np.concatenate(list(a.outputs().values())))
            rows_b.append(np.concatenate(list(b.outputs().values())))
    finally:
        a.close()
        b.close()
    assert np.array_equal(np.array(rows_a), alone)
    assert not np.allclose(np.array(rows_b), alone)


def test_fmu_state_round_trip(two_link_fmu):
    with FmuStepper(two_link_fmu, DT) as plant:
        run(plant, 0, 50)
        state = plant.save_state()
        ahead = run(plant, 50, 150)
        plant.restore_state(state)
        again = run(plant, 50, 150)
        plant.free_state(state)
    assert np.array_equal(ahead, again)


def test_fmu_state_serialisation_round_trip(two_link_fmu):
    with FmuStepper(two_link_fmu, DT) as plant:
        run(plant, 0, 40)
        fmu = plant._fmu
        state = plant.save_state()
        blob = fmu.serializeFMUstate(state)
        plant.free_state(state)
        ahead = run(plant, 40, 100)
        restored = fmu.deSerializeFMUstate(blob)
        plant.restore_state(restored)
        again = run(plant, 40, 100)
        plant.free_state(restored)
        # a truncated or foreign blob is refused, not trusted
        with pytest.raises(Exception, match="fmi2DeSerializeFMUstate"):
            fmu.deSerializeFMUstate(blob[:-8])
        bad = bytearray(blob)
        bad[0] ^= 0xFF
        with pytest.raises(Exception, match="fmi2DeSerializeFMUstate"):
            fmu.deSerializeFMUstate(bytes(bad))
    assert np.array_equal(ahead, again)


def test_last_successful_time_is_exact(two_link_fmu):
    with FmuStepper(two_link_fmu, 0.0125) as plant:
        for n in range(7):
            plant.do_step(n)
        t = ctypes.c_double()
        plant._call("fmi2GetRealStatus", plant._fmu.component, 2, ctypes.byref(t))  # fmi2LastSuccessfulTime
    assert t.value == 6 * 0.0125 + 0.0125


def test_wrapper_errors_name_function_and_reason(two_link_fmu):
    with FmuStepper(two_link_fmu, DT) as plant:
        with pytest.raises(PlantError, match=r"fmi2SetReal failed \(error\).*not finite"):
            plant.set_inputs(tau=[np.nan, 0.0])
        with pytest.raises(PlantError, match=r"fmi2DoStep failed \(error\).*differs from the FMU's time"):
            plant.do_step(5)
        with pytest.raises(ValueError, match="tau has 2 element"):
            plant.set_inputs(tau=[1.0, 2.0, 3.0])
        with pytest.raises(KeyError, match="no variable 'force'"):
            plant.set_inputs(force=[1.0, 2.0])
        with pytest.raises(ValueError, match="output"):
            plant.set_inputs(q=[1.0, 2.0])
        plant.do_step(0)  # the rejected calls changed nothing: the instance steps on
    with pytest.raises(PlantError, match=r"fmi2SetReal failed.*h = -1 must be > 0"):
        FmuStepper(two_link_fmu, DT, start_values={"h": -1.0})
