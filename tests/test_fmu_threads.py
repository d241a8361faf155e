"""Two instances of the two_link FMU stepped at the same time on two threads, as libcosim does.

Each instance gives, bit for bit, what it gives stepped alone; a MuJoCo error (mju_error, caught by
the FMU) or a diverging step of one instance is reported to that instance's logger and status only,
while the other goes on unaffected; MuJoCo errors and warnings of the host's own MuJoCo calls on a
third thread reach the host's handlers, never an FMU logger; the host's process-wide handlers and
timer are as they were afterwards. FMPy's ctypes calls release the GIL, so the two doSteps really run
concurrently.

Both ways an importer can hold two instances are covered: from one loaded binary ("shared", libcosim
with one FMU) and from two copies of the binary ("copies": two FMUs, or FmuStepper, which unpacks the
FMU once per instance); both share one libmujoco, and so MuJoCo's process-wide state. Every case runs
in its own interpreter (a wrongly routed MuJoCo error exits the process): ``main`` below, through
conftest.run_python.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import sys
import tempfile
import threading
from pathlib import Path

import pytest

DT = 0.01
STEPS = 4000  # per instance and run: ~0.1 s of doSteps (10 RK4 substeps each)
MIN_CYCLES = 30  # failing runs of the erring instance, at least, while the other steps

# A variant of two_link (same nq, nv) that fails inside mj_step with a real MuJoCo error: contacts on,
# a wall the second link reaches at t = 0.095 s (in doStep 9), and too little memory for the first contact
# (mju_error "mj_stackAlloc: out of memory"), while the free motion before needs no more.
#
# How much memory a contact needs is MuJoCo's own business and changes between versions: at the first
# contact the arena (contacts, constraints and MuJoCo's stack share one block of <size memory>) peaks at
# 2404 bytes with MuJoCo 4.0.1 and at 1696 with 4.1.0 (its changelog: "fused contact Jacobian construction
# and direct sparse CSR contact assembly"), the free motion at 1000 and 1016. A fixed size (this test had
# 1960) errs on one and runs clean on the other; MuJoCo's error path is the same in both. So the size is
# measured with the MuJoCo that runs the FMU (the process loads one libmujoco: checked below): the first
# contact's peak less 8 bytes. The contact and its constraints still fit (were they the ones left without
# room, MuJoCo would drop them with a warning, not fail), and the stack allocated on top of them runs out:
# mj_stackAlloc's mju_error, which MuJoCo's own mj_step is checked to raise here before the FMU is.
WALL = '<geom name="wall" type="box" size="3 0.05 0.5" pos="0 1.25 0" contype="1" conaffinity="1" mass="0"/>'
WALL_STEP = 9  # the doStep [0.09, 0.10] in which the arm meets the wall (the geometry's, not MuJoCo's)


def wall_model(xml: str, memory: int | str) -> str:
    out = xml.replace('contact="disable" constraint="disable" ', "")
    out = out.replace('contype="0" conaffinity="0"', 'contype="1" conaffinity="1"')
    out = out.replace("<worldbody>", f"<worldbody>\n    {WALL}", 1)
    out = out.replace("<option ", f'<size memory="{memory}"/>\n  <option ', 1)
    assert out.count("contype=\"1\"") == 2 and "memory" in out and "contact=" not in out
    return out


def wall_memory(xml: str) -> dict:
    """The wall model's arena size, measured with this process's MuJoCo stepped as the FMU steps it (RK4 at
    the model's 1 ms from its keyframe): the peak use before the wall and at it, the size chosen (the
    contact's peak less 8 bytes), and what mj_step does with that size: the error it raises, when."""
    import mujoco

    def stepped(memory):
        m = mujoco.MjModel.from_xml_string(wall_model(xml, memory))
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
        return m, d

    m, d = stepped("1M")
    free = 0
    while d.ncon == 0 and d.time < 0.2:  # until the substep that meets the wall
        free = d.maxuse_arena
        mujoco.mj_step(m, d)
    contact, contact_t = d.maxuse_arena, d.time
    memory = contact - 8
    m, d = stepped(memory)
    error = None
    try:
        while d.time < 0.2:
            mujoco.mj_step(m, d)
    except mujoco.FatalError as exc:
        error = str(exc).splitlines()[0]
    return {"free": free, "contact": contact, "contact_t": contact_t, "memory": memory, "error": error,
            "error_t": d.time, "version": mujoco.__version__}


def torque(seed: int, k: int) -> tuple[float, float]:
    import math

    t = k * DT
    return (2.0 * math.sin(3.0 * t + seed) + 0.5 * seed, 1.5 * math.cos((2.0 + seed) * t))


# --------------------------------------------------------------------------------- in the subprocess --


class Instance:
    """One FMU instance through FMPy's ctypes functions, with its own logger (a list of "status:text")."""

    def __init__(self, unzipdir: Path, name: str, resources: Path | None = None):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        md = read_model_description(str(unzipdir / "modelDescription.xml"))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.name = name
        self.log: list[str] = []
        self.foreign: list[str] = []  # messages that came with another instance name
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), modelIdentifier="two_link",
                             instanceName=name)
        self.f = self.fmu._functions
        uri = (resources or unzipdir / "resources").as_uri()
        self.c = self.f["fmi2Instantiate"](name.encode(), 1, md.guid.encode(), uri.encode(),
                                           ctypes.byref(self._callbacks), 0, 0)
        assert self.c, self.log
        self.tau_vr = (ctypes.c_uint * 2)(self.vr["tau[1]"], self.vr["tau[2]"])
        self.out_vr = (ctypes.c_uint * 4)(*(self.vr[n] for n in ("q[1]", "q[2]", "qd[1]", "qd[2]")))
        self.tau = (ctypes.c_double * 2)()
        self.out = (ctypes.c_double * 4)()

    def _log(self, env, instance, status, category, message):
        text = f"{status}:{message.decode(errors='replace').replace('%%', '%')}"
        (self.log if instance.decode() == self.name else self.foreign).append(text)

    def start(self) -> None:
        f, c = self.f, self.c
        assert f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0) == 0, self.log
        assert f["fmi2EnterInitializationMode"](c) == 0, self.log
        assert f["fmi2ExitInitializationMode"](c) == 0, self.log

    def reset(self) -> None:
        assert self.f["fmi2Reset"](self.c) == 0, self.log

    def step(self, k: int, tau) -> int:
        self.tau[0], self.tau[1] = tau
        status = self.f["fmi2SetReal"](self.c, self.tau_vr, 2, self.tau)
        if status > 1:
            return status
        return self.f["fmi2DoStep"](self.c, k * DT, DT, 1)

    def outputs(self) -> list[float]:
        assert self.f["fmi2GetReal"](self.c, self.out_vr, 4, self.out) == 0, self.log
        return list(self.out)

    def free(self) -> None:
        self.f["fmi2FreeInstance"](self.c)
        self.fmu.freeLibrary()


def bits(rows) -> list:
    """A run with every float as its exact bits (hex), so that == means bit-identical."""
    return [[x.hex() if isinstance(x, float) else x for x in r] if isinstance(r, list) else r for r in rows]


def digest(rows) -> str:
    return hashlib.sha256(repr(bits(rows)).encode()).hexdigest()[:16]


def smooth_run(inst: Instance, seed: int) -> list:
    """STEPS steps with a smooth torque; the outputs after each (the states must stay bit-identical)."""
    rows = []
    for k in range(STEPS):
        status = inst.step(k, torque(seed, k))
        rows.append([status, *inst.outputs()])
    return rows


def failing_cycle(inst: Instance, cycle: int) -> list:
    """One run of the wall model that ends in an fmi2Error: with no torque, the MuJoCo error at the wall
    (even cycles); with a huge torque, a diverging first step (odd cycles). Returns what it saw."""
    inst.reset()
    inst.start()
    logged = len(inst.log)
    rows: list = []
    for k in range(40):
        tau = (0.0, 0.0) if cycle % 2 == 0 else (1e300, -1e300)
        status = inst.step(k, tau)
        if status != 0:
            rows.append(["failed", k, status])
            break
        rows.append(inst.outputs())
    else:
        rows.append(["did not fail"])
    return [rows, inst.log[logged:]]


def same(cycle: list, alone: list) -> bool:
    """Two failing cycles saw the same: bit-identical outputs, the same failure, the same messages."""
    return bits(cycle[0]) == bits(alone[0]) and cycle[1] == alone[1]


def load_libmujoco(unzipdir: Path) -> ctypes.CDLL:
    """The process's libmujoco, the one the FMU uses (by SONAME: whichever copy was loaded first)."""
    name = next((unzipdir / "binaries" / "linux64").glob("libmujoco.so.*")).name
    return ctypes.CDLL(name)


def main(case: str, fmu: str) -> None:
    import mujoco  # the host uses MuJoCo's Python bindings too: they share the FMU's libmujoco
    from fmpy import extract

    tmp = Path(tempfile.mkdtemp(prefix="mtjsim-threads-"))
    first = Path(extract(fmu, str(tmp / "a")))
    second = first if case.endswith("shared") else Path(extract(fmu, str(tmp / "b")))
    erring = case.startswith("error")
    resources_b = None
    wall = None
    if erring:  # B gets the wall model (and still its own binary or A's, by case)
        resources_b = tmp / "wall"
        resources_b.mkdir()
        xml = (first / "resources" / "two_link.xml").read_text()
        wall = wall_memory(xml)
        (resources_b / "two_link.xml").write_text(wall_model(xml, wall["memory"]))

    # The host: its own MuJoCo data (the bindings then install their profiling timer, mjcb_time), its
    # own legacy error and warning handlers, and a thread of its own that raises MuJoCo errors and warnings.
    host_model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='.1'/>"
                                                "</body></worldbody></mujoco>")
    host_data = mujoco.MjData(host_model)
    lib = load_libmujoco(first)
    host_seen: list[str] = []
    handler_type = ctypes.CFUNCTYPE(None, ctypes.c_char_p)
    host_error = handler_type(lambda m: host_seen.append("error:" + m.decode()))
    host_warning = handler_type(lambda m: host_seen.append("warning:" + m.decode()))
    cell = {n: ctypes.c_void_p.in_dll(lib, n) for n in ("mju_user_error", "mju_user_warning", "mjcb_time")}
    cell["mju_user_error"].value = ctypes.cast(host_error, ctypes.c_void_p).value
    cell["mju_user_warning"].value = ctypes.cast(host_warning, ctypes.c_void_p).value
    host_before = {n: c.value for n, c in cell.items()}
    lib.mju_error.argtypes = lib.mju_warning.argtypes = [ctypes.c_char_p]

    # Each instance alone, on this thread.
    a = Instance(first, "A")
    a.start()
    alone_a = smooth_run(a, seed=0)
    b = Instance(second, "B", resources_b)
    if erring:
        alone_b = [failing_cycle(b, 0), failing_cycle(b, 1)]
    else:
        b.start()
        alone_b = smooth_run(b, seed=1)
    a.reset()
    a.start()
    if not erring:
        b.reset()
        b.start()

    # Both at once, on two threads (and the host's thread).
    barrier = threading.Barrier(3)
    a_done = threading.Event()
    result: dict = {"b_cycles": [], "b_cycles_during_a": 0, "host_calls": 0, "errors": []}

    def run_a():
        try:
            barrier.wait()
            result["a"] = smooth_run(a, seed=0)
        except BaseException as exc:
            result["errors"].append(f"A: {exc!r}")
        finally:
            a_done.set()

    def run_b():
        try:
            barrier.wait()
            if not erring:
                result["b"] = smooth_run(b, seed=1)
                return
            n = 0
            while not a_done.is_set() or n < MIN_CYCLES:
                result["b_cycles"].append(failing_cycle(b, n))
                result["b_cycles_during_a"] += not a_done.is_set()
                n += 1
        except BaseException as exc:
            result["errors"].append(f"B: {exc!r}")

    def run_host():
        barrier.wait()
        while not a_done.is_set():
            n = result["host_calls"]
            lib.mju_warning(f"host warning {n}".encode())
            lib.mju_error(f"host error {n}".encode())  # the host's handler returns: so does mju_error
            mujoco.mj_step(host_model, host_data)
            result["host_calls"] += 1

    threads = [threading.Thread(target=t) for t in (run_a, run_b, run_host)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()

    host_after = {n: c.value for n, c in cell.items()}
    expected_host = [f"{kind}:host {kind} {n}" for n in range(result["host_calls"]) for kind in ("warning", "error")]
    mapped = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines()}
    report = {
        "errors": result["errors"],
        "wall": wall,
        "a_equal": bits(result.get("a", [])) == bits(alone_a),
        "a_digest": [digest(alone_a), digest(result.get("a", []))],
        "a_log": a.log,
        "b_equal": (all(same(c, alone_b[i % 2]) for i, c in enumerate(result["b_cycles"])) if erring
                    else bits(result.get("b", [])) == bits(alone_b)),
        "b_alone": alone_b if erring else digest(alone_b),
        "b_cycles": len(result["b_cycles"]),
        "b_cycles_during_a": result["b_cycles_during_a"],
        "b_mismatch": next((c for i, c in enumerate(result["b_cycles"]) if not same(c, alone_b[i % 2])), None),
        "foreign": a.foreign + b.foreign,
        "host_calls": result["host_calls"],
        "host_seen_ok": host_seen == expected_host,
        "host_seen_tail": host_seen[-4:],
        "host_handlers_kept": host_after == host_before,
        "host_timer_set": bool(host_before["mjcb_time"]),
        "libmujoco_loaded": sum("libmujoco" in m for m in mapped),
        "fmu_binaries": sum(m.endswith("two_link.so") for m in mapped),
    }
    a.free()
    b.free()
    print(json.dumps(report))


# ---------------------------------------------------------------------------------------- the tests --

RUN = f"import runpy; runpy.run_path({str(Path(__file__))!r}, run_name='__main__')"


def run_case(case: str, fmu: Path) -> dict:
    from conftest import run_python

    proc = run_python(RUN, case, str(fmu), timeout=300)
    assert proc.returncode == 0, f"the process died (rc={proc.returncode}): {proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def check_host(out: dict, case: str) -> None:
    assert out["fmu_binaries"] == (1 if case.endswith("shared") else 2)
    assert out["libmujoco_loaded"] == 1, "the FMU and the host must share one libmujoco for this test"
    assert out["host_calls"] > 0
    assert out["host_seen_ok"], out["host_seen_tail"]  # every host error and warning, in order, to the host
    assert out["host_handlers_kept"]  # legacy handlers and the timer as the host left them
    assert out["host_timer_set"]  # (the bindings' timer was there to be switched off and put back)
    assert out["foreign"] == []


@pytest.mark.parametrize("case", ["steps_shared", "steps_copies"])
def test_concurrent_instances_step_as_alone(two_link_fmu, case):
    out = run_case(case, two_link_fmu)
    assert out["errors"] == []
    assert out["a_equal"], out["a_digest"]
    assert out["b_equal"]
    assert out["a_log"] == []
    check_host(out, case)


@pytest.mark.parametrize("case", ["error_shared", "error_copies"])
def test_an_error_stays_with_its_instance(two_link_fmu, case):
    out = run_case(case, two_link_fmu)
    assert out["errors"] == []
    # the wall model's memory, as this MuJoCo needs it: enough for the free motion, not for the first
    # contact, and with it MuJoCo's own mj_step raises the out-of-memory error at the wall
    wall = out["wall"]
    assert wall["free"] <= wall["memory"] < wall["contact"], wall
    assert WALL_STEP * DT <= wall["contact_t"] < (WALL_STEP + 1) * DT, wall
    assert wall["error"] and wall["error"].startswith("mj_stackAlloc: out of memory"), wall
    assert WALL_STEP * DT <= wall["error_t"] < (WALL_STEP + 1) * DT, wall
    # the erring instance, alone: that MuJoCo error inside mj_step, then a diverging step, both fmi2Error
    (mj_rows, mj_log), (div_rows, div_log) = out["b_alone"]
    assert mj_rows[-1] == ["failed", WALL_STEP, 3], (mj_rows[-1], wall)  # the step in which the arm meets the wall
    assert any(m.startswith(f"3:fmi2DoStep: MuJoCo error at t={WALL_STEP * DT:g}") and wall["error"] in m
               for m in mj_log), (mj_log, wall)
    assert div_rows[-1] == ["failed", 0, 3] and any("diverged" in m for m in div_log), div_log
    # concurrently: many failing cycles while A stepped, each exactly as alone; A unaffected, silent
    assert out["b_cycles"] >= MIN_CYCLES and out["b_cycles_during_a"] >= 10, out
    assert out["b_equal"], out["b_mismatch"]
    assert out["a_equal"], out["a_digest"]
    assert out["a_log"] == []
    check_host(out, case)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
