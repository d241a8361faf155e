"""Calls the FMU's C API directly (through FMPy's ctypes functions) for one bad-input case.

    python fmu_probe.py FMU CASE

Prints one JSON line: {"result": <status int | "NULL" | "instance">, "log": [messages]}. Run in a
subprocess by test_fmu_bad_input.py, so that a crash of the FMU fails that test and nothing else.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import sys
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

log: list[str] = []


def _logger(env, instance, status, category, message):
    log.append(f"{status}:{message.decode(errors='replace')}")


LOGGER = fmi2CallbackLoggerTYPE(_logger)


def main(fmu_path: str, case: str) -> None:
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = Path(extract(fmu_path, tempfile.mkdtemp()))
    resources = (unzipped / "resources").as_uri()
    guid = md.guid
    if case == "missing_resources":
        shutil.rmtree(unzipped / "resources")
    elif case == "broken_model":
        (unzipped / "resources" / "two_link.xml").write_text("<mujoco><worldbody><body><joint type='bogus'/>")
    elif case == "wrong_model":  # a valid MJCF of another size than the binary was built for
        (unzipped / "resources" / "two_link.xml").write_text(
            "<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body></worldbody></mujoco>")
    elif case == "not_a_uri":
        resources = str(unzipped / "resources")
    elif case == "wrong_guid":
        guid = "{00000000-0000-0000-0000-000000000000}"
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier="two_link")
    f = fmu._functions
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = LOGGER
    fmu_type = 0 if case == "model_exchange" else 1
    c = f["fmi2Instantiate"](b"probe", fmu_type, guid.encode(), resources.encode(), ctypes.byref(callbacks), 0, 0)
    if not c:
        print(json.dumps({"result": "NULL", "log": log}))
        return

    def real(*names):
        return (ctypes.c_uint * len(names))(*[vr[n] for n in names])

    def values(*xs):
        return (ctypes.c_double * len(xs))(*xs)

    def init():
        assert f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0) == 0
        assert f["fmi2EnterInitializationMode"](c) == 0
        assert f["fmi2ExitInitializationMode"](c) == 0

    out = values(0.0, 0.0)
    if case in {"missing_resources", "broken_model", "wrong_model", "not_a_uri", "wrong_guid", "model_exchange"}:
        result = "instance"  # should have been refused
    elif case == "step_before_init":
        result = f["fmi2DoStep"](c, 0.0, 0.01, 1)
    elif case == "get_before_init":
        result = f["fmi2GetReal"](c, real("q[1]"), 1, out)
    elif case == "nan_torque":
        init()
        result = f["fmi2SetReal"](c, real("tau[1]", "tau[2]"), 2, values(1.0, float("nan")))
    elif case == "inf_torque":
        init()
        result = f["fmi2SetReal"](c, real("tau[1]"), 1, values(float("inf")))
    elif case == "unknown_vr_get":
        init()
        result = f["fmi2GetReal"](c, (ctypes.c_uint * 1)(9999), 1, out)
    elif case == "unknown_vr_set":
        init()
        result = f["fmi2SetReal"](c, (ctypes.c_uint * 1)(9999), 1, values(1.0))
    elif case == "set_output":
        init()
        result = f["fmi2SetReal"](c, real("q[1]"), 1, values(1.0))
    elif case == "parameter_after_init":
        init()
        result = f["fmi2SetReal"](c, real("q0[1]"), 1, values(1.0))
    elif case == "nonpositive_h":
        result = f["fmi2SetReal"](c, real("h"), 1, values(0.0))
    elif case == "wrong_time":
        init()
        result = f["fmi2DoStep"](c, 0.5, 0.01, 1)
    elif case == "negative_step":
        init()
        result = f["fmi2DoStep"](c, 0.0, -0.01, 1)
    elif case == "nan_step":
        init()
        result = f["fmi2DoStep"](c, 0.0, float("nan"), 1)
    elif case == "huge_torque":  # the state overflows: a failed step, not a crash
        init()
        assert f["fmi2SetReal"](c, real("tau[1]", "tau[2]"), 2, values(1e300, -1e300)) == 0
        result = max(f["fmi2DoStep"](c, 0.01 * n, 0.01, 1) for n in range(3))
    elif case == "integer_vr":
        init()
        result = f["fmi2GetInteger"](c, (ctypes.c_uint * 1)(0), 1, (ctypes.c_int * 1)())
    elif case == "double_init":
        init()
        result = f["fmi2EnterInitializationMode"](c)
    elif case == "terminate_then_step":
        init()
        assert f["fmi2Terminate"](c) == 0
        result = f["fmi2DoStep"](c, 0.0, 0.01, 1)
    elif case == "rejected_set_changes_nothing":
        init()
        assert f["fmi2SetReal"](c, real("tau[1]", "tau[2]"), 2, values(5.0, float("nan"))) == 3
        assert f["fmi2GetReal"](c, real("tau[1]", "tau[2]"), 2, out) == 0
        result = 0 if list(out) == [0.0, 0.0] else 99
    else:
        raise SystemExit(f"unknown case {case}")
    f["fmi2FreeInstance"](c)
    print(json.dumps({"result": result, "log": log}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
