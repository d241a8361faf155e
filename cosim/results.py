"""What a run produces: the per-tick log (``ticks.csv``) and its summary (``summary.json``).

Row n of ticks.csv is tick n: the true plant state at t_n = n·dt, the sample the controller used,
the task-space position (from the true state through the plant's kinematics), the reference and the
error e = x_des − x, the command computed from the sample and the torque applied (after saturation)
over [t_n, t_n + dt), the MTJ regulating factor and cmd_age (ticks since the last valid command).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.nodelog import ColumnLog, read_columns

# The contract keys of summary.json whose value is a bus figure: 0 for the in-process loop.
BUS_KEYS = ("frames_tx", "frames_rx", "frames_logged", "e2e_rejected", "deadline_misses", "bus_load")


class TickLog(ColumnLog):
    """The run's ticks.csv columns (DESIGN.md's contract), one row per tick."""

    def __init__(self, ticks: int, nq: int, nv: int, ntask: int, dt: float):
        super().__init__(ticks, {"t": 0, "q": nq, "qd": nv, "q_meas": nq, "qd_meas": nv, "x": ntask, "x_des": ntask,
                                 "e": ntask, "tau_cmd": nv, "tau": nv, "k": ntask, "cmd_age": 0}, ints=("cmd_age",))
        self.ticks, self.nq, self.nv, self.ntask, self.dt = ticks, nq, nv, ntask, dt
        self.final_qd: np.ndarray | None = None  # q̇ at t_N, after the last step (for the energy integral)

    def write_csv(self, path: Path) -> None:
        self.write(path)


def read_ticks(path: Path) -> dict[str, np.ndarray]:
    """ticks.csv back as {column: array}."""
    return read_columns(path)


def summarize(log: TickLog, *, law: str, t_settle: float, wall_s: float, partial: bool = False,
              has_k: bool = False, bus: dict[str, float] | None = None, extra: dict | None = None) -> dict:
    """summary.json: the contract keys (DESIGN.md) and a few more."""
    n, d = log.rows, log.data
    t = d["t"][:n]
    err = np.linalg.norm(d["e"][:n], axis=1)
    steady = err[t >= t_settle]
    tau, qd = d["tau"][:n], d["qd"][:n]
    # ∫ Σ|τᵢ q̇ᵢ| dt with τ held over each tick: trapezoid of |τ_n q̇(t)| between t_n and t_n+1
    energy = 0.0
    if n:
        after = log.final_qd if log.final_qd is not None else qd[-1]  # a partial run: the last sample
        qd_next = np.vstack([qd[1:], after[None, :]])
        energy = float(np.sum(0.5 * log.dt * (np.abs(tau * qd) + np.abs(tau * qd_next))))
    k = d["k"][:n]
    summary = {
        "law": law,
        "ticks": n,
        "sim_s": n * log.dt,
        "wall_s": wall_s,
        "rms_error_m": float(np.sqrt(np.mean(err**2))) if n else None,
        "max_error_m": float(err.max()) if n else None,
        "final_error_m": float(err[-1]) if n else None,
        "rms_error_steady_m": float(np.sqrt(np.mean(steady**2))) if steady.size else None,
        "t_settle": t_settle,
        "energy_J": energy,
        "peak_tau": np.abs(tau).max(axis=0).tolist() if n else [],
        "peak_tau_cmd": np.abs(d["tau_cmd"][:n]).max(axis=0).tolist() if n else [],
        "k_min": float(k[1:].min()) if n > 1 and has_k else None,
        "k_mean": float(k[1:].mean()) if n > 1 and has_k else None,
        "dt": log.dt,
        "partial": partial,
    }
    summary.update({key: 0 for key in BUS_KEYS})
    summary.update(bus or {})
    summary.update(extra or {})
    return summary


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(summary, indent=2) + "\n")


def fill_task_columns(log: TickLog, truth, trajectory) -> None:
    """x from the true state through the plant's kinematics, x_des from the trajectory at t_n, e = x_des − x
    (for an attitude or angle block of the task, its minimal error: ``truth.task_error``).

    Computed after the run, the same way for every path, so that the in-process loop and the CAN
    co-simulation give the same numbers from the same states.
    """
    d = log.data
    for n in range(log.rows):
        ev = truth.evaluate(d["q"][n], d["qd"][n])
        x_des = trajectory.sample(d["t"][n]).x
        d["x"][n], d["x_des"][n], d["e"][n] = ev.x, x_des, ev.error(x_des)


@dataclass
class RunResult:
    """What a run gave, completed or not: its summary (``summary.json``), its log, where it was written,
    and why it did not complete (``failure``; None for a completed run)."""

    summary: dict
    log: TickLog
    out: Path
    failure: str | None = None
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        return self.failure is None

    @property
    def completed_s(self) -> float:
        """Simulated seconds completed."""
        return self.log.rows * self.log.dt
