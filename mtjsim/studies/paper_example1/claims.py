"""Example 1's claims: the paper's statements judged on one reading's runs ({fig: {law: summary}}), and
why each holds or not (the sampled reading's evidence, or the other readings' own runs)."""

from __future__ import annotations

from collections.abc import Callable

from mtjsim.engine.report import mm
from mtjsim.studies.kit import FAILS, Alternative, Claim, ClaimsMatrix, completed, did_not_complete, judge
from mtjsim.studies.paper_example1 import readings as rd
from mtjsim.studies.paper_example1.cases import (
    CLAIM_CASES,
    LABELS,
    PAPER_ENERGY_J,
    READING_LABELS,
    TRACKING,
    key,
    label,
)


def incomplete_cases(results: dict) -> dict[str, str]:
    """case → "TJ of fig4: did not complete (…)" for every case of `results` that did not complete."""
    return {key(fig, law): f"{label(key(fig, law))}: {did_not_complete(s)}"
            for fig in ("fig2", "fig3", "fig4") if fig in results
            for law, s in results[fig].items() if not completed(s)}


# The error the ratio claims compare (:data:`TRACKING`: RMS |e| over t ≥ readings.TRACK_FROM_S) and the other
# plausible window, metrics.t_settle's (t ≥ 2 s): a verdict that changes between them says so.
ALTERNATIVE = "rms_error_steady_m"


def window_text(metric: str, results: dict) -> str:
    """ "RMS over t ≥ 5 s": the window a metric's RMS is taken over."""
    if metric == TRACKING:
        return f"RMS over t ≥ {results.get('track_from_s', 5.0):g} s"
    return f"RMS over t ≥ {results.get('t_settle_s', 2.0):g} s"


def claims(results: dict, metric: str = TRACKING, alternative: str | None = ALTERNATIVE,
           unconverged: Callable[[str, str], dict[str, str]] | None = None) -> list[Claim]:
    """The paper's statements, the measured figures and whether they hold: from the runs only. `metric`:
    the error the ratios compare (the tracking RMS, or the steady RMS over t ≥ metrics.t_settle), and
    `alternative` the other window, given beside it where it changes a verdict. `unconverged(claim id,
    figure)`: case → why that figure of the case had not converged (a continuous reading's ladders)."""
    incomplete = incomplete_cases(results)

    def err(fig: str, law: str, key: str) -> float | None:
        s = results[fig][law]
        return s.get(key) if completed(s) else None

    def ratio(fig: str, a: str, b: str, key: str) -> float | None:
        x, y = err(fig, a, key), err(fig, b, key)
        return None if not x or not y else x / y

    def claim(cid: str, statement: str, measured, holds, unit: str, criterion: str, figure: str,
              alternatives=()) -> Claim:
        return judge(cid, statement, criterion=criterion, unit=unit, measured=measured,
                     holds=None if measured is None else holds, cases=CLAIM_CASES[cid], incomplete=incomplete,
                     unconverged=unconverged(cid, figure) if unconverged else None,
                     rests_on=window_text(metric, results) if alternatives else "", alternatives=alternatives)

    def ratio_claim(cid: str, statement: str, fig: str, a: str, b: str, test, criterion: str) -> Claim:
        r = ratio(fig, a, b, metric)
        alts = []
        if alternative:
            x = ratio(fig, a, b, alternative)
            moving = unconverged(cid, alternative) if unconverged else {}  # an unconverged figure decides nothing
            alts.append(Alternative(window_text(alternative, results) + (" (not converged)" if moving else ""), x,
                                    None if x is None or moving else test(x)))
        return claim(cid, statement, r, r is not None and test(r), f"{LABELS[a]}/{LABELS[b]} RMS |e|", criterion,
                     metric, alts)

    out = [ratio_claim("fig2", "Fig. 2, ω = 0.05 rad/s: TJ and MTJ give fairly the same errors", "fig2", "tj", "mtj",
                       lambda r: 0.5 <= r <= 2.0, "0.5 ≤ ratio ≤ 2"),
           ratio_claim("fig3", "Fig. 3, ω = 2 rad/s: MTJ errors much smaller than TJ's", "fig3", "tj", "mtj",
                       lambda r: r >= 2.0, "ratio ≥ 2"),
           ratio_claim("fig4", "Fig. 4, ω = 1 rad/s: MTJ errors about five times smaller than TJ's", "fig4", "tj",
                       "mtj", lambda r: 3.0 <= r <= 8.0, "3 ≤ ratio ≤ 8"),
           ratio_claim("fig4_mb2", "Fig. 4: MTJ better than MB case 2 (10 % mass error)", "fig4", "mb2", "mtj",
                       lambda r: r > 1.0, "ratio > 1")]
    for law, paper in PAPER_ENERGY_J.items():
        s = results["fig4"][law]
        e = s.get("energy_J") if completed(s) else None
        out.append(claim(f"energy_{law}", f"Fig. 4 energy ∫(|τ1 q̇1| + |τ2 q̇2|)dt of {LABELS[law]}: {paper:g} J", e,
                         e is not None and abs(e - paper) <= 0.1 * paper, "J", "within 10 %", "energy_J"))
    peaks = {law: max(s["peak_tau"]) for law, s in results["fig4"].items() if completed(s) and s.get("peak_tau")}
    spread = max(peaks.values()) / min(peaks.values()) if len(peaks) == len(results["fig4"]) and min(
        peaks.values()) > 0 else None
    out.append(claim("fig4_peaks", "Fig. 4: the peaks of the joint torques of all four algorithms are about the same",
                     spread, spread is not None and spread <= 1.5, "largest/smallest peak |τ|", "≤ 1.5", "peak"))
    return out


def why(claim: Claim, r: dict) -> str:
    """Why a claim of the sampled reading does not hold: the evidence runs (dt = 1 ms, thresholds) and the
    linear analysis."""
    ev = r.get("evidence", {})
    lin, fast = ev.get("linear", {}), ev.get("dt_1ms", {})

    def steady_ratio(src: dict, fig: str) -> str:
        a, b = src[fig]["tj"].get("rms_error_steady_m"), src[fig]["mtj"].get("rms_error_steady_m")
        return f"{a / b:.2f}" if a and b else "n/a"

    parts = []
    cid = claim.id
    upper = {"fig2": 2.0, "fig4": 8.0}.get(cid)
    if upper is not None and claim.measured is not None and claim.measured > upper:
        parts.append(f"the ratio is above the claim's range ({claim.measured:.3g} > {upper:g}): TJ does worse "
                     "than in the paper, not MTJ better")
    if cid in ("fig2", "fig3", "fig4", "fig4_mb2"):
        fig = "fig4" if cid == "fig4_mb2" else cid
        mtj_lin = lin.get(fig, {}).get("mtj", {})
        if mtj_lin:
            parts.append(f"the sampled MTJ loop with k ≈ 1 is unstable at 10 ms (linear spectral radius "
                         f"{mtj_lin['spectral_radius']:.5f}; stable only for constant k < "
                         f"{mtj_lin['k_boundary']:.4f}): its oscillation grows through the run")
        tj_lin = lin.get(fig, {}).get("tj", {})
        if tj_lin and tj_lin["spectral_radius"] >= 1:
            clipped = r[fig]["tj"].get("cmd_clipped_ticks", 0)
            parts.append(f"TJ at these gains is unstable at 10 ms (spectral radius {tj_lin['spectral_radius']:.4f}); "
                         f"its command sat at the frames' range for {clipped} ticks")
        if fast and cid != "fig4_mb2":
            parts.append(f"at dt = 1 ms (in-process) the TJ/MTJ ratio is {steady_ratio(fast, fig)}")
        if cid == "fig4_mb2" and fast:
            a, b = fast["fig4"]["mb2"].get("rms_error_steady_m"), fast["fig4"]["mtj"].get("rms_error_steady_m")
            if a and b:
                parts.append(f"at dt = 1 ms MB2/MTJ is {a / b:.2f}; MB case 2's error is set by its slow pole "
                             "−Kp/Kd = −0.5 s⁻¹, not by the mass error")
        th = ev.get("thresholds", {})
        if th and fig == "fig4":
            parts.append("with e_max = ė_max = 10 (k ≈ 0.99) MTJ's steady RMS is "
                         f"{mm(th['e_max=10']['rms_error_steady_m'])} mm, with 1: "
                         f"{mm(th['e_max=1']['rms_error_steady_m'])} mm")
    elif cid.startswith("energy_"):
        law = cid.split("_", 1)[1]
        s = r["fig4"][law]
        rate = s["energy_J"] / max(s["sim_s"], 1e-9)
        paper = PAPER_ENERGY_J[law]
        if rate <= 0:
            parts.append("no energy was spent")
        elif s["energy_J"] > 10 * paper:
            parts.append(f"{s['energy_J']:.3g} J over {s['sim_s']:g} s is the energy of a loop that does not settle: "
                         "it is set by how far its oscillation grew, not by the duration")
        else:
            parts.append(f"the integral grows with the duration ({rate:.2f} J/s here): {paper:g} J is reached "
                         f"after {paper / rate:.1f} s, the run lasted {s['sim_s']:g} s")
    return "; ".join(parts)


def why_reading(claim: Claim, res: dict, r: dict, reading: str) -> str:
    """Why a claim holds or not under the continuous or identified reading: from that column's runs."""
    parts = []
    for case in CLAIM_CASES.get(claim.id, ()):
        fig, law = case.split("/")
        s = res[fig][law]
        if s.get("partial"):
            parts.append(f"{label(case)}: {did_not_complete(s)}")
    cid = claim.id
    if cid in ("fig2", "fig3", "fig4"):
        k = res[cid]["mtj"].get("k_mean")
        if k is not None:
            parts.append(f"MTJ's mean k {k:.4f}")
    elif cid == "fig4_mb2":
        parts.append("MB case 2's error is set by its slow pole −Kp/Kd = −0.5 s⁻¹")
    elif cid.startswith("energy_"):
        law = cid.split("_", 1)[1]
        s = res["fig4"][law]
        if s.get("energy_J") and s.get("sim_s"):
            rate = s["energy_J"] / s["sim_s"]
            parts.append(f"{s['energy_J']:.1f} J over {s['sim_s']:g} s ({rate:.2f} J/s: {PAPER_ENERGY_J[law]:g} J "
                         f"at {PAPER_ENERGY_J[law] / rate:.1f} s)")
    elif cid == "fig4_peaks":
        peaks = [f"{LABELS[law]} {max(res['fig4'][law]['peak_tau']):.1f}" for law in res["fig4"]
                 if res["fig4"][law].get("peak_tau")]
        parts.append("peaks " + ", ".join(peaks) + " N·m")
    if reading == "identified" and r.get("identification", {}).get("best"):
        b = r["identification"]["best"]
        parts.append(f"at e_max = {b['e_max']:g} m, ė_max = {b['edot_max']:g} m/s, T = {b['T']:.2f} s")
    return "; ".join(parts)


def unconverged_cases(results: dict, cid: str, figure: str) -> dict[str, str]:
    """case → why its `figure` had not converged, for the cases claim `cid` needs (a continuous reading's
    ladders; the sampled runs have none)."""
    out = {}
    for case in CLAIM_CASES.get(cid, ()):
        fig, law = case.split("/")
        why = rd.not_converged(results[fig][law], figure, label(case))
        if why:
            out[case] = why
    return out


def matrix(columns: dict[str, dict], r: dict) -> ClaimsMatrix:
    """The claims under each reading (`columns`: reading → {fig: {law: summary}}, the sampled first), each
    with why it holds or not."""
    m = ClaimsMatrix(labels=LABELS)
    for name, res in columns.items():
        column = claims(res, metric=TRACKING,
                        unconverged=lambda cid, figure, res=res: unconverged_cases(res, cid, figure))
        for c in column:
            if name == "sampled":
                c.why = why(c, r) if c.verdict == FAILS and "evidence" in r else ""
            else:
                c.why = why_reading(c, res, r, name)
        m.add(name, column, READING_LABELS[name])
    return m


def claims_json(m: ClaimsMatrix) -> list[dict]:
    """example1.json's ``claims``: the sampled reading's, each with ``readings`` (every reading's figure,
    verdict and why) when there is more than one."""
    out = []
    for c in m.column("sampled"):
        d = c.as_dict()
        if len(m.readings) > 1:
            d["readings"] = {name: {"measured": x.measured, "holds": x.holds, "verdict": x.verdict,
                                    "incomplete": x.incomplete or None, "why": x.why}
                             for name, x in m.row(c.id).items()}
        out.append(d)
    return out
