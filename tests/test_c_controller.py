"""examples/c_controller: a controller in C written from docs/interface.md alone, against mtjsim's plant.

Off the VM: it compiles with -Werror, its self-test prints the document's worked examples byte for byte, and its
law (TJ, MTJ) gives mtjsim's commands on the readings of an in-process run. Over vcan0 (``-m vcan``, the VM stage,
ci/vcan-vm.sh): `mtjsim plant example1` against it, in lockstep (the run is the in-process run's, and its ticks.csv
is mtjsim's own controller's) and realtime, and at start-up with a wrong key and with a wrong interface version
(both sides stop, saying why). Each vcan test is one short run: process starts cost tens of seconds under the VM's
software emulation.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, MTJSIM, run, user_env

from bridge.secoc import new_key_file
from mtjsim.engine import plan
from mtjsim.engine.plan import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "examples" / "c_controller"
DOC = ROOT / "docs" / "interface.md"
BLOCK = re.compile(r"^```text example=(?P<name>[\w-]+)\n(?P<body>.*?)^```$", re.M | re.S)
DURATION = 1.0  # s of simulated time: 100 ticks
COLUMNS = ["tick", "tau_cmd[1]", "tau_cmd[2]", "k[1]", "k[2]", "e_meas[1]", "e_meas[2]"]


def _missing(why: str):
    if os.environ.get("MTJSIM_REQUIRE_VCAN"):
        pytest.fail(why)
    pytest.skip(why)


def build(out: Path) -> Path:
    """make in examples/c_controller, the binary into `out` (skipped without cc or libcrypto's headers, except in
    the VM stage)."""
    if shutil.which("cc") is None or shutil.which("make") is None:
        _missing("no cc or make on this machine (ci/install-system.sh installs them)")
    if not Path("/usr/include/openssl/cmac.h").exists():
        _missing("no libcrypto headers (/usr/include/openssl/cmac.h: libssl-dev, ci/install-system.sh)")
    out.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["make", "-B", "-C", str(SRC), f"OUT={out}"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "-Werror" in r.stdout  # the warnings are errors
    return out / "mtj_ctrl"


@pytest.fixture(scope="module")
def c_ctrl(tmp_path_factory) -> Path:
    """The controller built here, or the one ci/vcan-vm.sh built on the host before the VM (MTJSIM_C_CONTROLLER:
    compiling under software emulation costs a minute) where it is newer than every source file."""
    prebuilt = os.environ.get("MTJSIM_C_CONTROLLER")
    if prebuilt and Path(prebuilt).is_file():
        built = Path(prebuilt).stat().st_mtime
        if all(f.stat().st_mtime <= built for f in SRC.iterdir() if f.is_file()):
            return Path(prebuilt)
    return build(tmp_path_factory.mktemp("c_controller"))


# -- off the VM ----------------------------------------------------------------------------------------------


def _doc_frames() -> dict[str, list[str]]:
    """Each worked example's frames as the document prints them: `0x080 [ 8]  0E 02 …` → "0x080 0E 02 …"."""
    out = {}
    for m in BLOCK.finditer(DOC.read_text()):
        frames = re.findall(r"^(0x[0-9a-f]{3}) \[ 8\]  ((?:[0-9A-F]{2} ?){8})$", m["body"], re.M)
        out[m["name"]] = [f"{i} {b.strip()}" for i, b in frames]
    return out


def test_selftest_prints_the_documents_worked_examples(c_ctrl):
    r = subprocess.run([str(c_ctrl), "--selftest"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    got: dict[str, list[str]] = {}
    for line in r.stdout.splitlines():
        name, *rest = line.split(" ", 1)
        got.setdefault(name, []).append(rest[0] if rest else "")
    assert got["crc8"] == ["check DF"]  # CRC-8/AUTOSAR's check value (§2.2)
    doc = _doc_frames()
    for name in ("e2e-sync", "e2e-sensor", "e2e-command", "e2e-status"):
        assert f"{doc[name][0].split(' ', 1)[0]} {got[name][0]}" == doc[name][0], name
    for name in ("secoc-plant-set", "secoc-command-set", "secoc-heartbeat", "secoc-command-set-hmac"):
        assert got[name] == doc[name], name
    assert got["verifier"] == ["reordered set verified", "replayed set refused", "forged set refused, MAC failures 1"]


def _inproc(tmp_path: Path, law: str) -> dict[str, np.ndarray]:
    s = load_scenario(EXAMPLE1, ["engine=inproc", f"controller.law={law}", f"timing.duration={DURATION}"])
    run(s, tmp_path, plots=False)
    with (tmp_path / "ticks.csv").open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def mtjsim_controller(ticks: dict[str, np.ndarray], law: str) -> np.ndarray:
    """What mtjsim's own controller computes and logs (its ticks.csv's columns) on the readings of a run: the law
    built as the engine builds it, its command clamped by the codec."""
    s = load_scenario(EXAMPLE1, [f"controller.law={law}"])
    spec = plan.plant_spec(s, build=False)
    the_law, reference, codec = plan.make_law(s, spec), plan.make_reference(s, spec), plan.codec(s, spec)
    memory = the_law.initial_memory()
    rows = []
    for n in range(len(ticks["t"])):
        q = np.array([ticks["q_meas[1]"][n], ticks["q_meas[2]"][n]])
        qd = np.array([ticks["qd_meas[1]"][n], ticks["qd_meas[2]"][n]])
        t = n * s.timing.dt
        out, memory = the_law.compute(t, q, qd, reference.sample(t), memory)
        tau, _ = codec.clamp_commands(out.tau)
        rows.append([n, *tau, *out.k, *out.e])
    return np.array(rows)


def quantised(tau: np.ndarray) -> np.ndarray:
    scale = 1000 / (2**23 - 1)  # example1's tau_range 1000 (§1.4)
    return np.round(tau / scale) * scale


@pytest.mark.parametrize("law", ["tj", "mtj"])
def test_the_c_law_computes_mtjsims_commands(c_ctrl, tmp_path, law):
    ticks = _inproc(tmp_path, law)
    ref = mtjsim_controller(ticks, law)
    cols = ("q_meas[1]", "q_meas[2]", "qd_meas[1]", "qd_meas[2]")
    lines = "".join(" ".join([str(n), *(repr(float(ticks[k][n])) for k in cols)]) + "\n" for n in range(len(ref)))
    r = subprocess.run([str(c_ctrl), "--law-check", "--law", law], input=lines, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    c = np.array([[float(v) for v in line.split()] for line in r.stdout.splitlines()])
    assert c.shape == (len(ref), 6)
    diff = np.abs(c - ref[:, 1:]).max(axis=0)
    print(law, "max |C − mtjsim| per column", dict(zip(COLUMNS[1:], diff.tolist(), strict=True)))
    # the same formulas in the same order (MuJoCo's kinematics, NumPy's products): e and k to within a few units in
    # the last place (k = exp(·): libm's in C, NumPy's own vectorised exp in mtjsim, which may differ by one ulp —
    # seen once, 1.1e-16, in a clean-clone run), τ within 1e-9 (NumPy's BLAS kernel for J q̇ is the CPU's: exact
    # with FMA, 2.5e-14 N·m in the CI's VM)
    assert diff[2:6].max() <= 4 * np.finfo(float).eps and diff[0:2].max() < 1e-9
    # what goes on the bus is the same: the commands' raw values (and so what the plant applies) are equal
    np.testing.assert_array_equal(quantised(c[:, 0:2]), quantised(ref[:, 1:3]))
    np.testing.assert_array_equal(quantised(ref[:, 1:3]), np.c_[ticks["tau_cmd[1]"], ticks["tau_cmd[2]"]])


# -- over vcan0 ----------------------------------------------------------------------------------------------

VCAN = pytest.mark.vcan


def _candump_first(frame_id: int) -> subprocess.Popen:
    """Waits (in a process of its own) for the first frame of `frame_id` on vcan0."""
    if shutil.which("candump") is None:
        _missing("candump (can-utils) is not installed")
    return subprocess.Popen(["candump", "-n", "1", "-L", f"vcan0,{frame_id:03X}:7FF"], stdout=subprocess.PIPE,
                            text=True)


def start_plant(args: list[str], log: Path):
    """`mtjsim plant …` as a child process: forked from this one, which has imported what the plant needs (a process
    of its own spends tens of seconds importing under the VM's emulation), where it can (one thread), else spawned."""
    import mtjsim.cli
    import mtjsim.engine.node  # (the plant's imports, before the fork)
    import plant_fmu.node  # noqa: F401
    from mtjsim.engine import fork

    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as f:
        if fork.can_fork():
            return fork.fork_call(lambda: mtjsim.cli.main(args), f.fileno(), lambda: None)
        return subprocess.Popen([*MTJSIM, *args], env=user_env(), stdout=subprocess.DEVNULL, stderr=f)


class Pair:
    """`mtjsim plant example1` over vcan0 (its logs in out/plant) and the C controller beside it."""

    def __init__(self, c_ctrl: Path, out: Path, key: Path, sets: list[str], args: list[str],
                 ctrl_key: Path | None = None, ctrl_after_plant: bool = False):
        self.out = out
        sets = ["bus.interface=socketcan", "bus.channel=vcan0", f"security.key_file={key}", *sets]
        cmd = [*MTJSIM, "plant", str(EXAMPLE1), "--node-out", str(out / "plant")]
        for s in sets:
            cmd += ["--set", s]
        self.ctrl_cmd = [str(c_ctrl), "--channel", "vcan0", "--key", str(ctrl_key or key), "--out",
                         str(out / "ticks.csv"), *args]
        watch = _candump_first(0x700) if ctrl_after_plant else None
        self.t0 = time.monotonic()
        self.plant = start_plant(cmd[len(MTJSIM):], out / "plant.stderr")
        self.ctrl = None
        try:
            if watch is not None:  # the plant is up and waiting: its first heartbeat is on the bus
                watch.wait(timeout=400)
            self.ctrl = subprocess.Popen(self.ctrl_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        except BaseException:
            self.plant.kill()
            raise
        finally:
            if watch is not None and watch.poll() is None:
                watch.kill()

    def wait(self, timeout: float = 500) -> None:
        try:
            self.plant.wait(timeout=timeout)
            self.plant_err = (self.out / "plant.stderr").read_text()
            _, self.ctrl_err = self.ctrl.communicate(timeout=60)
        finally:
            for p in (self.plant, self.ctrl):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait()
        self.seconds = time.monotonic() - self.t0
        self.figures = json.loads((self.out / "plant" / "plant.json").read_text())
        print(f"plant: {self.figures['ending']} ({self.seconds:.1f} s)\nC controller: {self.ctrl_err.strip()}")


@VCAN
def test_lockstep_against_mtjsim_plant_is_the_inproc_run_through_a_lost_answer(c_ctrl, tmp_path, vcan0):
    key = new_key_file(tmp_path / "shared.key")
    pair = Pair(c_ctrl, tmp_path, key, ["controller.law=tj", f"timing.duration={DURATION}",
                                       "timing.startup_timeout=400"],
                ["--law", "tj", "--duration", str(DURATION), "--startup-timeout", "400", "--drop-answer", "37"])
    ticks = _inproc(tmp_path / "inproc", "tj")  # meanwhile (the plant takes long to start under emulation)
    pair.wait()
    assert pair.plant.returncode == 0, pair.plant_err
    assert pair.ctrl.returncode == 0, pair.ctrl_err
    assert pair.figures["ending"] == "done" and pair.figures["rows"] == 100
    assert pair.figures["e2e"]["rejected_total"] == 0 and pair.figures["auth"]["rejected_total"] == 0
    assert pair.figures["auth"]["verified"] >= 100  # each tick's command set, authenticated
    # tick 37's answer was lost (the C side's fault injection): the plant sent its set again, byte for byte, and
    # the C controller answered the repeated SYNC with the kept bytes of its answer (§4.5)
    assert pair.figures["retransmitted_tx"] >= 1
    assert re.search(r"answers resent [1-9]", pair.ctrl_err), pair.ctrl_err
    # the plant's run is the in-process run: the same readings and the same commands, tick by tick
    with (tmp_path / "plant" / "plant_ticks.csv").open() as f:
        plant = list(csv.DictReader(f))
    for col in ("q_meas[1]", "q_meas[2]", "qd_meas[1]", "qd_meas[2]", "tau_cmd[1]", "tau_cmd[2]"):
        np.testing.assert_array_equal([float(r[col]) for r in plant], ticks[col], err_msg=col)
    # and the C controller's ticks.csv is mtjsim's controller's, on those readings
    with (tmp_path / "ticks.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == COLUMNS
    c = np.array(rows[1:], dtype=float)
    ref = mtjsim_controller(ticks, "tj")
    assert c.shape == ref.shape == (100, 7)
    np.testing.assert_array_equal(c[:, 0], np.arange(100))
    diff = np.abs(c - ref).max(axis=0)
    print("max |C − mtjsim| per ticks.csv column", dict(zip(COLUMNS, diff.tolist(), strict=True)))
    assert diff[3:].max() == 0 and diff[1:3].max() < 1e-9  # as test_the_c_law_computes_mtjsims_commands
    assert "done" in pair.ctrl_err and "refused: malformed 0 crc 0" in pair.ctrl_err


@VCAN
def test_realtime_against_mtjsim_plant_completes(c_ctrl, tmp_path, vcan0):
    key = new_key_file(tmp_path / "shared.key")
    pair = Pair(c_ctrl, tmp_path, key, ["timing.mode=realtime", f"timing.duration={DURATION}",
                                       "timing.startup_timeout=400"],
                ["--mode", "realtime", "--law", "mtj", "--duration", str(DURATION), "--startup-timeout", "400"])
    pair.wait()
    assert pair.plant.returncode == 0, pair.plant_err
    assert pair.ctrl.returncode == 0, pair.ctrl_err
    assert pair.figures["ending"] == "done" and pair.figures["rows"] == 100
    assert pair.figures["auth"]["verified"] >= 50  # (late answers may be refused: realtime under emulation)
    with (tmp_path / "ticks.csv").open() as f:
        rows = list(csv.reader(f))[1:]
    ticks = [int(r[0]) for r in rows]
    assert len(ticks) >= 50 and ticks == sorted(set(ticks)) and ticks[-1] <= 99  # each answered once, in order


def _ctrl_end_faults(out: Path) -> list[int]:
    """The Fault of the C controller's last heartbeats, from candump's log."""
    faults = []
    for line in (out / "candump.log").read_text().splitlines():
        m = re.match(r"\(\d+\.\d+\) \S+ 701#([0-9A-F]{16})", line)
        if m:
            faults.append(bytes.fromhex(m[1])[2] >> 4)
    return faults[-3:]


def _startup_failure(c_ctrl, out: Path, args: list[str], wrong_key: bool) -> Pair:
    key = new_key_file(out / "shared.key")
    ctrl_key = new_key_file(out / "other.key") if wrong_key else key
    dump = subprocess.Popen(["candump", "-L", "vcan0,701:7FF"], stdout=(out / "candump.log").open("w"))
    try:
        pair = Pair(c_ctrl, out, key, ["timing.startup_timeout=4"], ["--startup-timeout", "4", *args],
                    ctrl_key=ctrl_key, ctrl_after_plant=True)
        pair.wait()
    finally:
        time.sleep(0.3)
        dump.terminate()
        dump.wait()
    assert pair.plant.returncode != 0 and pair.ctrl.returncode != 0
    return pair


@VCAN
def test_a_wrong_key_stops_both_at_start_up_with_a_key_mismatch(c_ctrl, tmp_path, vcan0):
    pair = _startup_failure(c_ctrl, tmp_path, [], wrong_key=True)
    assert "key mismatch" in pair.figures["ending"], pair.figures["ending"]
    assert pair.figures["fault"] == "KEY_MISMATCH"
    assert "startup: key mismatch" in pair.ctrl_err
    assert _ctrl_end_faults(tmp_path) == [9, 9, 9]  # KEY_MISMATCH in its end heartbeats


@VCAN
def test_a_wrong_interface_version_stops_both_at_start_up(c_ctrl, tmp_path, vcan0):
    pair = _startup_failure(c_ctrl, tmp_path, ["--interface-version", "2"], wrong_key=False)
    assert "version" in pair.figures["ending"], pair.figures["ending"]
    assert pair.figures["fault"] == "VERSION_MISMATCH"
    said = r"interface version mismatch: .*interface version 1, this controller speaks version 2"
    assert re.search(said, pair.ctrl_err), pair.ctrl_err
    assert _ctrl_end_faults(tmp_path) == [8, 8, 8]  # VERSION_MISMATCH in its end heartbeats


@VCAN
def test_two_controllers_on_one_bus_stop_each_other_at_start_up(c_ctrl, tmp_path, vcan0):
    """§4.3: a heartbeat on a node's own status ID that verifies under its key, which it never sent, is another node
    of its role: both end at once (FAULT, STARTUP_TIMEOUT), long before their start-up time."""
    key = new_key_file(tmp_path / "shared.key")
    t = time.monotonic()
    procs = [subprocess.Popen([str(c_ctrl), "--channel", "vcan0", "--key", str(key), "--startup-timeout", "60",
                               "--out", str(tmp_path / f"ticks{i}.csv")], stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    errs = [p.communicate(timeout=120)[1] for p in procs]
    print(f"{time.monotonic() - t:.1f} s", *errs, sep="\n")
    assert time.monotonic() - t < 50
    for p, err in zip(procs, errs, strict=True):
        assert p.returncode == 1 and "startup: another controller is on this bus" in err, err
