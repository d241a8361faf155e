"""A continuous run checks its substep (mtjsim/engine/convergence.py): the same plan once more at half the
substep; not converged → a warning naming both figures, a degraded run, exit 1 with --strict.

Example 1's MTJ at e_max = ė_max = 1 under the continuous reading (memory F(t − 10 ms)) is the case: at the
default substep (plant.h = 1 ms) its stepped loop grows an oscillation, so that over 20 s its energy is 639 J
against 156 J at 0.25 ms and 0.125 ms. 5 s is about the shortest run that shows it in the energy (measured:
46.9 J at 1 ms against 38.3 J at 0.5 ms, 22 %; over 4 s 5.7 %, over 3 s 0.45 % and only the peak torque
moves), and at 0.125 ms the same 5 s agree with 62.5 µs to 0.003 % (energy) and 0.004 % (peak).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import mtjsim
from mtjsim.cli import main
from mtjsim.engine import convergence as cv
from mtjsim.engine.scenario import parse_override
from mtjsim.studies.paper_example1 import readings as rd

DURATION = 5.0
SETS = (*rd.CONTINUOUS, "controller.e_max=1", "controller.edot_max=1", f"timing.duration={DURATION}")
FINE = "timing.substep=1.25e-4"


def _set(*extra: str) -> dict:
    """SETS (and `extra`) as the API's set= dict."""
    return dict(parse_override(text) for text in (*SETS, *extra))


def _cli(tmp_path, name: str, *extra: str) -> list[str]:
    args = ["run", "example1", "--out", str(tmp_path / name), "--no-plots"]
    for text in (*SETS, *extra):
        args += ["--set", text]
    return args


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """The run at the default substep (plant.h = 1 ms), through the Python API, and one with the check off."""
    base = tmp_path_factory.mktemp("coarse")
    checked = mtjsim.run("example1", set=_set(), out=base / "checked", plots=False)
    unchecked = mtjsim.run("example1", set=_set("timing.substep_check=false"), out=base / "unchecked", plots=False)
    return checked, unchecked


def test_the_default_substep_is_not_converged_and_the_summary_says_so(coarse):
    r, _ = coarse
    block = r.summary["convergence"]
    assert block["checked"] and block["converged"] is False
    assert block["substep"] == pytest.approx(1e-3) and block["halved_substep"] == pytest.approx(5e-4)
    assert block["folder"] == "convergence/h0.5ms"
    assert set(block["at_substep"]) == set(block["at_halved_substep"]) == set(block["change"]) \
        == set(block["tolerance"]) == {"energy_J", "rms_error_m", "rms_error_steady_m", "peak"}
    assert block["tolerance"]["energy_J"] == {"rel": cv.TOL_REL, "abs": 0.0}
    assert block["tolerance"]["rms_error_steady_m"] == {"rel": cv.TOL_ERR_REL, "abs": cv.TOL_ERR_ABS}
    # the figures are the two runs': this one's summary, and the halved run's own, written in its folder
    fine = json.loads((r.out / block["folder"] / "summary.json").read_text())
    assert block["at_substep"]["energy_J"] == r.summary["energy_J"]
    assert block["at_halved_substep"]["energy_J"] == fine["energy_J"]
    assert block["at_halved_substep"]["peak"] == max(fine["peak_tau"])
    assert fine["overrides"][-2:] == ["timing.substep=0.0005", "timing.substep_check=false"]
    assert "convergence" not in fine  # the halved run checks nothing of its own
    energy = block["change"]["energy_J"]
    assert energy == pytest.approx(abs(fine["energy_J"] - r.summary["energy_J"]) / fine["energy_J"])
    assert energy > 10 * cv.TOL_REL  # the energy gap, not only the peak (measured: 22 %)
    assert "energy_J" in block["moved"]
    assert r.ok and r.summary["degraded"]
    reason = next(x for x in r.summary["degraded_reasons"] if "not converged" in x)
    assert f"energy {r.summary['energy_J']:.4g} J at h = 1 ms, {fine['energy_J']:.4g} J at h/2 = 0.5 ms" in reason


def test_the_check_leaves_the_runs_own_outputs_as_they_are_and_off_runs_nothing(coarse):
    checked, unchecked = coarse
    assert "convergence" not in unchecked.summary and not unchecked.summary["degraded"]
    assert not (unchecked.out / "convergence").exists()
    assert (checked.out / "ticks.csv").read_bytes() == (unchecked.out / "ticks.csv").read_bytes()
    assert checked.summary["energy_J"] == unchecked.summary["energy_J"]
    assert sorted(p.name for p in checked.out.iterdir() if p.name != "convergence") == \
        sorted(p.name for p in unchecked.out.iterdir())


def test_the_warning_names_both_figures_and_strict_exits_1(tmp_path, capsys):
    assert main(_cli(tmp_path, "warned")) == 0
    err = capsys.readouterr().err
    block = json.loads((tmp_path / "warned" / "summary.json").read_text())["convergence"]
    a, b = block["at_substep"], block["at_halved_substep"]
    warning = next(line for line in err.splitlines() if "not converged in its substep" in line)
    assert warning.startswith("mtjsim: warning:")
    for figures, h in ((a, "h = 1 ms"), (b, "h/2 = 0.5 ms")):
        assert f"{figures['energy_J']:.4g} J at {h}" in warning
        assert f"{figures['rms_error_m']:.4e} m at {h}" in warning
        assert f"{figures['rms_error_steady_m']:.4e} m at {h}" in warning
    assert main([*_cli(tmp_path, "strict"), "--strict"]) == 1
    assert "degraded run (--strict): not converged in its substep" in capsys.readouterr().err
    assert main(_cli(tmp_path, "strict_key", "timing.strict=true")) == 1
    assert "degraded run (--strict): not converged in its substep" in capsys.readouterr().err
    assert main(_cli(tmp_path, "off", "timing.substep_check=false")) == 0
    assert "not converged" not in capsys.readouterr().err
    assert not (tmp_path / "off" / "convergence").exists()


def test_at_0125_ms_it_has_converged_and_strict_passes(tmp_path, capsys):
    assert main([*_cli(tmp_path, "fine", FINE), "--strict"]) == 0
    out, err = capsys.readouterr()
    assert "not converged" not in err and "degraded" not in err
    summary = json.loads((tmp_path / "fine" / "summary.json").read_text())
    block = summary["convergence"]
    assert block["checked"] and block["converged"] is True and block["moved"] == []
    assert block["substep"] == pytest.approx(1.25e-4) and block["folder"] == "convergence/h0.0625ms"
    assert not summary["degraded"]
    assert all(c is not None and c < 1e-3 for c in block["change"].values())  # measured: ≤ 4e-5
    assert "converged in its substep: 0.125 ms against 0.0625 ms" in out


def test_a_sampled_run_checks_nothing(tmp_path):
    r = mtjsim.run("example1", set={"engine": "inproc", "timing.duration": 0.5}, out=tmp_path / "s", plots=False)
    assert "convergence" not in r.summary and not (r.out / "convergence").exists()


def test_a_ladder_makes_no_second_run_on_its_rungs(tmp_path):
    s = rd.ladder(rd.Ladder(str(tmp_path / "ladder"), tuple(x for x in SETS if "duration" not in x), 0.5,
                            steps=(1e-3, 5e-4)))
    assert [r["substep"] for r in s["ladder"]] == [1e-3, 5e-4]  # (not converged in 0.5 s: both rungs run)
    assert "convergence" not in s
    assert not list(tmp_path.rglob("convergence"))
    for h in (1e-3, 5e-4):
        rung = json.loads((tmp_path / "ladder" / cv.step_label(h) / "summary.json").read_text())
        assert "timing.substep_check=false" in rung["overrides"] and "convergence" not in rung


@pytest.mark.parametrize("value", ["maybe", "1", '"true"'])
def test_a_bad_value_of_the_key_exits_2_naming_it(tmp_path, capsys, value):
    assert main(_cli(tmp_path, "bad", f"timing.substep_check={value}")) == 2
    err = capsys.readouterr().err
    assert f"--set timing.substep_check={value}" in err and "timing.substep_check" in err
    assert "expected true or false" in err
    assert not (tmp_path / "bad").exists()


def test_a_bad_value_in_a_file_names_the_file(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('engine = "inproc"\n[timing]\ncontrol = "continuous"\nsubstep_check = "yes"\n')
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{path}: timing.substep_check: expected true or false, got 'yes'" in err


def compare(a: dict, b: dict, tol: dict) -> tuple[bool, dict]:
    each = cv.agreement(a, b, tol)
    return all(ok for ok, _ in each.values()), {k: c for k, (_, c) in each.items()}


def test_agreement_uses_the_finer_figure_and_the_absolute_floor():
    tol = {"energy_J": (0.01, 0.0), "rms_error_m": (0.02, 1e-4), "peak": (0.01, 0.0)}
    a = {"energy_J": 101.0, "rms_error_m": 0.001, "peak_tau": [3.0, 9.0]}
    b = {"energy_J": 100.0, "rms_error_m": 0.00105, "peak_tau": [9.05, 1.0]}
    ok, change = compare(a, b, tol)
    assert ok and change["energy_J"] == pytest.approx(0.01) and change["peak"] == pytest.approx(0.05 / 9.05)
    assert change["rms_error_m"] == pytest.approx(0.05 / 1.05)  # 4.8 %, within the 0.1 mm floor
    ok, _ = compare({**a, "energy_J": 101.5}, b, tol)
    assert not ok
    ok, change = compare({**a, "rms_error_m": None}, {**b, "rms_error_m": None}, tol)
    assert ok and change["rms_error_m"] is None  # neither measured it: skipped
    ok, _ = compare({**a, "rms_error_m": None}, b, tol)
    assert not ok  # only one did


def test_the_halved_scenario_takes_plant_h_when_there_is_no_substep():
    s = mtjsim.load("example1", _set())
    assert s.timing.substep == 0 and s.timing.substep_check
    half = cv.halved_scenario(s)
    assert half.timing.substep == pytest.approx(s.plant.h / 2) and not half.timing.substep_check
    assert s.timing.substep == 0 and s.timing.substep_check  # the run's own scenario untouched
    assert np.isclose(cv.halved_scenario(mtjsim.load("example1", _set(FINE))).timing.substep, 6.25e-5)
