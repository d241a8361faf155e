"""``mtjsim analyze``: the scenario's law, linearised and sampled (controller.analysis), its figures
of merit, the MTJ stability maps against the paper's condition, and two checks against the nonlinear
co-simulation (the in-process loop on an ideal channel): a small-perturbation run whose error decay is
compared with the dominant pole, and a noisy run whose torque RMS is compared with the noise gain.

Writes analysis.json, analysis.md, analysis.html and the plots into the output directory.
"""

from __future__ import annotations

from pathlib import Path

import control
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from bridge.wiretime import WireModel
from controller import analysis as an
from controller.law import LinearForm
from mtjsim.engine import plan as assembly
from mtjsim.engine.progress import Progress
from mtjsim.engine.report import fmt_value, save_figure
from mtjsim.engine.scenario import Scenario
from mtjsim.studies.kit.outcome import Outcome
from mtjsim.studies.kit.report import figure_lines, md_table, write_report
from plant_fmu.model_description import read_interface

CHECK_PERTURBATION = 1e-3  # rad (or m) on every coordinate, for the small-perturbation run
CHECK_NOISE = (2e-5, 2e-3)  # σ_q, σ_q̇ of the noisy run unless the scenario sets noise


def operating_point(s: Scenario, spec: assembly.PlantSpec) -> np.ndarray:
    """The scenario's initial configuration (plant.q0, else the FMU's default), at rest."""
    if s.plant.q0:
        return np.array(s.plant.q0, dtype=float)
    return np.array(read_interface(s.plant.fmu, spec.mjcf).q0)


def linear_law(s: Scenario, m_hat: np.ndarray | None) -> LinearForm:
    """The scenario's law, linearised at e = 0 by the law itself."""
    return assembly.make_law(s, assembly.plant_spec(s, build=False)).linear_form(m_hat)


def linearise(s: Scenario, spec: assembly.PlantSpec, q0: np.ndarray):
    """(M⁻¹ of the true plant in task space, the model's M̂, J, x) at q0, at rest."""
    return linearise_models(assembly.truth_model(s, spec), assembly.controller_model(s, spec), q0)


def linearise_models(truth, model, q0: np.ndarray):
    """:func:`linearise` with the plant's and the controller's robot models already built (many points)."""
    zero = np.zeros(truth.nv)
    t, m = truth.evaluate(q0, zero, dynamics=True), model.evaluate(q0, zero, dynamics=True)
    minv = t.J @ np.linalg.solve(t.H, t.J.T)
    m_hat = np.linalg.inv(m.J @ np.linalg.solve(m.H, m.J.T)) if m.J.shape[0] == m.J.shape[1] else None
    return minv, m_hat, t.J, t.x


def bus_latency(s: Scenario, spec: assembly.PlantSpec, q0: np.ndarray) -> dict:
    """``bus.timing = "wire"``'s input delay at the operating point: when the command set of a tick at rest at `q0`
    arrives on the modelled wire (the frames of those readings and a zero command), and the bound over any payload
    (every frame at its worst-case stuffing), s after t_n."""
    frames = assembly.codec(s, spec)
    on_wire = assembly.bus_wire(s)
    model = WireModel(frames, on_wire, s.timing.compute, s.timing.dt)
    nv = spec.nv
    sensors, commands, _ = model.land(0, q0, np.zeros(nv), np.zeros(nv))
    return {"tau_s": commands, "sensors_s": sensors, "bound_s": model.tick_bound() + s.timing.compute,
            "bitrate": on_wire.bitrate, "data_bitrate": on_wire.data_bitrate, "compute_s": s.timing.compute}


def analyse(s: Scenario, out: Path, delay: bool | None = None, check: bool = True, progress: bool = False,
            bus_timing: bool | None = None) -> dict:
    """The analysis into `out`; `progress`: each step said on stderr (a bar on a terminal, a line otherwise).
    `bus_timing` (default: the scenario's ``bus.timing = "wire"``): the command lands when its frames have arrived
    on the modelled wire (:func:`bus_latency`), a fractional input delay of the sampled loop."""
    bar = None
    if progress:
        steps = 2 + _has_memory(s) + 2 * check
        bar = Progress(steps, f"analyze {Path(s.source).stem}", unit="steps")
    _start(bar, "the plant model and the linearised, sampled loop")
    spec = assembly.plant_spec(s)
    q0 = operating_point(s, spec)
    minv, m_hat, jac, x0 = linearise(s, spec, q0)
    law = linear_law(s, m_hat)
    if bar and (law.k is not None) != _has_memory(s):
        bar.total += 1 if law.k is not None else -1
    dt = s.timing.dt
    if delay is None:
        delay = s.timing.mode == "realtime" and s.timing.rt_wait == 0
    wire = bus_latency(s, spec, q0) if (s.bus.timing == "wire" if bus_timing is None else bus_timing) else None
    tau = an.delay_seconds(dt, delay, wire["tau_s"] if wire else None)
    model = an.closed_loop(minv, law, dt, tau=tau)
    poles = np.linalg.eigvals(model.closed.A)
    rho = an.spectral_radius(model)
    figures = an.pole_figures(poles, dt)
    sigma_q = np.array(s.noise.q_std) if any(s.noise.q_std) else np.full(spec.nq, CHECK_NOISE[0])
    sigma_qd = np.array(s.noise.qd_std) if any(s.noise.qd_std) else np.full(spec.nv, CHECK_NOISE[1])
    noise = an.noise_gains(model, jac @ np.diag(sigma_q[:spec.nv] ** 2) @ jac.T,
                           jac @ np.diag(sigma_qd ** 2) @ jac.T, jac.T)
    noise.update({"sigma_q": sigma_q.tolist(), "sigma_qd": sigma_qd.tolist()})
    result: dict = {
        "law": s.controller.law, "dt": dt, "delay_ticks": int(delay) if wire is None else 0, "input_delay_s": tau,
        "bus_timing": wire, "operating_point_q": q0.tolist(),
        "operating_point_x": x0.tolist(), "task_inverse_inertia": minv.tolist(),
        "k": law.k,
        "poles": [[p.z.real, p.z.imag] for p in figures],
        "poles_s": [[p.s.real, p.s.imag] for p in figures],
        "damping": [p.damping for p in figures], "natural_frequency_rad_s": [p.wn for p in figures],
        "spectral_radius": rho, "stable": bool(rho < 1.0), "settling_time_s": an.settling_time(model),
        "margins": an.margins(model), "noise_gains": noise,
    }
    if law.k is not None:
        kb = an.k_boundary(minv, law, dt, tau=tau)
        ratio = dt * np.array(s.controller.kp) / np.array(s.controller.kd)
        cond = law.k * ratio
        result["k_boundary"] = kb
        result["paper_condition"] = {"value": cond.tolist(), "holds": bool(np.all(cond < 2)),
                                     "statement": "k·Δt·Kp/Kd < 2 (end of Section III)",
                                     "sampled_loop_stable": bool(rho < 1.0)}
        result["classical_equivalent"] = an.equivalent_continuous_gains(np.array(s.controller.kp),
                                                                        np.array(s.controller.kd), dt)
    _step(bar, f"linearised loop: spectral radius {rho:.6f}")
    out.mkdir(parents=True, exist_ok=True)
    _start(bar, "plots: poles, Bode, step response")
    plots = _plots(model, law, dt, out)
    _step(bar, "plots")
    if law.k is not None:
        _start(bar, "MTJ stability maps (ρ over k × Δt·Kp/Kd and Kp × Kd)")
        plots.append(_mtj_maps(minv, law, dt, tau, out, s))
        _step(bar, "MTJ stability maps")
    if check:
        result["checks"] = _checks(s, spec, q0, result, out, bar)
        result["checks_failed"] = check_failures(result["checks"])
    write_report(out, "analysis", f"analysis: {result['law']}", _report(result, plots, s), result)
    if bar:
        bar.close()
    return result


def _has_memory(s: Scenario) -> bool:
    """Whether the law's linear form has MTJ's memory factor k (then the stability maps are drawn)."""
    try:
        return linear_law(s, None).k is not None
    except Exception:  # a law that needs the model's inertia for its linear form: known after the linearisation
        return False


def _start(bar: Progress | None, text: str) -> None:
    if bar:
        bar.start(text)


def _step(bar: Progress | None, text: str) -> None:
    if bar:
        bar.step(text)


# -- checks against the nonlinear co-simulation ------------------------------------------------------


def _checks(s: Scenario, spec, q0: np.ndarray, result: dict, out: Path, bar: Progress | None = None) -> dict:
    from mtjsim.studies.kit import execute

    def simulate(name: str, *sets: str):
        wire = ["bus.timing=wire"] if result["bus_timing"] else []  # (the scenario's bus: its bitrate, layout)
        t = assembly.load_scenario(s.source, [*s.overrides, "engine=inproc", "bus.ideal=true",
                                              "timing.mode=lockstep", f"timing.delay_ticks={result['delay_ticks']}",
                                              *wire, *sets])
        r = execute(assembly.make_plan(t), out / "checks" / name)
        return r.log, r.summary

    point = ", ".join(repr(float(v)) for v in result["operating_point_x"])
    hold = ("trajectory.kind=hold", f"trajectory.point=[{point}]")
    checks: dict = {}
    # 1. small perturbation: the error's decay (or growth) rate against the dominant pole
    dominant = result["poles_s"][0]
    sigma_pred = dominant[0]
    # decaying: six time constants (at least 2 s); growing: from a smaller start, twelve e-foldings
    # (×1.6e5: the dominant mode takes over), so that the run stays in the regime the model describes
    size = CHECK_PERTURBATION if sigma_pred <= 0 else CHECK_PERTURBATION * 1e-6
    duration = (min(20.0, max(2.0, 6.0 / max(abs(sigma_pred), 1e-3))) if sigma_pred <= 0
                else min(20.0, max(0.2, 12.0 / sigma_pred)))
    pert = ", ".join(repr(float(v) + size) for v in q0)
    rest = ", ".join("0.0" for _ in range(spec.nv))
    _start(bar, f"check 1: small perturbation, {duration:.1f} s co-simulation")
    log, _ = simulate("perturbation", *hold, f"plant.q0=[{pert}]", f"plant.qd0=[{rest}]", f"timing.duration={duration}")
    t = log.data["t"][: log.rows]
    e = np.linalg.norm(log.data["e"][: log.rows], axis=1)
    sigma_meas = _decay_rate(t, e, oscillating=abs(dominant[1]) > 1e-9)
    rel = abs(sigma_meas - sigma_pred) / abs(sigma_pred) if sigma_pred else None
    checks["perturbation"] = {"dominant_pole_s": dominant, "predicted_rate_per_s": sigma_pred,
                              "measured_rate_per_s": sigma_meas, "relative_difference": rel,
                              "within_10_percent": bool(rel is not None and rel <= 0.10), "duration_s": duration,
                              "perturbation": size}
    _plot_check(t, e, sigma_pred, out / "check_perturbation.png")
    _step(bar, f"check 1: decay rate {sigma_meas:.4g} 1/s against the dominant pole's {sigma_pred:.4g} 1/s")
    # 2. noisy run at rest: torque RMS against the predicted noise gain
    noise = result["noise_gains"]
    if noise.get("stable"):
        sq, sqd = noise["sigma_q"], noise["sigma_qd"]
        _start(bar, "check 2: sensor noise at rest, 30 s co-simulation")
        log, _ = simulate("noise", *hold, f"noise.q_std={sq}", f"noise.qd_std={sqd}", "noise.seed=11",
                          "timing.duration=30")
        tau = log.data["tau"][: log.rows][log.data["t"][: log.rows] >= 2.0]
        measured = np.sqrt(np.mean((tau - tau.mean(axis=0)) ** 2, axis=0))
        predicted = np.array(noise["torque_rms"])
        rel_tau = np.abs(measured - predicted) / predicted
        checks["noise"] = {"predicted_torque_rms": predicted.tolist(), "measured_torque_rms": measured.tolist(),
                           "relative_difference": rel_tau.tolist(), "within_15_percent": bool(np.all(rel_tau <= 0.15)),
                           "duration_s": 30.0}
        _step(bar, "check 2: torque RMS " + ", ".join(f"{m:.4g}" for m in measured) + " against predicted "
              + ", ".join(f"{v:.4g}" for v in predicted))
    else:
        checks["noise"] = {"skipped": "the sampled loop is not stable: it has no stationary noise gain"}
        _step(bar, "check 2 skipped: the sampled loop is not stable (no stationary noise gain)")
    return checks


def check_failures(checks: dict) -> list[str]:
    """The checks against the co-simulation that did not pass, in words."""
    failed = []
    p = checks.get("perturbation", {})
    if p and not p.get("within_10_percent"):
        failed.append(f"small perturbation: measured rate {p['measured_rate_per_s']:.4g} 1/s against the dominant "
                      f"pole's {p['predicted_rate_per_s']:.4g} 1/s, not within 10 %")
    n = checks.get("noise", {})
    if n and "skipped" not in n and not n.get("within_15_percent"):
        failed.append(f"noise: torque RMS {fmt_value(n['measured_torque_rms'])} against predicted "
                      f"{fmt_value(n['predicted_torque_rms'])}, not within 15 %")
    return failed


def _decay_rate(t: np.ndarray, e: np.ndarray, oscillating: bool) -> float:
    """Exponential rate of |e| (1/s, negative when decaying), fitted to log|e| — to its successive
    peaks when the dominant mode oscillates."""
    if oscillating:
        peaks = [i for i in range(1, len(e) - 1) if e[i] >= e[i - 1] and e[i] >= e[i + 1]]
        if len(peaks) >= 4:
            t, e = t[peaks], e[peaks]
    keep = e > 1e-12
    t, e = t[keep], e[keep]
    start = len(t) // 5 if e[-1] <= e[0] else len(t) // 2  # past the transients (growing: past the other modes)
    slope, _ = np.polyfit(t[start:], np.log(e[start:]), 1)
    return float(slope)


# -- plots -----------------------------------------------------------------------------------------


def _plots(model: an.LoopModel, law: LinearForm, dt: float, out: Path) -> list:
    names = []
    poles = np.linalg.eigvals(model.closed.A)
    fig, ax = plt.subplots(figsize=(5, 5))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.6", lw=0.8)
    ax.plot(poles.real, poles.imag, "x", ms=8, mew=2, label="closed-loop poles")
    for loop in model.loops[:1]:
        zeros = control.zeros(loop)
        ax.plot(zeros.real, zeros.imag, "o", mfc="none", label="zeros of L₁")
    ax.set_aspect("equal")
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{law.name.upper()} poles, dt = {dt * 1e3:g} ms")
    names.append(save_figure(fig, out / "poles.png"))

    omega = np.logspace(-2, np.log10(np.pi / dt), 400)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for j, loop in enumerate(model.loops):
        resp = control.frequency_response(loop, omega)
        h = np.asarray(resp.complex).reshape(-1)  # SISO: one response per frequency
        mag, phase = np.abs(h), np.unwrap(np.angle(h))
        a1.semilogx(omega, 20 * np.log10(mag), label=f"L{j + 1}")
        a2.semilogx(omega, np.degrees(phase))
    a1.set_ylabel("|L| / dB")
    a2.set_ylabel("∠L / °")
    a2.set_xlabel("ω / (rad/s)")
    a2.axhline(-180, color="0.6", lw=0.8)
    a1.grid(alpha=0.3)
    a2.grid(alpha=0.3)
    a1.legend(fontsize=8)
    a1.set_title("loop at a time (the other axes closed)")
    names.append(save_figure(fig, out / "bode.png"))

    n = model.n_task
    horizon = min(20.0, max(1.0, 5 * an.settling_time(model))) if np.isfinite(an.settling_time(model)) else 5.0
    steps = int(horizon / dt)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    grows = False
    for j in range(n):
        resp = control.step_response(model.closed, T=np.arange(steps) * dt, input=j, output=j)
        y = 1 - np.asarray(resp.outputs).reshape(-1)
        grows = grows or bool(np.max(np.abs(y)) > 3)
        ax.plot(resp.time, y, label=f"x{j + 1} after a unit step of x_des{j + 1}")
    ax.set_xlabel("t / s")
    ax.set_ylabel("x / x_des (unit step)")
    if grows:  # an unstable loop: show the start, say where it goes
        ax.set_ylim(-1.5, 2.5)
        ax.text(0.98, 0.05, "unstable: grows without bound (axis clipped)", transform=ax.transAxes, ha="right",
                fontsize=8, color="C3")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("step response of the sampled loop")
    names.append(save_figure(fig, out / "step.png"))
    return names


def _mtj_maps(minv, law: LinearForm, dt: float, tau: float, out: Path, s: Scenario) -> str:
    kd = np.array(s.controller.kd)
    ks = np.linspace(0.0, 1.05, 43)
    ratios = np.logspace(-3.5, 0.5, 41)  # dt·Kp/Kd
    rho = np.zeros((len(ks), len(ratios)))
    for i, k in enumerate(ks):
        for j, r in enumerate(ratios):
            trial = law.replace(kp=r * kd / dt, kd=kd, k=k)
            rho[i, j] = an.loop_spectral_radius(minv, trial, dt, tau=tau)
    kps = np.logspace(0, 3.5, 36)
    kds = np.logspace(0, 3.5, 36)
    rho2 = np.zeros((len(kps), len(kds)))
    # at k = 1 no gains are stable (ρ ≈ 1 + Δt·Kp/(2Kd)): the map is drawn for a leaky k = 0.99 then
    k_map = law.k if law.k < 1.0 else 0.99
    for i, kp in enumerate(kps):
        for j, kdv in enumerate(kds):
            trial = law.replace(kp=np.full(len(kd), kp), kd=np.full(len(kd), kdv), k=k_map)
            rho2[i, j] = an.loop_spectral_radius(minv, trial, dt, tau=tau)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    m = a1.pcolormesh(ratios, ks, np.log10(np.maximum(rho, 1e-6)), shading="auto", cmap="RdBu_r", vmin=-0.02,
                      vmax=0.02)
    a1.contour(ratios, ks, rho, levels=[1.0], colors="k", linewidths=1.5)
    a1.plot(ratios, np.minimum(2 / ratios, 1.05), "g--", lw=1.5, label="paper: k·Δt·Kp/Kd = 2")
    a1.plot([dt * s.controller.kp[0] / kd[0]], [law.k], "k*", ms=12, label="this scenario")
    a1.set_xscale("log")
    a1.set_xlabel("Δt·Kp/Kd")
    a1.set_ylabel("constant k")
    a1.set_title("MTJ: stable where ρ < 1 (blue); black: ρ = 1")
    a1.legend(fontsize=8, loc="lower left")
    fig.colorbar(m, ax=a1, label="log10 ρ")
    m2 = a2.pcolormesh(kds, kps, np.log10(np.maximum(rho2, 1e-6)), shading="auto", cmap="RdBu_r", vmin=-0.02,
                       vmax=0.02)
    a2.contour(kds, kps, rho2, levels=[1.0], colors="k", linewidths=1.5)
    a2.plot([kd[0]], [s.controller.kp[0]], "k*", ms=12)
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_xlabel("Kd")
    a2.set_ylabel("Kp")
    a2.set_title(f"MTJ at k = {k_map:g}, Δt = {dt * 1e3:g} ms" + (" (at k = 1: unstable everywhere)"
                                                               if law.k >= 1.0 else ""), fontsize=10)
    fig.colorbar(m2, ax=a2, label="log10 ρ")
    return save_figure(fig, out / "mtj_stability_maps.png")


def _plot_check(t, e, sigma_pred, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.semilogy(t, np.maximum(e, 1e-16), lw=1, label="|e| of the nonlinear co-simulation")
    i0 = len(t) // 5
    ax.semilogy(t, e[i0] * np.exp(sigma_pred * (t - t[i0])), "--", label="dominant pole's rate")
    ax.set_xlabel("t / s")
    ax.set_ylabel("|e| / m")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


# -- the report ------------------------------------------------------------------------------------


def _report(r: dict, plots: list, s: Scenario) -> list[str]:
    """analysis.md's lines."""
    def f(v, digits=4):
        return fmt_value(v, digits)

    lines = [f"# Linear analysis: {r['law'].upper()} ({Path(s.source).name})", "",
             f"Sampled at Δt = {r['dt'] * 1e3:g} ms with a zero-order hold"
             + (", one tick of transport delay" if r["delay_ticks"] else "")
             + (f", the command landing {r['input_delay_s'] * 1e3:.4g} ms into its tick (its frames on a "
                f"{r['bus_timing']['bitrate'] / 1e3:g} kbit/s wire, timing.compute "
                f"{r['bus_timing']['compute_s'] * 1e3:g} ms; at most {r['bus_timing']['bound_s'] * 1e3:.4g} ms "
                "for any payload)" if r["bus_timing"] else "")
             + f"; linearised at q = {f(r['operating_point_q'])} at rest. "
             f"Spectral radius **{r['spectral_radius']:.6f}**: the loop is "
             f"**{'stable' if r['stable'] else 'UNSTABLE'}**"
             + (f", settling (2 %) in {f(r['settling_time_s'])} s." if r["stable"] else "."), "",
             *md_table(("pole z", "s = ln z / Δt (1/s)", "damping", "ω_n (rad/s)"),
                       [(f"{z[0]:.6f} {z[1]:+.6f}j", f"{sv[0]:.4g} {sv[1]:+.4g}j", f(zeta, 3), f(wn))
                        for z, sv, zeta, wn in zip(r["poles"], r["poles_s"], r["damping"],
                                                   r["natural_frequency_rad_s"], strict=True)]), ""]
    rows = []
    for m in r["margins"]:
        gm = "∞" if m["gain_margin"] is None else f"{m['gain_margin']:.3g} ({m['gain_margin_db']:.1f} dB)"
        pm = "none (no gain crossover)" if m["phase_margin_deg"] is None else f"{f(m['phase_margin_deg'], 3)}°"
        rows.append((f"L{m['axis']}", gm, pm, f(m["stability_margin"], 3)))
    lines += md_table(("loop", "gain margin", "phase margin", "stability margin"), rows)
    ng = r["noise_gains"]
    lines += ["", f"Sensor noise σ_q = {f(ng['sigma_q'])}, σ_q̇ = {f(ng['sigma_qd'])} (white, per tick): "
              + (f"torque RMS {f(ng['torque_rms'])}, task error RMS {f(ng['error_rms_m'])} m."
                 if ng.get("stable") else "no stationary value (the loop is unstable).")]
    if "paper_condition" in r:
        pc = r["paper_condition"]
        eq = r["classical_equivalent"]
        lines += ["", "## MTJ", "",
                  f"Largest stable constant k at these gains and Δt: **k_boundary = {r['k_boundary']:.6f}** "
                  f"(the scenario's regulating factor linearised at e = 0 is k = {r['k']:g}).",
                  f"The paper's sufficient condition {pc['statement']}: value {f(pc['value'])}, "
                  f"{'holds' if pc['holds'] else 'does not hold'}; "
                  + ("and the sampled loop is stable." if r["stable"] else
                     "**yet the sampled loop is unstable: the condition does not guarantee stability**."),
                  "", "With k = 1 the law is a discrete integrator of the PD force, F_n = Σ (Kp e + Kd ė): in "
                  "classical terms a PID on the task error with K_P ≈ Kd/Δt + Kp/2 = "
                  f"{f(eq['proportional'])}, K_I = Kp/Δt = {f(eq['integral'])} and only "
                  f"K_D ≈ Kd/2 = {f(eq['derivative'])} of damping, which the hold's half-tick lag "
                  "eats: hence ρ ≈ 1 + Δt·Kp/(2Kd) on a pure mass."]
    if "checks" in r:
        c = r["checks"]
        p = c["perturbation"]
        lines += ["", "## Checked against the nonlinear co-simulation", "",
                  f"- Small perturbation ({p['perturbation']:g} on every coordinate, {p['duration_s']:.1f} s, ideal "
                  f"channel): measured rate of |e| {p['measured_rate_per_s']:.4g} 1/s against the dominant pole's "
                  f"{p['predicted_rate_per_s']:.4g} 1/s: difference {f(p['relative_difference'], 2)} "
                  f"({'within' if p['within_10_percent'] else 'NOT within'} 10 %)."]
        n = c["noise"]
        if "skipped" in n:
            lines.append(f"- Noise: {n['skipped']}.")
        else:
            lines.append(f"- Noise (30 s at rest): torque RMS measured {f(n['measured_torque_rms'])} "
                         f"against predicted {f(n['predicted_torque_rms'])}: difference "
                         f"{f(n['relative_difference'], 2)} "
                         f"({'within' if n['within_15_percent'] else 'NOT within'} 15 %).")
        plots = [*plots, "check_perturbation.png"]
    return lines + figure_lines([(p, p) for p in plots], "## Plots")


def main(args) -> Outcome:
    """``mtjsim analyze SCENARIO``."""
    import sys

    from mtjsim.engine.outdir import staged
    from mtjsim.engine.plan import load_scenario
    from mtjsim.studies.registry import default_out

    s = load_scenario(args.scenario, args.set)
    for w in s.warnings:
        print(f"mtjsim: warning: {w}", file=sys.stderr)
    out = Path(args.out) if args.out else default_out(args.scenario, "-analysis")
    with staged(out) as tmp:
        r = analyse(s, tmp, delay=True if args.delay else None, check=not args.no_check, progress=True,
                    bus_timing=True if args.bus_timing else None)
    for failed in r.get("checks_failed", []):
        print(f"mtjsim: warning: the linear model and the co-simulation disagree: {failed}", file=sys.stderr)
    verdict = "stable" if r["stable"] else "UNSTABLE"
    extra = f", k_boundary {r['k_boundary']:.6f}" if "k_boundary" in r else ""
    return Outcome(notes=[f"{out}: {r['law']} at dt = {r['dt'] * 1e3:g} ms: spectral radius "
                          f"{r['spectral_radius']:.6f} ({verdict}){extra}"])
