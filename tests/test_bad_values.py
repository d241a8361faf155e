"""Every value that cannot run is bad input (exit 2) naming its key and value, before anything is written: a
non-finite number, a tick count that cannot be held, a key whose bound is implied by memory or by the platform
(mtjsim/engine/plan.py's MAX_TICKS and MAX_STEPS_PER_TICK, mtjsim/engine/scenario.py's MAX_WAIT_S) — through the
CLI, the Python API and a sweep's points alike. A finite gain whose products overflow (controller.kp = 1e308
times an error) is not known to be bad before the run: the run says so, failed (exit 1), never a silent zero
torque."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from inproc_helpers import EXAMPLE1, MTJSIM, mtjsim, user_env

import mtjsim as api
from mtjsim.engine.errors import RunFailed
from mtjsim.engine.plan import MAX_TICKS, load_scenario
from mtjsim.engine.scenario import ScenarioError, parse_override

# (the --set texts, the key the error names, words of its reason)
BAD = [
    # the three, and their neighbours
    (["timing.duration=1e9"], "timing.duration", "1e+11 ticks: more than the 1,000,000 a run can hold"),
    (["timing.duration=1e308"], "timing.duration", "inf ticks"),  # 1e308 / 0.01 overflows
    (["timing.duration=inf"], "timing.duration", "must be finite, got inf"),
    (["timing.duration=nan"], "timing.duration", "NaN"),
    (["timing.duration=-1"], "timing.duration", "must be > 0"),
    (["timing.duration=0"], "timing.duration", "must be > 0"),
    (["timing.duration=10000.01"], "timing.duration", "1e+06 ticks: more than"),  # one tick beyond the limit
    (["timing.dt=1e-300"], "timing.dt", "1e+301 ticks"),
    (["timing.dt=5e-324"], "timing.dt", "inf ticks"),  # the smallest float: 10 / 5e-324 overflows
    (["timing.dt=1e-5", "timing.duration=100"], "timing.dt", "1e+07 ticks"),
    (["timing.dt=0"], "timing.dt", "must be > 0"),
    (["timing.dt=-0.01"], "timing.dt", "must be > 0"),
    (["timing.dt=inf"], "timing.dt", "must be finite"),
    (["controller.kp=[inf,1e308]"], "controller.kp", "must be finite, got inf"),
    (["controller.kp=[30,-inf]"], "controller.kp", "must be finite, got -inf"),
    (["controller.kp=nan"], "controller.kp", "NaN"),
    (["controller.kp=1e309"], "controller.kp", "must be finite"),  # TOML reads it as inf
    (["controller.kd=[60,inf]"], "controller.kd", "must be finite"),
    (["controller.kp=-1"], "controller.kp", "must be ≥ 0"),
    # 1e308 products: a finite value whose derived figure overflows
    (["controller.model_error=1e308"], "controller.model_error", "beyond the largest number"),
    (["actuators.tau_max=1e308"], "actuators.tau_max", "beyond the largest number"),
    (["trajectory.omega=1e308"], "trajectory.omega", "is not a finite number at t = 0"),
    # bounds implied by memory (one memory a step) and by the FMU's step count
    (["timing.memory_delay=1e308", "engine=inproc"], "timing.memory_delay", "more than 1,000,000 of the law's steps"),
    (["timing.memory_delay=inf"], "timing.memory_delay", "must be finite"),
    (["engine=inproc", "timing.control=continuous", "timing.substep=1e-300"], "timing.substep",
     "more than 1,000,000 of the law's steps a tick"),
    (["plant.h=1e-300"], "plant.h", "more than 1,000,000 of the FMU's RK4 steps"),
    # waits the platform cannot give, fractions of a tick, a port
    (["timing.cmd_timeout=1e308"], "timing.cmd_timeout", "must be ≤ 9.22337e+09"),
    (["timing.startup_timeout=inf"], "timing.startup_timeout", "must be finite"),
    (["timing.rt_wait=1e308"], "timing.rt_wait", "must be ≤ 1"),
    (["timing.rt_phase=inf"], "timing.rt_phase", "must be finite"),
    (["bus.port=70000"], "bus.port", "must be ≤ 65535"),
    (["bus.tau_range=inf"], "bus.tau_range", "must be finite"),
    (["bus.foreign_log_max=-1"], "bus.foreign_log_max", "must be ≥ 0"),
    (["plant.q0=[inf,0]"], "plant.q0", "must be finite"),
    (["noise.q_std=inf"], "noise.q_std", "must be finite"),
    (["faults.pause_s=inf"], "faults.pause_s", "must be finite"),
]
IDS = [" ".join(sets) for sets, _, _ in BAD]
# through the installed CLI (a process each, most of it imports): the three and their neighbours, one of
# each other kind; the API takes every case of BAD
CLI = [case for case, name in zip(BAD, IDS, strict=True) if name in {
    "timing.duration=1e9", "timing.duration=inf", "timing.duration=-1", "timing.duration=0", "timing.dt=1e-300",
    "timing.dt=5e-324", "timing.dt=0", "controller.kp=[inf,1e308]", "controller.kp=[30,-inf]", "controller.kp=nan",
    "controller.model_error=1e308", "plant.h=1e-300", "timing.cmd_timeout=1e308", "trajectory.omega=1e308"}]


@pytest.fixture(scope="module")
def cli(tmp_path_factory) -> dict[str, tuple[subprocess.CompletedProcess, Path]]:
    """`mtjsim run` (the installed CLI) of every case of CLI, a few at a time (each one is mostly its imports)."""
    root = tmp_path_factory.mktemp("cli")
    todo = list(enumerate(CLI))
    done: dict[str, tuple[subprocess.CompletedProcess, Path]] = {}
    while todo:
        batch, todo = todo[: (os.cpu_count() or 1) + 2], todo[(os.cpu_count() or 1) + 2:]
        running = []
        for i, (sets, _, _) in batch:
            out = root / f"out{i}"
            args = [*MTJSIM, "run", str(EXAMPLE1), "--out", str(out), "--no-plots",
                    *[a for s in sets for a in ("--set", s)]]
            proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=user_env())
            running.append((" ".join(sets), args, out, proc))
        for name, args, out, proc in running:
            stdout, stderr = proc.communicate(timeout=300)
            done[name] = (subprocess.CompletedProcess(args, proc.returncode, stdout, stderr), out)
    return done


@pytest.mark.parametrize(("sets", "key", "words"), CLI, ids=[" ".join(sets) for sets, _, _ in CLI])
def test_the_cli_exits_2_naming_the_key_and_writes_nothing(cli, sets, key, words):
    r, out = cli[" ".join(sets)]
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert err.startswith("mtjsim: error: ") and "\n" not in err, err  # the error, and nothing else
    assert f"{key}: " in err and words in err, err
    assert any(f"--set {text}:" in err for text in sets), err  # where the value came from, as given
    assert r.stdout == "" and not out.exists()


@pytest.mark.parametrize(("sets", "key", "words"), BAD, ids=IDS)
def test_the_api_raises_scenario_error_naming_the_key_and_writes_nothing(tmp_path, sets, key, words):
    values = dict(parse_override(text) for text in sets)
    out = tmp_path / "out"
    with pytest.raises(ScenarioError) as exc:
        api.run("example1", set=values, out=out)
    assert exc.value.key == key and words in exc.value.reason, str(exc.value)
    assert not out.exists()


def test_a_sweep_point_with_a_bad_value_exits_2_naming_the_key_before_anything_runs(tmp_path):
    cases = [('"timing.dt" = [0.01, 1e-300]', "timing.dt", "ticks: more than the 1,000,000"),
             ('"controller.kp" = [30, inf]', "controller.kp", "must be finite, got inf")]
    for axis, key, words in cases:
        spec = tmp_path / "bad.toml"
        spec.write_text(f'scenario = "example1"\n[[block]]\nname = "blk"\n[block.grid]\n{axis}\n')
        out = tmp_path / "out"
        r = mtjsim("sweep", str(spec), "--out", str(out), timeout=120)
        assert r.returncode == 2, r.stderr
        assert f"{key}: " in r.stderr and words in r.stderr and "block 'blk'" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and not out.exists()


def test_the_limits_themselves_are_accepted():
    s = load_scenario(EXAMPLE1, ["timing.duration=10000"])  # 10^6 ticks at the paper's 10 ms: the most
    assert s.ticks == MAX_TICKS
    s = load_scenario(EXAMPLE1, ["actuators.tau_max=inf", "timing.cmd_timeout=1e9", "timing.rt_wait=1",
                                 "bus.port=65535", "controller.kp=1e300"])
    assert s.actuators.tau_max == [float("inf")] * 2  # inf is tau_max's "no limit"


@pytest.mark.parametrize("engine", ["inproc", "virtual"])
def test_a_gain_whose_products_overflow_fails_the_run_naming_the_gains(tmp_path, engine):
    """controller.kp = 1e308 is a finite number, but kp · e is not: every command from tick 11 on is non-finite,
    none is sent, the plant holds, then applies zero torque. That run failed (exit 1): its figures are the
    watchdog's, not the law's."""
    sets = {"controller.kp": 1e308, "timing.duration": 1.0}
    sets.update({"engine": "inproc"} if engine == "inproc" else {"bus.interface": "virtual"})
    with pytest.raises(RunFailed) as exc:
        api.run("example1", set=sets, out=tmp_path / "out", plots=False)
    text = str(exc.value)
    assert "the law's commands were not finite from tick" in text and "watchdog's zero torque" in text, text
    assert "controller.kp = [1e+308, 1e+308]" in text
    summary = exc.value.result.summary  # type: ignore[attr-defined]
    first = summary["nonfinite_first_tick"]
    assert summary["partial"] and 0 < first < 50 and summary["nonfinite_since_tick"] == first
    assert summary["nonfinite_commands"] == summary["ticks"] - first  # every command from there on
    assert summary["degraded"] and any("non-finite command" in r for r in summary["degraded_reasons"])
    assert summary["peak_tau"] and summary["ticks"] == 100
