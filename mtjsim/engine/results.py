"""What a run produces: the per-tick log (``ticks.csv``) and its summary (``summary.json``).

Row n of ticks.csv is tick n: the true plant state at t_n = n·dt, the sample the controller used,
the task-space position (from the true state through the plant's kinematics), the reference and the
error e = x_des − x, the command computed from the sample and the torque applied (after saturation)
over [t_n, t_n + dt), the MTJ regulating factor and cmd_age (ticks since the last valid command).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bridge.nodelog import ColumnLog, read_columns
from bridge.wiretime import TIMELINE

if TYPE_CHECKING:
    import pandas as pd

# The contract keys of summary.json whose value is a bus figure: 0 for the in-process loop.
BUS_KEYS = ("frames_tx", "frames_rx", "frames_logged", "e2e_rejected", "deadline_misses", "bus_load")



class TickLog(ColumnLog):
    """The run's ticks.csv columns (the contract in docs/architecture.md), one row per tick."""

    def __init__(self, ticks: int, nq: int, nv: int, ntask: int, dt: float, timeline: bool = False):
        columns = {"t": 0, "q": nq, "qd": nv, "q_meas": nq, "qd_meas": nv, "x": ntask, "x_des": ntask,
                   "e": ntask, "tau_cmd": nv, "tau": nv, "k": ntask, "cmd_age": 0}
        if timeline:  # bus.timing = wire: when the tick's sensor set and command set arrived, s after t_n
            columns.update(TIMELINE)
        super().__init__(ticks, columns, ints=("cmd_age",))
        self.ticks, self.nq, self.nv, self.ntask, self.dt = ticks, nq, nv, ntask, dt
        self.final_qd: np.ndarray | None = None  # q̇ at t_N, after the last step (for the energy integral)
        # timing.control = continuous: the law ran several times a row; the engine integrates the energy and
        # takes the peaks at its own step: energy_J, peak_tau, peak_tau_cmd, and per row energy_at_rows (the
        # energy from 0 to t_n, rows + 1 values) and peak_tau_rows (the largest |τ| over each tick)
        self.fine: dict | None = None

    def write_csv(self, path: Path, units: dict[str, str] | None = None) -> None:
        """ticks.csv, and beside it ``ticks.units.json``: every column's unit (and what it is)."""
        self.write(path)
        if units is not None:
            path.with_suffix(".units.json").write_text(json.dumps(units, indent=1, ensure_ascii=False) + "\n")


def column_units(log: TickLog, units_q, units_qd, units_tau) -> dict[str, str]:
    """The unit of each ticks.csv column (from the plant's model description)."""
    task = "m"
    out = {"t": "s"}
    groups = {"q": units_q, "qd": units_qd, "q_meas": units_q, "qd_meas": units_qd, "x": [task] * log.ntask,
              "x_des": [task] * log.ntask, "e": [task] * log.ntask, "tau_cmd": units_tau, "tau": units_tau,
              "k": ["1"] * log.ntask}
    for name, units in groups.items():
        for i, u in enumerate(units):
            out[f"{name}[{i + 1}]"] = u or "1"
    out["cmd_age"] = "ticks"
    for name in TIMELINE:
        if name in log.data:
            out[name] = "s"
    return out


def read_ticks(path: Path) -> dict[str, np.ndarray]:
    """ticks.csv back as {column: array}."""
    return read_columns(path)


def summarize(log: TickLog, *, law: str, t_settle: float, wall_s: float, partial: bool = False,
              has_k: bool = False, bus: dict[str, float] | None = None, extra: dict | None = None) -> dict:
    """summary.json: the contract keys (docs/architecture.md) and a few more."""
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
        power = 0.5 * (np.abs(tau * qd) + np.abs(tau * qd_next))
        if "command_at" in d:  # bus.timing = wire: the tick before's torque until the command landed
            landed = np.clip(np.nan_to_num(d["command_at"][:n], nan=0.0) / log.dt, 0.0, 1.0)[:, None]
            before = np.vstack([np.zeros((1, tau.shape[1])), tau[:-1]])
            power = landed * 0.5 * (np.abs(before * qd) + np.abs(before * qd_next)) + (1 - landed) * power
        energy = float(np.sum(log.dt * power))
    peak_tau = np.abs(tau).max(axis=0).tolist() if n else []
    peak_tau_cmd = np.abs(d["tau_cmd"][:n]).max(axis=0).tolist() if n else []
    if log.fine is not None:  # integrated and taken at the law's own step, finer than the rows
        energy, peak_tau, peak_tau_cmd = log.fine["energy_J"], log.fine["peak_tau"], log.fine["peak_tau_cmd"]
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
        "peak_tau": peak_tau,
        "peak_tau_cmd": peak_tau_cmd,
        "k_min": float(k[1:].min()) if n > 1 and has_k else None,
        "k_mean": float(k[1:].mean()) if n > 1 and has_k else None,
        "dt": log.dt,
        "partial": partial,
    }
    summary.update({key: 0 for key in BUS_KEYS})
    summary.update(bus or {})
    summary.update(extra or {})
    return summary


def energy_at_rows(log: TickLog) -> np.ndarray:
    """∫₀^{t_n} Σ|τᵢ q̇ᵢ| dt for every row n, and the whole run's last (rows + 1 values): the engine's own
    when it integrated finer than the rows, else the trapezoid rule of :func:`summarize`, τ held over each tick."""
    n, d = log.rows, log.data
    if log.fine is not None:
        return log.fine["energy_at_rows"][: n + 1]
    if not n:
        return np.zeros(1)
    tau, qd = d["tau"][:n], d["qd"][:n]
    after = log.final_qd if log.final_qd is not None else qd[-1]
    qd_next = np.vstack([qd[1:], after[None, :]])
    per_tick = np.sum(0.5 * log.dt * (np.abs(tau * qd) + np.abs(tau * qd_next)), axis=1)
    return np.concatenate([[0.0], np.cumsum(per_tick)])


def peaks_at_rows(log: TickLog) -> np.ndarray:
    """The largest |τᵢ| applied over each tick (rows × nv): the engine's own when it stepped finer."""
    if log.fine is not None:
        return log.fine["peak_tau_rows"][: log.rows]
    return np.abs(log.data["tau"][: log.rows])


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
        x, x_des = truth.position(d["q"][n]), trajectory.sample(d["t"][n]).x
        d["x"][n], d["x_des"][n], d["e"][n] = x, x_des, truth.task_error(x_des, x)


@dataclass
class RunResult:
    """What a run gave, completed or not: its summary (``summary.json``), its log, where it was written,
    and why it did not complete (``failure``; None for a completed run); :attr:`ticks`, ticks.csv as a
    pandas DataFrame. `keep` holds what must live as long as the result (the API's temporary folder)."""

    summary: dict
    log: TickLog
    out: Path
    failure: str | None = None
    interrupted: bool = False
    keep: Any = field(default=None, repr=False, compare=False)
    _ticks: Any = field(default=None, init=False, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return self.failure is None

    @property
    def ticks(self) -> pd.DataFrame:
        """ticks.csv as written (its columns, in order), read once."""
        if self._ticks is None:
            import pandas as pd

            self._ticks = pd.read_csv(self.out / "ticks.csv")
        return self._ticks

    @property
    def completed_s(self) -> float:
        """Simulated seconds completed."""
        return self.log.rows * self.log.dt
