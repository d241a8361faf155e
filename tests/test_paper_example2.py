"""`mtjsim paper example2`: the claims are computed from the runs' figures (checked on made-up figures
whose verdicts are known), and a short reproduction writes its report, figures and JSON."""

from __future__ import annotations

import json

from inproc_helpers import assert_tables_consistent, mtjsim

from mtjsim.studies.paper_example2 import claims


def figures(rms: float, accel: float = 2.0, later: float = 1.0, before: float = 1.0, after: float = 5.0,
            final: float = 0.1, thrust: float = 1.0, sat: int = 0, torque_first: float | None = 58.5,
            k: tuple[float, float] = (0.1, 0.9)) -> dict:
    return {"ee1_rms_m": rms, "ee1_max_accelerating_m": accel, "ee1_max_before_switch_m": later,
            "ee1_max_just_before_switch_m": before, "ee1_peak_after_switch_m": after, "ee1_final_m": final,
            "thrusters": {"peak_cmd": [thrust, 0.1, 0.1], "ticks": [sat, 0, 0], "first_t": [None] * 3},
            "torques": {"peak_cmd": [1, 1, 1], "ticks": [1, 0, 0], "first_t": [torque_first, None, None]},
            "k_base_first_10s": k[0], "k_base_last_10s": k[1], "t_switch": 58.0}


def by_id(m: dict, failures: dict | None = None) -> dict:
    return {c.id: c for c in claims(m, failures)}


def test_claims_hold_on_figures_that_say_what_the_paper_says():
    c = by_id({"tj": figures(50e-3), "mb": figures(2e-3, thrust=1.2), "mtj": figures(1e-3, thrust=3.0, sat=40)})
    assert all(x.holds for x in c.values()), {k: (x.measured, x.verdict) for k, x in c.items()}
    assert c["fig6_ratio"].measured == 50.0


def test_claims_fail_where_the_figures_differ():
    c = by_id({"tj": figures(5e-3, accel=0.5, sat=3), "mb": figures(2e-3, thrust=4.0, final=2.0),
               "mtj": figures(1e-3, k=(0.9, 0.9), torque_first=3.0)})
    assert c["fig6_ratio"].holds is False and c["fig6_ratio"].measured == 5.0
    assert c["fig6_tj_start"].holds is False
    assert c["errors_vanish"].holds is False  # MB's error is still there at the end
    assert c["fig7_peaks"].holds is False  # MB needs 4x TJ's thrust
    assert c["fig7_mtj_saturates"].holds is False  # MTJ never saturated
    assert c["fig7_tj_mb_within"].holds is False  # TJ did
    assert c["fig7_torque"].holds is False  # MTJ's base torque saturated long before the switch
    assert c["mtj_k"].holds is False
    assert c["switch_transient"].holds is True


def test_a_run_that_did_not_complete_measures_nothing():
    c = by_id({"tj": figures(5e-3), "mb": figures(2e-3)}, {"mtj": "did not complete (diverged, at t = 3.00 s)"})
    assert c["fig6_ratio"].holds is None and c["fig7_mtj_saturates"].holds is None
    # the claims about every law do not hold for the two that completed: they are not measurable
    for cid in ("switch_transient", "errors_vanish", "fig7_torque"):
        assert c[cid].verdict == "not measurable" and "MTJ: did not complete (diverged" in c[cid].incomplete, cid
    # what needs only TJ and MB stands
    assert c["fig7_peaks"].holds is True and c["fig7_tj_mb_within"].holds is True


def test_short_reproduction_writes_its_report(tmp_path):
    out = tmp_path / "paper"
    r = mtjsim("paper", "example2", "--duration", "3", "--quick", "--interface", "inproc", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "| paper | measure (criterion) |" in r.stdout
    data = json.loads((out / "example2.json").read_text())
    block = data["readings"]["10ms"]
    assert set(block["metrics"]) == {"tj", "mb", "mtj"} and len(block["claims"]) == 9
    assert 57 < data["t_switch"] < 59
    for law in ("tj", "mb", "mtj"):
        assert data["linear"][law]["10ms"]["spectral_radius"] > 1  # every Table III loop is unstable at 10 ms
    assert data["linear"]["mb"]["10ms"]["dt_kd_lambda_max"] == 3.0
    along = data["along"]["10ms"]
    assert [row["t"] for row in along["tj"]] == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]  # every 0.5 s of the 3 s run
    assert abs(along["tj"][0]["spectral_radius"] / data["linear"]["tj"]["10ms"]["spectral_radius"] - 1) < 1e-9
    for name in ("example2.md", "example2.html", "fig6_10ms.png", "fig7_10ms.png", "mtj_k.png", "along.png"):
        assert (out / name).stat().st_size > 0
    md = (out / "example2.md").read_text()
    assert_tables_consistent(md)
    assert "## Linear analysis along the manoeuvre" in md
    assert "## Linear analysis at the manoeuvre's start" in md and "Why the claims that do not hold" in md
