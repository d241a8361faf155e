"""Example 1's evidence where a claim does not hold: the same cases at dt = 1 ms in the in-process loop,
MTJ with smaller regulating thresholds, the linear analysis of each case at 10 ms, and a noise study."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller import analysis as an
from mtjsim.engine.plan import load_scenario, plant_spec
from mtjsim.engine.results import read_ticks
from mtjsim.studies.analyze import linear_law, linearise, operating_point
from mtjsim.studies.kit import CaseRunner, pick
from mtjsim.studies.paper_example1 import cases as cs
from mtjsim.studies.paper_example1 import readings as rd

SHORT = ("rms_error_m", "rms_error_steady_m", "max_error_m", "energy_J", "peak_tau", "k_min", "partial",
         "cmd_clipped_ticks")
THRESHOLDS = (10.0, 1.0)  # e_max = ė_max of the MTJ evidence runs


def high_frequency_rms(tau: np.ndarray, dt: float, cutoff_hz: float) -> list[float]:
    """RMS of each torque above `cutoff_hz` (the power of its spectrum beyond the cut-off)."""
    out = []
    for column in tau.T:
        x = column - column.mean()
        spectrum = np.fft.rfft(x)
        freq = np.fft.rfftfreq(len(x), dt)
        keep = freq > cutoff_hz
        power = 2 * np.sum(np.abs(spectrum[keep]) ** 2) / len(x) ** 2
        out.append(float(np.sqrt(power)))
    return out


def evidence(out: Path, duration: float, workers: int, runner: CaseRunner) -> dict:
    """dt = 1 ms runs of every case and MTJ at smaller thresholds (in-process, in parallel), and the linear
    analysis of every case at 10 ms."""
    ev: dict = {"dt_1ms": {}, "thresholds": {}, "linear": {}}
    jobs = [rd.Job(str(out / "evidence" / "dt1ms" / fig / law), ("engine=inproc", *sets, "timing.dt=0.001"),
                   duration) for fig, laws in cs.CASES.items() for law, sets in laws.items()]
    jobs += [rd.Job(str(out / "evidence" / f"thresholds{limit:g}"),
                    ("engine=inproc", *cs.CASES["fig4"]["mtj"], f"controller.e_max={limit}",
                     f"controller.edot_max={limit}"), duration) for limit in THRESHOLDS]
    done = iter(rd.pool_map(rd.run_job, jobs, workers, runner, "evidence"))
    for fig, laws in cs.CASES.items():
        ev["dt_1ms"][fig] = {law: pick(next(done), SHORT) for law in laws}
    for limit in THRESHOLDS:
        ev["thresholds"][f"e_max={limit:g}"] = pick(next(done), SHORT)
    for fig, laws in cs.CASES.items():
        ev["linear"][fig] = {}
        for law, sets in laws.items():
            s = load_scenario(cs.SCENARIO, ["engine=inproc", *sets])
            spec = plant_spec(s, build=False)
            minv, m_hat, _, _ = linearise(s, spec, operating_point(s, spec))
            lin = linear_law(s, m_hat)
            model = an.closed_loop(minv, lin, s.timing.dt)
            entry = {"spectral_radius": an.spectral_radius(model)}
            if lin.k is not None:
                entry["k_boundary"] = an.k_boundary(minv, lin, s.timing.dt)
            ev["linear"][fig][law] = entry
    return ev


def noise_study(out: Path, run_case, runner: CaseRunner) -> dict:
    """Fig. 4's cases clean and with sensor noise over the bus: the steady error and the torques' RMS above
    the cut-off. `run_case(key, folder, sets)`: the study's bus case."""
    study = {"sigma": {"q_rad": float(cs.NOISE[0].split("=")[1]), "qd_rad_s": float(cs.NOISE[1].split("=")[1])},
             "cutoff_hz": cs.CUTOFF_HZ, "laws": {}}
    runner.phase("noise study", 2 * len(cs.CASES["fig4"]))
    for law, sets in cs.CASES["fig4"].items():
        row = {}
        for which, extra in (("clean", ()), ("noisy", cs.NOISE)):
            folder = out / "noise" / f"{law}-{which}"
            s = run_case(f"noise/{law}-{which}", folder, (*sets, *extra, "noise.seed=3"))
            ticks = read_ticks(folder / "ticks.csv")
            tau = np.column_stack([ticks["tau[1]"], ticks["tau[2]"]])
            row[which] = {"rms_error_steady_m": s.get("rms_error_steady_m"),
                          "torque_rms_above_cutoff": high_frequency_rms(tau, s["dt"], cs.CUTOFF_HZ)}
        study["laws"][law] = row
    return study
