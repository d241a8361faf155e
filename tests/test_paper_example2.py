"""`mtjsim paper example2`: the claims are computed from the runs' figures (checked on made-up figures
whose verdicts are known), and a short reproduction writes its report, figures and JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from inproc_helpers import assert_tables_consistent, mtjsim

from mtjsim.studies.paper_example2 import claims

LIMITS = np.array([2, 2, 2, 0.6, 0.6, 0.6] + [10] * 8)
NEED = [0.1, 0.1, 0.1, 0.3, 0.2, 0.1] + [1.0] * 8  # what the plan needs after the switch: τ₄ a good part of 0.6


def figures(rms: float, accel: float = 2.0, later: float = 1.0, before: float = 1.0, after: float = 5.0,
            final: float = 0.1, thrust: float = 1.0, sat: float = 0.0, torque_first: float | None = 58.5,
            k: tuple[float, float] = (0.1, 0.9), applied: float | None = None) -> dict:
    return {"ee1_rms_m": rms, "ee1_max_accelerating_m": accel, "ee1_max_before_switch_m": later,
            "ee1_max_just_before_switch_m": before, "ee1_peak_after_switch_m": after,
            "ee1_peak_switch_window_m": after, "ee1_peak_switch_window_t": 60.0, "switch_window_s": [58.0, 63.0],
            "ee1_final_m": final,
            "thrusters": {"peak_cmd": [thrust, 0.1, 0.1], "peak_applied": [min(thrust, 2.0) if applied is None
                                                                             else applied, 0.1, 0.1],
                          "ticks": [round(sat * 8000), 0, 0], "fraction": sat, "fraction_per_axis": [sat, 0, 0],
                          "first_t": [None] * 3},
            "torques": {"peak_cmd": [1, 1, 1], "ticks": [1, 0, 0], "first_t": [torque_first, None, None]},
            "k_base_first_10s": k[0], "k_base_last_10s": k[1], "t_switch": 58.0, "duration": 80.0}


def by_id(m: dict, failures: dict | None = None, need: list | None = NEED) -> dict:
    return {c.id: c for c in claims(m, failures, limits=LIMITS, need=need)}


def test_claims_hold_on_figures_that_say_what_the_paper_says():
    c = by_id({"tj": figures(50e-3), "mb": figures(2e-3, thrust=1.2), "mtj": figures(1e-3, thrust=3.0, sat=0.2)})
    assert all(x.holds for x in c.values()), {k: (x.measured, x.verdict) for k, x in c.items()}
    assert c["fig6_ratio"].measured == 50.0


def test_claims_fail_where_the_figures_differ():
    c = by_id({"tj": figures(5e-3, accel=0.5, sat=0.01, thrust=0.5), "mb": figures(2e-3, thrust=1.9, final=2.0),
               "mtj": figures(1e-3, k=(0.9, 0.9), torque_first=3.0)})
    assert c["fig6_ratio"].holds is False and c["fig6_ratio"].measured == 5.0
    assert c["fig6_tj_start"].holds is False
    assert c["errors_vanish"].holds is False  # MB's error is still there at the end
    assert c["fig7_peaks"].holds is False  # MB needs nearly 4x TJ's thrust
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


def test_a_comparison_of_figures_pinned_at_one_limit_is_not_measurable():
    # commands at the frames' encoding ceiling (4 N, twice the limit): the applied thrust is the limit for both
    c = by_id({"tj": figures(50e-3, thrust=4.0), "mb": figures(2e-3, thrust=4.0), "mtj": figures(1e-3, sat=0.2)})
    peaks = c["fig7_peaks"]
    assert peaks.verdict == "not measurable" and "±2 N limit" in peaks.reason and peaks.measured == 1.0
    assert peaks.as_dict()["peaks_commanded"] == {"tj": 4.0, "mb": 4.0, "mtj": 1.0}
    # a saturation every law shares does not tell MTJ from the others
    c = by_id({"tj": figures(50e-3, sat=0.25), "mb": figures(2e-3, sat=0.28), "mtj": figures(1e-3, sat=0.25)})
    sat = c["fig7_mtj_saturates"]
    assert sat.verdict == "not measurable" and "every law" in sat.reason and "MB 28.0 %" in sat.reason
    assert c["fig7_tj_mb_within"].holds is False  # that one is measured: TJ and MB do saturate
    # where only MTJ saturates, the claim is measured
    c = by_id({"tj": figures(50e-3), "mb": figures(2e-3), "mtj": figures(1e-3, sat=0.25)})
    assert c["fig7_mtj_saturates"].holds is True and c["fig7_mtj_saturates"].measured["mtj"] == 0.25


def test_one_law_at_the_thrust_limit_makes_the_ratio_a_bound():
    # TJ asked for 4 N and got 2 N, MB 1 N: MB/TJ = 0.5 is an upper bound, not a figure in [0.5, 2]
    c = by_id({"tj": figures(50e-3, thrust=4.0), "mb": figures(2e-3, thrust=1.0), "mtj": figures(1e-3, sat=0.2)})
    assert c["fig7_peaks"].verdict == "not measurable" and "only a bound (≤ 0.5)" in c["fig7_peaks"].reason
    # a bound that already decides: MB/TJ ≤ 0.25 < 0.5 does not hold whatever TJ asked for
    c = by_id({"tj": figures(50e-3, thrust=4.0), "mb": figures(2e-3, thrust=0.5), "mtj": figures(1e-3, sat=0.2)})
    assert c["fig7_peaks"].verdict == "does not hold"


def test_a_claim_whose_figure_had_not_converged_is_not_measurable():
    m = {law: figures(1e-3) for law in ("tj", "mb", "mtj")}

    def unconverged(cid: str, figure: str) -> dict[str, str]:  # MTJ's e₁ RMS moved, its thrust did not
        return {"mtj": "MTJ: ee1_rms_m moved 12 % from 0.25 to 0.125 ms"} if figure == "ee1_rms_m" else {}

    c = {x.id: x for x in claims(m, limits=LIMITS, need=NEED, unconverged=unconverged)}
    assert c["fig6_ratio"].verdict == "not measurable" and "moved 12 %" in c["fig6_ratio"].reason
    assert c["fig7_peaks"].verdict == "holds"  # TJ and MB: converged


def test_the_base_torque_claim_is_not_measurable_where_the_geometry_needs_nothing_of_that_wheel():
    m = {law: figures(1e-3) for law in ("tj", "mb", "mtj")}
    assert by_id(m)["fig7_torque"].holds is True
    light = [0.1, 0.1, 0.1, 1.4e-4, 0.05, 0.01] + [1.0] * 8  # the stand-in: the reaction falls on y
    c = by_id(m, need=light)["fig7_torque"]
    assert c.verdict == "not measurable" and "0.00014 N·m about x" in c.reason and "falls on y" in c.reason
    short = {law: {**figures(1e-3), "duration": 20.0} for law in ("tj", "mb", "mtj")}
    c = by_id(short)
    assert c["fig7_torque"].reason == "the runs end at 20 s; the claim needs them to t = 68 s"
    assert c["fig6_ratio"].verdict == "not measurable" and c["mtj_k"].verdict != "not measurable"  # 20 s: both windows


def ticks_with_spike(at: float, t_switch: float = 58.0, duration: float = 80.0) -> dict:
    """Made-up ticks of a run: a small steady error, a spike of |e₁| at `at`."""
    t = np.arange(0.0, duration, 0.01)
    e = np.full(len(t), 1e-4)
    e[np.abs(t - at) < 0.2] = 5e-3
    ticks = {"t": t, **{f"e[{i}]": np.zeros(len(t)) for i in range(1, 15)},
             **{f"tau_cmd[{i}]": np.zeros(len(t)) for i in range(1, 15)},
             **{f"tau[{i}]": np.zeros(len(t)) for i in range(1, 15)}, **{f"k[{i}]": np.ones(len(t)) for i in (1, 2, 3)}}
    ticks["e[7]"] = e  # the first end effector's x (task rows 7-9)
    return ticks


def test_a_transient_outside_the_switchs_window_is_not_the_switchs():
    from mtjsim.studies.paper_example2.metrics import metrics

    common = {"t_switch": 58.0, "reach_time": 10.0, "accel_end": 20.0, "limits": LIMITS, "duration": 80.0}
    at_switch, late = metrics(ticks_with_spike(60.0), **common), metrics(ticks_with_spike(72.0), **common)
    assert at_switch["ee1_peak_switch_window_t"] == pytest.approx(59.8, abs=0.011)
    assert at_switch["ee1_peak_switch_window_m"] == pytest.approx(5e-3)
    assert late["ee1_peak_switch_window_m"] == pytest.approx(1e-4)  # the spike at 72 s is outside [58, 63)
    assert late["ee1_peak_after_switch_m"] == pytest.approx(5e-3)  # but still within the capture's
    assert by_id({law: at_switch for law in ("tj", "mb", "mtj")})["switch_transient"].holds is True
    late_claim = by_id({law: late for law in ("tj", "mb", "mtj")})["switch_transient"]
    assert late_claim.holds is False
    # over the whole capture the late spike would count: the verdict rests on the window, and says so
    (alt,) = late_claim.sensitive
    assert alt.verdict == "holds" and late_claim.rests_on == "the peak over the reach's first half"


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
    assert "## Linear analysis at the manoeuvre's start" in md and "**A quick run**" in md
    # 3 s of an 80 s manoeuvre: no claim reaches its window, none gets a verdict
    for c in block["claims"]:
        assert c["verdict"] == "not measurable" and c["not_measurable_because"].startswith("the runs end at 3 s"), c


def test_the_full_reproduction_has_every_reading_in_the_papers_layout(tmp_path):
    """Not --quick (1 s runs): the 1 ms readings with their memory, the 1 ms one with the paper's 10 ms memory (TJ
    and MB shared with the 1 ms reading), the continuous reading's ladders and its delayed loop, the 10 ms design."""
    out = tmp_path / "paper"
    r = mtjsim("paper", "example2", "--duration", "1", "--interface", "inproc", "--jobs", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "example2.json").read_text())
    readings = data["readings"]
    assert set(readings) == {"10ms", "1ms", "1ms_ideal", "1ms_ideal_unlimited", "1ms_memory10", "continuous",
                             "10ms_design"}
    assert "MTJ memory 1 ms" in readings["1ms"]["label"] and "MTJ memory 10 ms" in readings["1ms_memory10"]["label"]
    assert readings["1ms_memory10"]["ticks"]["tj"] == readings["1ms"]["ticks"]["tj"]  # no memory: the same run
    memory = json.loads((out / "runs" / "1ms_memory10" / "mtj" / "scenario.json").read_text())["timing"]
    assert memory["memory_delay"] == 0.01 and memory["dt"] == 0.001
    assert readings["1ms"]["kind"] == "sampled" and readings["1ms_memory10"]["kind"] == "memory"
    ladder = readings["continuous"]["summaries"]["mtj"]["ladder"]
    assert [g["substep"] for g in ladder][:2] == [5e-4, 2.5e-4]
    for g in data["delayed_loop"]["stepped"]:  # the hold's tilt (first order in h) predicts the stepped growth
        rel = 0.15 if g["substep"] <= 5e-4 else 0.25  # (at the 1 ms tick 37.5 against 31.9 s⁻¹)
        assert g["growth_per_s"] == pytest.approx(g["tilt_predicted_per_s"], rel=rel)
    assert data["delayed_loop"]["abscissa"] < 0  # the continuous loop itself: stable (without margin)
    design = data["design"]
    assert all(rho < 1 for rho in design["worst_along"].values())
    assert readings["10ms_design"]["summaries"]["mtj"]["cmd_clipped_ticks"] == 0
    for reading in readings:
        for name in (f"fig6_{reading}.png", f"fig7_{reading}.png"):
            assert (out / name).stat().st_size > 0, name
    md = (out / "example2.md").read_text()
    assert_tables_consistent(md)
    assert "## The continuous reading: convergence of each law" in md and "## A free-flyer controller that works" in md
