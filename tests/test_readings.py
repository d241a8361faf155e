"""The paper's second reading of Δt_n: the laws evaluated continuously with MTJ's memory F(t − Δt)
(timing.control = continuous), its linear analysis (controller.delay_analysis), and the keys' rules."""

from __future__ import annotations

import numpy as np
import pytest
import two_link_reference as arm
from inproc_helpers import EXAMPLE1, mtjsim, run_case

from controller import delay_analysis as da
from controller.delay_line import MemoryDelayLine
from controller.trajectory import PaperEq31
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.scenario import ScenarioError

KP, KD, DELAY = 30.0, 60.0, 0.01


# -- the keys --------------------------------------------------------------------------------------


def test_continuous_is_refused_by_the_can_engine_naming_the_key(tmp_path):
    with pytest.raises(ScenarioError, match=r"timing\.control: continuous .* in-process only"):
        make_plan(load_scenario(EXAMPLE1, ["timing.control=continuous"]), build=False)
    with pytest.raises(ScenarioError, match=r"timing\.memory_delay: 0\.02 s: the controller node keeps"):
        make_plan(load_scenario(EXAMPLE1, ["timing.memory_delay=0.02"]), build=False)
    r = mtjsim("run", "example1", "--set", "timing.control=continuous")
    assert r.returncode == 2 and "timing.control" in r.stderr and "engine = inproc" in r.stderr
    r = mtjsim("paper", "example1", "--jobs", "0", "--out", str(tmp_path / "paper"), timeout=60)
    assert r.returncode == 2 and "--jobs" in r.stderr and not (tmp_path / "paper").exists()


@pytest.mark.parametrize("sets,key", [
    (("timing.substep=0.003",), "timing.substep"),  # does not divide 10 ms
    (("timing.substep=0", "plant.h=0.003"), "plant.h"),  # the default substep is plant.h
    (("timing.substep=0.001", "timing.memory_delay=0.0105"), "timing.memory_delay"),
])
def test_substep_and_delay_must_fall_on_the_steps(sets, key):
    with pytest.raises(ScenarioError, match=rf"{key}: "):
        make_plan(load_scenario(EXAMPLE1, ["engine=inproc", "timing.control=continuous", *sets]), build=False)
    with pytest.raises(ScenarioError, match=r"timing\.memory_delay: 0\.015 s is not a whole number"):
        make_plan(load_scenario(EXAMPLE1, ["engine=inproc", "timing.memory_delay=0.015"]), build=False)


def test_memory_delay_line():
    line = MemoryDelayLine(None, 3)
    seen = []
    for i in range(7):
        seen.append(line.read())
        line.write(i)
    assert seen == [None, None, None, 0, 1, 2, 3]  # what was written three evaluations before
    with pytest.raises(ValueError):
        MemoryDelayLine(None, 0)


def test_explicit_sampled_keys_change_nothing(tmp_path):
    run_case(tmp_path / "a", "timing.duration=1")
    run_case(tmp_path / "b", "timing.duration=1", "timing.control=sampled", "timing.memory_delay=0.01",
             "timing.substep=0.001")  # the substep is for the continuous reading only
    assert (tmp_path / "a" / "ticks.csv").read_bytes() == (tmp_path / "b" / "ticks.csv").read_bytes()


def test_continuous_keeps_one_row_per_tick_and_integrates_finer(tmp_path):
    summary, ticks = run_case(tmp_path, "timing.duration=2", "timing.control=continuous", "timing.substep=5e-4",
                              "controller.law=tj", "controller.kp=150", "controller.kd=300", "bus.ideal=true")
    assert len(ticks["t"]) == 200
    np.testing.assert_array_equal(ticks["t"], np.arange(200) * 0.01)
    assert summary["law_evaluations_per_tick"] == 20 and not summary["partial"]
    # TJ at Table II's gains diverges sampled at 10 ms; evaluated every 0.5 ms it tracks
    assert summary["final_error_m"] < 0.03
    p = np.abs(ticks["tau[1]"] * ticks["qd[1]"]) + np.abs(ticks["tau[2]"] * ticks["qd[2]"])
    assert summary["energy_J"] == pytest.approx(np.sum(p) * 0.01, rel=0.05)  # the rows' estimate, roughly
    assert summary["energy_J"] != pytest.approx(np.sum(p) * 0.01, rel=1e-6)  # but integrated at the substep


def test_sampled_memory_delay_reads_an_older_force(tmp_path):
    """Sampled with memory_delay = 2 dt the law reads F_{n−2}: F_n − F_{n−2} is the PD force, exactly."""
    _, ticks = run_case(tmp_path, "timing.duration=0.3", "timing.memory_delay=0.02", "controller.k_mode=one",
                        "bus.ideal=true")
    model = arm
    force = []
    for n in range(len(ticks["t"])):
        q = np.array([ticks["q_meas[1]"][n], ticks["q_meas[2]"][n]])
        tau = np.array([ticks["tau_cmd[1]"][n], ticks["tau_cmd[2]"][n]])
        force.append(np.linalg.solve(model.jacobian(q).T, tau))  # F = J⁻ᵀ τ
    force = np.array(force)
    ref = PaperEq31(1.0)
    for n in range(2, len(force)):
        q = np.array([ticks["q_meas[1]"][n], ticks["q_meas[2]"][n]])
        qd = np.array([ticks["qd_meas[1]"][n], ticks["qd_meas[2]"][n]])
        r = ref.sample(ticks["t"][n])
        pd = KP * (r.x - model.tip(q)) + KD * (r.xd - model.jacobian(q) @ qd)
        np.testing.assert_allclose(force[n] - force[n - 2], pd, atol=1e-6)
    np.testing.assert_array_equal(ticks["k[1]"][:2], [0.0, 0.0])  # nothing that old yet: TJ's command
    assert ticks["k[1]"][2] == 1.0


# -- the continuous reading against an independent integration -------------------------------------


def reference_continuous(h: float, duration: float, e_max: float) -> np.ndarray:
    """Example 1 under MTJ's continuous reading, integrated without the project's engine: the closed-form
    arm (tests/two_link_reference.py) by RK4 with the law evaluated at every stage,
        F(t) = Kp e + Kd ė + k F(t − Δt),  k = exp(−(|e|/e_max + |ė|/ė_max)),  τ = Jᵀ F,
    F(t − Δt) the force of the same stage Δt/h steps before (none before t = Δt: TJ's command). Returns
    the task error at every 10 ms."""
    steps, n, every = round(DELAY / h), round(duration / h), round(0.01 / h)
    history: list = [None] * steps
    x = np.array([0.03, np.pi / 2, 1.5, -1.0])
    traj = PaperEq31(1.0)
    rows = []
    for i in range(n):
        t, old, forces = i * h, history[i % steps], []

        def f(y, stage, ts, old=old, forces=forces):
            q, qd = y[:2], y[2:]
            jac = arm.jacobian(q)
            r = traj.sample(ts)
            e, ed = r.x - arm.tip(q), r.xd - jac @ qd
            force = KP * e + KD * ed
            if old is not None:
                force = force + np.exp(-(np.abs(e) / e_max + np.abs(ed) / e_max)) * old[stage]
            forces.append(force)
            qdd = np.linalg.solve(arm.mass_matrix(q), jac.T @ force - arm.bias(q, qd))
            return np.concatenate([qd, qdd]), e

        k1, e = f(x, 0, t)
        if i % every == 0:
            rows.append(e)
        k2, _ = f(x + h / 2 * k1, 1, t + h / 2)
        k3, _ = f(x + h / 2 * k2, 2, t + h / 2)
        k4, _ = f(x + h * k3, 3, t + h)
        history[i % steps] = forces
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(rows)


@pytest.mark.parametrize("e_max", [1000.0, 1.0])  # the scenario's (k ≈ 1), and k ≈ 0.99
def test_continuous_reading_against_an_independent_integration(tmp_path, e_max):
    """The engine holds the command over each substep h, a lag of h/2 on average: its error trajectory
    differs from the reference (4th order, converged to 1e-9 m at this step) by O(h). Measured over 3 s at
    e_max = 1: 34, 17, 8.6 µm at h = 0.5, 0.25, 0.125 ms; we allow 0.15 m/s × h and ask that halving h
    halves the gap (between 1.6× and 2.5×)."""
    duration = 2.0
    ref = reference_continuous(2.5e-4, duration, e_max)
    gaps = {}
    for h in (5e-4, 2.5e-4):
        _, ticks = run_case(tmp_path / f"h{h}", f"timing.duration={duration}", "timing.control=continuous",
                            f"timing.substep={h}", "bus.ideal=true", f"controller.e_max={e_max}",
                            f"controller.edot_max={e_max}", "timing.substep_check=false")  # its own ladder
        e = np.column_stack([ticks["e[1]"], ticks["e[2]"]])
        gaps[h] = np.abs(e - ref).max()
        assert gaps[h] < 0.15 * h, (h, gaps[h])
    assert 1.6 < gaps[5e-4] / gaps[2.5e-4] < 2.5, gaps
    assert np.abs(ref).max() > 0.03  # the run is not trivially at rest


# -- the delayed loop's roots against a direct simulation of the point mass -------------------------


def simulate_point_mass(m: float, kp: float, kd: float, k: float, h: float, duration: float) -> tuple:
    """m ẍ = F, F(t) = −Kp x − Kd ẋ + k F(t − Δt) (F = 0 before t = 0), RK4 with the law at every stage
    and the delayed force of the same stage; x(0) = 1 cm at rest."""
    steps, n = round(DELAY / h), round(duration / h)
    history: list = [None] * steps
    x = np.array([0.01, 0.0])
    xs = np.empty(n)
    for i in range(n):
        old, forces = history[i % steps], []

        def f(y, stage, old=old, forces=forces):
            force = -kp * y[0] - kd * y[1] + (k * old[stage] if old is not None else 0.0)
            forces.append(force)
            return np.array([y[1], force / m])

        k1 = f(x, 0)
        k2 = f(x + h / 2 * k1, 1)
        k3 = f(x + h / 2 * k2, 2)
        k4 = f(x + h * k3, 3)
        history[i % steps] = forces
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs[i] = x[0]
    return np.arange(1, n + 1) * h, xs


def envelope(t: np.ndarray, x: np.ndarray, start: float) -> tuple[float, float]:
    """(rate, angular frequency) of an oscillation: a line through the log of |x|'s peaks after `start`,
    and the spacing of its zero crossings."""
    keep = t >= start
    t, x = t[keep], x[keep]
    a = np.abs(x)
    peaks = np.where((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]))[0] + 1
    rate = np.polyfit(t[peaks], np.log(a[peaks]), 1)[0]
    crossings = t[np.where(np.sign(x[1:]) != np.sign(x[:-1]))[0]]
    return float(rate), float(np.pi / np.mean(np.diff(crossings)))


@pytest.mark.parametrize("m,kp,kd,k", [
    (1.0, 2000.0, 20.0, 0.5),  # decays, a pair near 59.5 rad/s
    (1.0, 3000.0, 40.0, 0.8),  # grows: a stiff loop with a delayed memory
])
def test_delayed_loop_roots_against_a_simulation_of_the_point_mass(m, kp, kd, k):
    roots = da.rightmost_roots(m, kp, kd, k, DELAY, count=3)
    top = roots[0]
    assert top.real > roots[1].real + 5  # an isolated rightmost pair: it alone shapes the tail
    t, x = simulate_point_mass(m, kp, kd, k, 2e-4, 2.0)
    rate, freq = envelope(t, x, 0.5)
    assert rate == pytest.approx(top.real, rel=0.1)
    assert freq == pytest.approx(top.imag, rel=0.1)
    assert da.DelayedLoop.of(m, kp, kd, k, DELAY).is_root(top)


def test_a_root_is_where_p_is_singular_not_where_its_determinant_is_small():
    """14 axes whose masses span three decades (as the free-flyer's task space): det P is tiny against the size of
    its terms to the 14th power wherever s is, singular or not; the roots found are the axes' own (each a point
    mass's), and with k = 1 none grows (the chain approaches the axis from the left)."""
    masses, kp, kd, k = np.geomspace(0.2, 170.0, 14), 150.0, 300.0, 1.0
    m = np.diag(masses)
    loop = da.DelayedLoop.of(m, kp, kd, k, DELAY)
    far = complex(61.46, 90.26)  # P(s) far from singular here, yet |det P| < 1e-8 · (size of its terms)^14
    assert abs(loop.characteristic(far)) < 1e-8 * loop.term_scale(far) ** 14 and not loop.is_root(far)
    roots = da.rightmost_roots(m, kp, kd, k, DELAY, count=8)
    assert len(roots) == 8 and all(loop.is_root(r) for r in roots)
    for r in roots:  # each is a root of one axis's scalar equation
        assert min(abs(da.characteristic(mi, kp, kd, k, DELAY)(r)) /
                   (mi * abs(r) ** 2 * (1 + k) + kd * abs(r) + kp) for mi in masses) < 1e-9, r
    assert max(r.real for r in roots) < 0


def test_pade_poles_agree_with_the_direct_roots():
    """python-control's Padé approximants of e^{−sΔt}: their poles converge to the direct roots where
    the approximant is accurate, on a point mass and on the arm's task-space inertia (coupled)."""
    for m in (1.05, np.array([[1.2, 0.4], [0.4, 3.0]])):
        roots = da.rightmost_roots(m, KP, KD, 1.0, DELAY, count=40, chain=3)
        low = [r for r in roots if abs(r) * DELAY < 1.5]
        assert len(low) >= 2
        for order, gap in ((5, 1e-6), (9, 1e-8)):
            poles = da.pade_poles(m, KP, KD, 1.0, DELAY, order)
            for r in low:
                assert np.min(np.abs(poles - r)) < gap * abs(r), (order, r)
    with pytest.raises(ValueError, match="odd"):
        da.pade_poles(1.0, KP, KD, 1.0, DELAY, 4)


def test_the_k1_loop_is_neutral_and_a_hold_tilts_it():
    """k = 1: the chain approaches the imaginary axis from the left (Re s → 0⁻ as n grows), the slow root
    is eq. (17)'s −Kp/Kd; stepped with a hold of h the loop grows at ≈ Kd h/(2 m Δt) (within 5 %), the
    state matrix and the characteristic polynomial agree, and h = Δt is the sampled loop of
    controller.analysis (spectral radius 1 + Δt·Kp/(2Kd))."""
    m = 1.05
    roots = da.rightmost_roots(m, KP, KD, 1.0, DELAY, count=64, chain=8)
    chain = sorted((r for r in roots if r.imag > 300), key=lambda r: r.imag)
    assert all(r.real < 0 for r in chain)
    assert all(a.real < b.real for a, b in zip(chain[::2], chain[2::2], strict=False))  # closer to 0 as n grows
    assert min(abs(r + KP / KD) for r in roots) < 1e-3
    for h in (1e-3, 2.5e-4):
        rate, _ = da.growth_rate(da.substep_loop(m, KP, KD, 1.0, DELAY, h), h)
        assert rate == pytest.approx(da.zoh_tilt(m, KD, h, DELAY), rel=0.05)
        assert da.substep_growth(m, KP, KD, 1.0, DELAY, h)[0] == pytest.approx(rate, rel=1e-6)
    for k in (1.0, 0.99):  # a long delay line: the direct search finds every root np.roots does (up to conjugates)
        roots = da.substep_roots(m, KP, KD, k, DELAY, 6.25e-5)
        full = np.roots(da.substep_polynomial(m, KP, KD, k, DELAY, 6.25e-5))
        assert all(min(np.min(np.abs(roots - z)), np.min(np.abs(roots - np.conj(z)))) < 1e-7 for z in full)
    rate10, _ = da.growth_rate(da.substep_loop(m, KP, KD, 1.0, DELAY, DELAY), DELAY)
    assert np.exp(rate10 * DELAY) == pytest.approx(1 + DELAY * KP / (2 * KD), rel=1e-4)


def test_the_engine_stepped_at_h_grows_as_the_stepped_loop_analysis_says(tmp_path):
    """On the point mass with k ≡ 1 and the memory 10 ms old, the in-process engine at a substep of 1 ms
    grows at the rate of the stepped loop's dominant mode for the moving axis (x: the 2 kg carriage and
    mass; y starts at rest on the reference and stays there), within 10 %. The mode sits at the substep's
    Nyquist frequency, where the held plant has a zero in position: it shows in the force, whose
    envelope (the largest |F| in each half second) is fitted."""
    _, ticks = run_case(tmp_path, "plant.fmu=point_mass", "trajectory.kind=hold", "trajectory.point=[0.0, 0.0]",
                        "controller.k_mode=one", "timing.control=continuous", "timing.substep=1e-3",
                        "timing.duration=6", "bus.ideal=true", "timing.substep_check=false")
    t, force = ticks["t"], np.abs(ticks["tau_cmd[1]"])  # J = I: the joint command is the task force
    assert np.abs(ticks["e[2]"]).max() == 0.0
    windows = [(a + 0.25, force[(t >= a) & (t < a + 0.5)].max()) for a in np.arange(2.0, 6.0, 0.5)]
    measured = np.polyfit([w[0] for w in windows], np.log([w[1] for w in windows]), 1)[0]
    predicted, _ = da.substep_growth(2.0, KP, KD, 1.0, DELAY, 1e-3)
    assert predicted == pytest.approx(da.zoh_tilt(2.0, KD, 1e-3, DELAY), rel=0.05)
    assert measured == pytest.approx(predicted, rel=0.1)


# -- the identification --------------------------------------------------------------------------------


def test_identification_recovers_known_thresholds(tmp_path):
    """The "paper's numbers" made by runs with known thresholds and a known duration (continuous reading,
    short runs), stated as the paper states them (energies to three digits, the ratio to two): the grid
    search finds those thresholds and that duration, and every other grid point costs more. (Where k stays
    near 1 the figures hardly depend on the thresholds — ė_max ≥ 0.3 in runs this short — and the fit can
    only bound them: the known point is taken where they matter.)"""
    from mtjsim.studies.paper_example1 import identify as ident
    from mtjsim.studies.paper_example1 import readings as rd
    from mtjsim.studies.paper_example1.cases import CASES

    known, duration, t_known, track_from = (0.3, 0.1), 4.0, 3.5, 1.0
    thresholds = (f"controller.e_max={known[0]}", f"controller.edot_max={known[1]}")
    truth = {}
    for law, sets in CASES["fig4"].items():
        extra = thresholds if law == "mtj" else ()
        sets = (*rd.CONTINUOUS, *sets, *extra, "timing.substep=1e-3", rd.NO_CHECK)
        s = rd.run_job(rd.Job(str(tmp_path / "truth" / law), sets, duration, series=True))
        truth[law] = s["series"]
    n = round(t_known / 0.01)
    energy = {law: float(f"{truth[law]['energy'][n]:.3g}") for law in truth}

    def track(law):
        t, err = np.array(truth[law]["t"]), np.array(truth[law]["err"])
        return rd.tracking_rms(t, err, track_from, t_known)

    ratio = float(f"{track('tj') / track('mtj'):.2g}")
    peak_ratio = float(f"{truth['mtj']['peak'] / np.mean([truth[law]['peak'] for law in ident.FIXED]):.2g}")
    # what the truth runs state (MTJ is not better than MB 2 in so short a run: that statement is left out)
    targets = ident.Targets(energy_J=energy, ratio=ratio, peak_ratio=peak_ratio, mtj_better_than_mb2=False,
                            track_from=track_from)
    grid = {"e_max": (0.1, 0.3, 1.0), "edot_max": (0.03, 0.1, 0.3)}
    result = ident.identify(tmp_path / "fit", grid=grid, readings_=("continuous",), targets=targets,
                            duration=duration, t_min=2.0, steps=(1e-3,), workers=1)
    best = result["best"]
    assert (best["e_max"], best["edot_max"]) == known
    assert best["T"] == pytest.approx(t_known, abs=0.1)
    others = [row["cost"] for row in result["table"] if (row["e_max"], row["edot_max"]) != known]
    assert min(others) > best["cost"]
    assert result["sharpness"]["T"][0] <= best["T"] <= result["sharpness"]["T"][1]
    assert set(result["profiles"]) == {"reading", "e_max", "edot_max"}


def test_the_fit_is_a_pure_function_of_the_series():
    """Two synthetic grid points: the one whose energies and ratio are the targets wins, at the duration
    where its energies meet them; a point with a missing run costs infinity and says why."""
    from mtjsim.studies.paper_example1 import identify as ident

    t = np.arange(0, 12.0, 0.01)

    def series(rate: float, err_tj: float, err_mtj: float) -> dict:
        make = {"tj": (rate, err_tj), "mtj": (rate, err_mtj), "mb1": (rate, 0.002), "mb2": (rate, 0.004)}
        return {law: {"t": t.tolist(), "err": np.full_like(t, e).tolist(),
                      "energy": np.concatenate([[0.0], rate * (t + 0.01)]).tolist(), "peak": 16.0}
                for law, (rate, e) in make.items()}

    targets = ident.Targets(energy_J=dict.fromkeys(("tj", "mtj", "mb1", "mb2"), 100.0), ratio=5.0, track_from=1.0)
    good = {"reading": "continuous", "e_max": 1.0, "edot_max": 1.0, "series": series(10.0, 0.01, 0.002)}
    bad = {"reading": "continuous", "e_max": 0.1, "edot_max": 0.1, "series": series(10.0, 0.01, 0.01)}
    broken = {"reading": "sampled", "e_max": 1.0, "edot_max": 1.0, "series": {**series(10.0, 0.01, 0.002), "tj": None},
              "note": "tj: diverged"}
    result = ident.fit([good, bad, broken], targets, t_min=5.0)
    assert result["best"]["e_max"] == 1.0 and result["best"]["T"] == pytest.approx(10.0, abs=0.011)
    assert result["best"]["residuals"]["ratio"] == pytest.approx(0.0, abs=1e-9)
    costs = {(r["reading"], r["e_max"]): r["cost"] for r in result["table"]}
    assert costs[("continuous", 0.1)] > 10 and costs[("sampled", 1.0)] == float("inf")
    assert next(r for r in result["table"] if r["reading"] == "sampled")["note"] == "tj: diverged"


# -- the report's columns and the 10 ms controller -------------------------------------------------------


def test_paper_gains_the_readings_as_columns(tmp_path, monkeypatch):
    """Each claim under the sampled reading, the continuous one and at the identified parameters (here a
    stand-in for the fit, which has its own tests): figures, verdicts and reasons, the report's table and
    the figures of both readings."""
    import json

    import mtjsim.studies.paper_example1 as paper
    from mtjsim.studies.paper_example1 import identify as ident

    best = {"reading": "continuous", "e_max": 1.0, "edot_max": 1.0, "T": 1.5, "cost": 0.5,
            "residuals": {"energy_tj": 0.1}}
    fake = {"best": best, "table": [{**best, "T_range": [1.4, 1.6]}], "grid": {"e_max": [1.0], "edot_max": [1.0]},
            "profiles": {"reading": {"continuous": 0.5}, "e_max": {"1.0": 0.5}, "edot_max": {"1.0": 0.5}},
            "sharpness": {"readings": ["continuous"], "e_max": [1.0, 1.0], "edot_max": [1.0, 1.0], "T": [1.4, 1.6],
                          "within_1": []}, "duration_max_s": 2.0}
    monkeypatch.setattr(ident, "identify", lambda *a, **k: fake)
    r = paper.reproduce(tmp_path, paper.Options(duration=2.0, interface="inproc", evidence=False, noise=False,
                                                design=False, finest_step=5e-4, workers=1))
    for c in r["claims"]:
        assert set(c["readings"]) == {"sampled", "continuous", "identified"}, c["id"]
        for entry in c["readings"].values():
            assert "measured" in entry and "holds" in entry and "why" in entry
    by_id = {c["id"]: c for c in r["claims"]}
    # TJ at Table II's gains: unstable sampled at 10 ms, fine evaluated continuously
    assert by_id["energy_tj"]["readings"]["sampled"]["measured"] > 10 * by_id["energy_tj"]["readings"]["continuous"][
        "measured"]
    ladder = r["continuous"]["fig4"]["tj"]["ladder"]
    assert [g["substep"] for g in ladder][:2] == [1e-3, 5e-4]
    identified = json.loads((tmp_path / "identified" / "fig2" / "mtj" / "h0.5ms" / "scenario.json").read_text())
    assert identified["controller"]["e_max"] == [1.0, 1.0] and identified["timing"]["duration"] == 1.5
    assert identified["timing"]["control"] == "continuous" and identified["timing"]["memory_delay"] == 0.01
    # Fig. 4's identified column is the fit's runs (here: the continuous column's) read at the identified T
    tj4 = r["identified"]["fig4"]["tj"]
    assert tj4["sim_s"] == pytest.approx(1.5) and tj4["truncated_from_s"] == pytest.approx(2.0)
    full = r["continuous"]["fig4"]["tj"]["series"]
    assert tj4["energy_J"] == pytest.approx(full["energy"][150]) and tj4["energy_J"] < full["energy"][-1]
    md = (tmp_path / "example1.md").read_text()
    for label in paper.READING_LABELS.values():
        assert label in md
    assert "## The delayed loop, linearised" in md and "## Continuous reading: convergence" in md
    for name in ("fig4_errors_continuous.png", "fig4_errors_identified.png", "continuous_convergence.png",
                 "fig4_torques_continuous.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
    data = json.loads((tmp_path / "example1.json").read_text())
    assert "series" not in json.dumps(data["continuous"]["fig4"]["mtj"])  # the rows live in ticks.csv


def test_what_to_do_on_a_10ms_controller(tmp_path):
    """At Table II's Δt·Kp/Kd = 0.005: the sampled loop is stable only below k_b ≈ 1 − Δt·Kp/Kd, eq. (12a)'s
    acceleration term makes k = 1 stable; measured, the acceleration-term MTJ and a leaky memory at
    k = 0.99 track better than TJ with the same gains, and TJ at Table II's gains (scale 5) is unstable."""
    from mtjsim.studies.paper_example1 import sampled_design as design

    d = design.study(tmp_path, duration=10.0, workers=2)
    lin = {row["ratio"]: row for row in d["linear"]}
    assert lin[0.005]["k_boundary"] == pytest.approx(1 - 0.005, abs=5e-4)
    assert lin[0.005]["rho_k1"] > 1 > lin[0.005]["rho_accel_k1"]
    runs = d["runs"]
    assert not runs["tj_x5"]["stable"] and runs["tj_x1"]["stable"]
    for name in ("accel_r0.005", "leaky_r0.005_k0.99"):
        assert runs[name]["stable"] and runs[name]["beats_tj_same_gains"], name
        assert runs[name]["gain_over_tj_same_gains"] > 3, name
    k1 = runs["leaky_r0.005_k1"]
    assert not k1["stable"] and k1["linear_spectral_radius"] == pytest.approx(lin[0.005]["rho_k1"])
    assert design.headline(d) and design.recommended(d)["k_boundary"]["0.005"] == lin[0.005]["k_boundary"]
