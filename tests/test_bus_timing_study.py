"""``mtjsim bus-timing``: each law on the modelled wire at several layouts — the report's files agree, the stability
bitrate lies between the measured layouts that bracket it (and the co-simulation agrees), a layout that cannot fit its
tick is reported and not run, and a run that did not complete is counted nowhere."""

from __future__ import annotations

import json
import math

import pytest
from inproc_helpers import EXAMPLE1, assert_tables_consistent, mtjsim

from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.report import mm
from mtjsim.engine.scenario import ScenarioError
from mtjsim.studies.bus_timing import cases as cs
from mtjsim.studies.bus_timing import stability as st
from mtjsim.studies.bus_timing import study as bt
from mtjsim.studies.kit import CaseRunner, StudyProgress

pytestmark = pytest.mark.slow  # about 30 s: 28 short in-process runs of example1, 4 of example2


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bus-timing")
    r = mtjsim("bus-timing", "example1", "--quick", "--out", str(out), timeout=600)
    assert r.returncode == 0, r.stderr
    return out, r.stdout, json.loads((out / "bus-timing.json").read_text())


def _runner():
    return CaseRunner("test", StudyProgress("test", bar=False))


def test_the_report_files_exist_and_agree(quick):
    out, stdout, data = quick
    md = (out / "bus-timing.md").read_text()
    assert_tables_consistent(md)
    for name in ("rho.png", "tracking.png", "latency.png", "bus_load.png"):
        assert (out / name).stat().st_size > 1000, name
    html = (out / "bus-timing.html").read_text()
    assert html.count("data:image/png;base64,") == 4
    assert set(data["laws"]) == {"tj", "mtj", "ct"} and data["quick"] and data["duration_s"] == 3.0
    for law, d in data["laws"].items():
        assert d["stability"]["text"] in md and f"{law}: {d['stability']['text']}" in stdout
        assert [r["layout"] for r in d["rows"]] == [layout.name for layout in cs.LAYOUTS]
        for r in d["rows"]:
            assert r["completed"], r  # every layout of example1 fits its tick and runs
            # the row's figures are its run's summary, and the report's table shows them
            summary = json.loads((out / "runs" / law / bt._folder(next(
                x for x in cs.LAYOUTS if x.name == r["layout"])) / "summary.json").read_text())
            assert r["rms_error_m"] == summary["rms_error_m"]
            assert r["latency_mean_s"] == summary["wire"]["latency_s"]["mean"]
            assert r["late_commands"] == summary["wire"]["late_commands"] == 0
            line = next(x for x in md.splitlines() if x.startswith(f"| {r['layout']} |") and mm(r["rms_error_m"]) in x
                        and f"{r['rho']:.5f}" in x)
            assert r["outcome"] in line
        assert d["plotted"] == [r["layout"] for r in d["rows"]]
    # the claims in the JSON are the matrix the command printed
    for row in data["claims_matrix"]["claims"]:
        assert row["statement"] in stdout and row["statement"] in md


def test_the_stability_bitrate_lies_between_a_measured_stable_and_unstable_layout(quick):
    _, _, data = quick
    tj = data["laws"]["tj"]
    e = tj["stability"]
    assert e["kind"] == "loses" and 125_000 < e["bitrate"] < 250_000
    classical = [r for r in tj["rows"] if not r["fd"]]
    below = max((r for r in classical if r["bitrate"] < e["bitrate"]), key=lambda r: r["bitrate"])
    above = min((r for r in classical if r["bitrate"] > e["bitrate"]), key=lambda r: r["bitrate"])
    assert below["rho"] > 1 > above["rho"]
    # the bisected edge, again from the loop: stable just above it, not just below
    loop = st.Loop.of(load_scenario(EXAMPLE1, [*cs.cases("example1")[1]["tj"], "bus.timing=wire"]))
    assert loop.classical(e["bitrate"] * 1.001)[2] < 1 < loop.classical(e["bitrate"] * 0.999)[2]
    for r in classical:  # the scan's frames timed at a layout's bitrate are the analysis' latency there
        assert loop.classical(r["bitrate"])[1] == pytest.approx(r["tau_model_s"], rel=1e-12)
    # the co-simulation either side agrees: the perturbation run decays above the edge and grows below it
    check = tj["checks"][0]
    assert check["above"]["layout"] == above["layout"] and check["below"]["layout"] == below["layout"]
    assert check["above"]["measured_rate_per_s"] < 0 < check["below"]["measured_rate_per_s"]
    for side in ("above", "below"):
        v = check[side]
        assert v["measured_rate_per_s"] == pytest.approx(v["predicted_rate_per_s"], rel=0.1)
    (claim,) = tj["claims"]
    assert claim["verdict"] == "holds"
    # the edge cases, as stated: MTJ (k ≈ 1) unstable on every layout and on the ideal bus; CT stable wherever the
    # tick fits
    mtj = data["laws"]["mtj"]
    assert mtj["stability"]["kind"] == "unstable_everywhere" and mtj["rho_ideal"] > 1
    assert all(r["rho"] > 1 for r in mtj["rows"]) and f"ρ = {mtj['rho_ideal']:.5g}" in mtj["stability"]["text"]
    ct = data["laws"]["ct"]
    assert ct["stability"]["kind"] == "stable_everywhere" and all(r["rho"] < 1 for r in ct["rows"])
    assert ct["stability"]["bitrate"] == ct["stability"]["fit_limit_bitrate"] < 125_000
    assert not mtj["claims"] and not ct["claims"]


def test_a_layout_that_does_not_fit_its_tick_is_reported_and_not_run(tmp_path):
    """The free flyer's 23 classical frames a tick (and their authentication's) at 125 and 250 kbit/s: more than the
    10 ms tick on the wire."""
    r = bt.study("example2", tmp_path, quick=True, laws=("ct",), duration=0.05, runner=_runner())
    rows = {x["layout"]: x for x in r["laws"]["ct"]["rows"]}
    md = (tmp_path / "bus-timing.md").read_text()
    for name, load in (("CAN 125 kbit/s", "400%"), ("CAN 250 kbit/s", "200%")):
        row = rows[name]
        assert row["outcome"] == f"does not fit (bus load {load})" and not row["fits"] and row["rho"] is None
        assert "bus.spill" in row["refusal"] and "rms_error_m" not in row
        assert not (tmp_path / "runs" / "ct" / bt._folder(next(x for x in cs.LAYOUTS if x.name == name))).exists()
        line = next(x for x in md.splitlines() if x.startswith(f"| {name} | {row['bus_load_bound']:.1%} |"))
        assert row["outcome"] in line and "does not fit" in line
        layout = next(x for x in cs.LAYOUTS if x.name == name)
        with pytest.raises(ScenarioError, match=r"bus\.bitrate"):  # what the plan says of it
            make_plan(load_scenario("example2", ["controller.law=ct", "engine=inproc", "bus.timing=wire",
                                                 *layout.sets]), build=False)
    assert rows["CAN 1 Mbit/s"]["completed"] and rows["CAN 1 Mbit/s"]["bus_load_bound"] < 1
    assert r["laws"]["ct"]["stability"]["fit_limit_bitrate"] > 250_000


def test_a_run_that_did_not_complete_is_counted_nowhere(tmp_path, monkeypatch):
    """The TJ runs at 250 kbit/s (its tracking run and its perturbation check, the stable side of the edge) made to
    diverge from the first tick: their rows say so, no figure of theirs is kept or drawn, the claim over them is not
    measurable."""
    real = bt.run_job

    def diverging(job):
        if "can-250k" in job.out:
            job = bt.Job(job.scenario, (*job.sets, "plant.qd0=[1e6, 1e6]"), job.out, job.oscillating)
        return real(job)

    monkeypatch.setattr(bt, "run_job", diverging)
    r = bt.study(str(EXAMPLE1), tmp_path, quick=True, laws=("tj",), duration=1.0, runner=_runner())
    tj = r["laws"]["tj"]
    row = next(x for x in tj["rows"] if x["layout"] == "CAN 250 kbit/s")
    failed = json.loads((tmp_path / "runs" / "tj" / "can-250k" / "summary.json").read_text())
    assert failed["partial"] and failed["rms_error_m"] is not None  # the partial run has figures …
    assert row["outcome"].startswith("did not complete") and row["completed"] is False
    for key in ("rms_error_m", "rms_error_steady_m", "latency_mean_s", "latency_max_s", "late_commands"):
        assert key not in row  # … none of which the study keeps
    assert "CAN 250 kbit/s" not in tj["plotted"] and "CAN 500 kbit/s" in tj["plotted"]
    text = (tmp_path / "bus-timing.json").read_text()
    assert repr(failed["rms_error_m"]) not in text and "CAN 250 kbit/s" not in json.loads(text)["laws"]["tj"]["plotted"]
    (claim,) = tj["claims"]
    assert claim["verdict"] == "not measurable" and "did not complete" in claim["incomplete"]
    assert tj["checks"][0]["above"]["completed"] is False and tj["checks"][0]["above"]["measured_rate_per_s"] is None
    md = (tmp_path / "bus-timing.md").read_text()
    assert "not measurable" in md and "## Runs that did not complete" in md
    assert set(r["incomplete"]) == {"runs/tj/can-250k", "checks/tj/can-250k-perturbation"}
    assert not math.isnan(tj["stability"]["bitrate"])  # the analysis does not depend on the runs
