"""mtjsim paper example1: every file, every case and key, and claims computed from the runs."""

from __future__ import annotations

import copy
import json

import pytest
from inproc_helpers import assert_tables_consistent

from mtjsim.studies.paper_example1 import PAPER_ENERGY_J, Options, claims, high_frequency_rms, reproduce

LAWS = {"fig2": ("tj", "mtj"), "fig3": ("tj", "mtj"), "fig4": ("tj", "mtj", "mb1", "mb2")}


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    return out, reproduce(out, Options(duration=1.0, interface="udp_multicast", identify=False, design=False,
                                       finest_step=5e-4))


def test_every_file_case_and_key(reproduction):
    out, _ = reproduction
    data = json.loads((out / "example1.json").read_text())
    for fig, laws in LAWS.items():
        assert set(data[fig]) == set(laws)
        for law in laws:
            for key in ("rms_error_m", "max_error_m", "final_error_m", "rms_error_steady_m", "energy_J", "peak_tau",
                        "frames_logged", "e2e_rejected", "bus_load"):
                assert key in data[fig][law], (fig, law, key)
            assert data[fig][law]["interface"].startswith("udp_multicast")  # the real co-simulation path
    assert {c["id"] for c in data["claims"]} >= {"fig2", "fig3", "fig4", "fig4_mb2", "energy_tj", "energy_mtj",
                                                  "energy_mb1", "energy_mb2"}
    assert "evidence" in data and "noise_study" in data
    for name in ("example1.md", "example1.html", "fig2_errors.png", "fig3_errors.png", "fig4_errors.png",
                 "fig4_torques.png", "mtj_k.png"):
        assert (out / name).stat().st_size > 1000, name
    md = (out / "example1.md").read_text()
    assert_tables_consistent(md)
    assert "![fig4 errors](fig4_errors.png)" in md
    assert "| paper | measure (criterion) | sampled 10 ms controller | continuous" in md  # a column per reading
    html = (out / "example1.html").read_text()
    assert "data:image/png;base64," in html and "<table" in html  # self-contained


def fake_results(tj_steady: float, mtj_steady: float) -> dict:
    """Made-up runs whose errors are the same over both windows (t ≥ 5 s, the claims'; t ≥ 2 s)."""
    summary = {"rms_error_steady_m": 0.01, "rms_error_tracking_m": 0.01, "energy_J": 150.0, "sim_s": 20.0}
    r = {fig: {law: dict(summary) for law in laws} for fig, laws in LAWS.items()}
    for fig in LAWS:
        for key in ("rms_error_steady_m", "rms_error_tracking_m"):
            r[fig]["tj"][key] = tj_steady
            r[fig]["mtj"][key] = mtj_steady
    return r


def test_claims_are_computed_from_the_runs():
    five = {c.id: c for c in claims(fake_results(0.05, 0.01))}
    assert five["fig4"].verdict == "holds" and five["fig4"].measured == pytest.approx(5.0)
    assert five["fig3"].holds and five["fig2"].verdict == "does not hold"
    same = {c.id: c for c in claims(fake_results(0.011, 0.01))}
    assert same["fig2"].holds and same["fig4"].holds is False
    r = fake_results(0.05, 0.01)
    r["fig4"]["mb2"].update(rms_error_steady_m=0.005, rms_error_tracking_m=0.005)  # MB 2 beats MTJ: the claim flips
    assert {c.id: c for c in claims(r)}["fig4_mb2"].holds is False
    r2 = copy.deepcopy(r)
    r2["fig4"]["mtj"]["energy_J"] = PAPER_ENERGY_J["mtj"]
    assert {c.id: c for c in claims(r2)}["energy_mtj"].holds
    r2["fig4"]["mtj"]["energy_J"] = 2 * PAPER_ENERGY_J["mtj"]
    assert {c.id: c for c in claims(r2)}["energy_mtj"].holds is False


def test_a_verdict_the_rms_window_decides_carries_both_figures():
    r = fake_results(0.05, 0.01)
    r["fig4"]["mb2"].update(rms_error_tracking_m=0.0139, rms_error_steady_m=0.0088)  # as in the identified reading
    c = {c.id: c for c in claims(r)}["fig4_mb2"]
    assert c.verdict == "holds" and c.measured == pytest.approx(1.39) and c.rests_on == "RMS over t ≥ 5 s"
    (alt,) = c.sensitive
    assert alt.choice == "RMS over t ≥ 2 s" and alt.measured == pytest.approx(0.88) and alt.verdict == "does not hold"
    assert not {c.id: c for c in claims(fake_results(0.05, 0.01))}["fig4"].sensitive  # both windows agree


def test_a_figure_that_had_not_converged_makes_its_claims_not_measurable():
    from mtjsim.studies.paper_example1.claims import matrix

    r = fake_results(0.05, 0.01)
    for fig, laws in LAWS.items():
        for law in laws:
            r[fig][law].update(peak_tau=[10.0, 10.0], converged=True, substep=1.25e-4, moved=[], ladder=[])
    rungs = [{"substep": h, "completed": True} for h in (1.25e-4, 6.25e-5, 3.125e-5)]
    r["fig4"]["mtj"].update(converged=False, substep=3.125e-5, moved=["peak"], change={"peak": 0.475}, ladder=rungs)
    m = matrix({"continuous": r}, {})
    peaks = m.cell("fig4_peaks", "continuous")
    assert peaks.verdict == "not measurable" and peaks.measured == 1.0  # kept for the record, never "holds"
    assert peaks.reason == "not converged: MTJ of fig4: largest peak torque moved 47.5 % from 0.0625 to 0.03125 ms"
    assert m.cell("fig4", "continuous").verdict == "holds"  # its figure (the tracking RMS) had converged
    r["fig4"]["mtj"]["moved"] = ["rms_error_tracking_m", "peak"]
    m = matrix({"continuous": r}, {})
    assert m.cell("fig4", "continuous").verdict == "not measurable"
    assert m.cell("energy_mtj", "continuous").verdict == "holds"  # 150 J against 156 J: its energy had converged


def test_high_frequency_rms_separates_noise_from_motion():
    import numpy as np

    t = np.arange(2000) * 0.01
    slow = np.sin(2 * np.pi * 0.5 * t)
    fast = 0.1 * np.sin(2 * np.pi * 20 * t)
    rms = high_frequency_rms(np.column_stack([slow, slow + fast]), 0.01, 10.0)
    assert rms[0] < 1e-6 and rms[1] == pytest.approx(0.1 / np.sqrt(2), rel=1e-3)


def test_a_case_that_did_not_complete_is_said_and_used_nowhere():
    r = fake_results(0.05, 0.01)
    r["fig4"]["tj"].update(partial=True, failure="controller node killed by SIGKILL", sim_s=2.47, energy_J=12.0)
    by_id = {c.id: c for c in claims(r)}
    for cid in ("fig4", "energy_tj", "fig4_peaks"):  # fig4_peaks: "all four algorithms", one of them failed
        c = by_id[cid]
        assert c.measured is None and c.holds is None and c.verdict == "not measurable"
        assert "did not complete (controller node killed by SIGKILL, at t = 2.47 s)" in c.incomplete
    assert by_id["fig3"].holds and by_id["fig4_mb2"].measured is not None  # the others stand
    from mtjsim.studies.kit import ClaimsMatrix, matrix_lines

    m = ClaimsMatrix()
    m.add("sampled", by_id.values(), "sampled 10 ms controller")
    row = next(line for line in matrix_lines(m) if "five times" in line)
    assert "did not complete" in row and "not measurable" in row


def test_reproduction_with_a_case_forced_to_fail(tmp_path, monkeypatch):
    from mtjsim.studies.paper_example1 import cases as paper_cases

    cases = {fig: dict(laws) for fig, laws in paper_cases.CASES.items()}
    cases["fig4"]["tj"] = (*cases["fig4"]["tj"], "controller.kp=[1e12, 1e12]", "bus.ideal=true")  # diverges
    monkeypatch.setattr(paper_cases, "CASES", cases)
    r = reproduce(tmp_path, Options(duration=1.0, interface="inproc", evidence=False, noise=False, readings=False,
                                    identify=False, design=False))
    assert any(line.startswith("fig4 TJ: did not complete") for line in r["incomplete"])
    by_id = {c["id"]: c for c in r["claims"]}
    assert by_id["fig4"]["measured"] is None and by_id["energy_tj"]["measured"] is None
    assert by_id["fig4"]["verdict"] == "not measurable" and by_id["fig4_peaks"]["holds"] is None
    assert "tj" not in r["energy_rate_J_per_s"] and "tj" not in r["implied_duration_s"]
    md = (tmp_path / "example1.md").read_text()
    assert "did not complete" in md
