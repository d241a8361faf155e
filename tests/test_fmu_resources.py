"""The FMU is self-contained (its own libmujoco, no mujoco package needed) and does not leak."""

from __future__ import annotations

import json
import zipfile

from conftest import run_python

SELF_CONTAINED = r"""
import json, sys
sys.modules["mujoco"] = None  # importing mujoco now fails: the FMU must not need the package
from plant_fmu.stepper import FmuStepper
with FmuStepper(sys.argv[1], 0.01) as plant:
    for k in range(10):
        plant.set_inputs(tau=[0.1, 0.0]); plant.do_step(k)
    q = plant.outputs()["q"].tolist()
    unzipped = str(plant._unzipdir)
    libs = sorted({line.split()[-1] for line in open("/proc/self/maps") if "libmujoco" in line})
print(json.dumps({"q": q, "libs": libs, "unzipped": unzipped}))
"""

RSS = r"""
import ctypes, json, sys
import numpy as np
from plant_fmu.stepper import FmuStepper

def rss_kb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])

plant = FmuStepper(sys.argv[1], 0.01)
tau = np.array([0.3, -0.1])
def steps(a, b):
    for k in range(a, b):
        plant.set_inputs(tau=tau); plant.do_step(k); plant.outputs()
steps(0, 2000)
before = rss_kb(); steps(2000, 102000); step_growth = rss_kb() - before

f, fmu, md = plant._fmu._functions, plant._fmu, plant.model_description
resources = (__import__("pathlib").Path(plant._unzipdir) / "resources").as_uri().encode()
def cycle():
    c = f["fmi2Instantiate"](b"cycle", 1, md.guid.encode(), resources, ctypes.byref(plant._callbacks), 0, 0)
    assert c
    assert f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert f["fmi2EnterInitializationMode"](c) == 0 and f["fmi2ExitInitializationMode"](c) == 0
    for k in range(10):
        assert f["fmi2DoStep"](c, k * 0.01, 0.01, 1) == 0
    s = ctypes.c_void_p()
    assert f["fmi2GetFMUstate"](c, ctypes.byref(s)) == 0 and f["fmi2FreeFMUstate"](c, ctypes.byref(s)) == 0
    assert f["fmi2Terminate"](c) == 0
    f["fmi2FreeInstance"](c)
for _ in range(50):
    cycle()
before = rss_kb()
for _ in range(1000):
    cycle()
cycle_growth = rss_kb() - before
plant.close()
print(json.dumps({"step_growth_kb": step_growth, "cycle_growth_kb": cycle_growth}))
"""


def test_fmu_layout(two_link_fmu):
    names = set(zipfile.ZipFile(two_link_fmu).namelist())
    for required in ("modelDescription.xml", "binaries/linux64/two_link.so", "resources/two_link.xml",
                     "sources/mujoco_fmu.c", "sources/mtj_config.h", "sources/BUILD.md",
                     "documentation/mujoco-LICENSE"):
        assert required in names, required
    assert any(n.startswith("binaries/linux64/libmujoco.so.") for n in names)


def test_fmu_runs_without_the_mujoco_package(two_link_fmu):
    proc = run_python(SELF_CONTAINED, str(two_link_fmu))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["libs"], "libmujoco was not loaded at all?"
    assert all(lib.startswith(out["unzipped"]) for lib in out["libs"]), out
    assert out["q"] != [0.03, 1.5707963267948966]


def test_memory_does_not_grow(two_link_fmu):
    """RSS growth over 10^5 steps and over 1000 instantiate/free cycles (after 50 warm-up cycles) < 1 MB."""
    proc = run_python(RSS, str(two_link_fmu), timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    print(out)
    assert out["step_growth_kb"] < 1024, out
    assert out["cycle_growth_kb"] < 1024, out
