"""What a run of Example 2 shows: the figures every claim is computed from (a pure function of one run's
ticks), saturation per actuator, cond(J) along the run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.capture import EE1
from mtjsim.engine.plan import make_reference, plant_spec, truth_model
from mtjsim.engine.results import read_ticks
from mtjsim.studies.paper_example2.cases import COND_EVERY, JOINTS, THRUSTERS, TORQUES

# The switch's transient is measured over the first half of the reach after t_s (the quintic's acceleration:
# the arms start moving and the task switches from joints to end effectors); a peak later in the capture is not
# the switch's.
SWITCH_WINDOW_FRACTION = 0.5


def _segment_max(values: np.ndarray, t: np.ndarray, lo: float, hi: float) -> float | None:
    sel = (t >= lo) & (t < hi)
    return float(values[sel].max()) if sel.any() else None


def _segment_argmax(values: np.ndarray, t: np.ndarray, lo: float, hi: float) -> tuple[float, float] | None:
    """(the largest value in [lo, hi), its time)."""
    sel = np.flatnonzero((t >= lo) & (t < hi))
    if not sel.size:
        return None
    i = sel[np.argmax(values[sel])]
    return float(values[i]), float(t[i])


def _segment_mean(values: np.ndarray, t: np.ndarray, lo: float, hi: float) -> float | None:
    sel = (t >= lo) & (t < hi)
    return float(values[sel].mean()) if sel.any() else None


def saturation(cmd: np.ndarray, applied: np.ndarray, limit: np.ndarray, t: np.ndarray, t_switch: float) -> dict:
    """Per actuator: ticks whose command was beyond the limit (saturated: the applied value clipped to it;
    in a run without limits, what the real actuators could not have done) and their fraction of the run, the
    first such time, the peak command (which the command frames' range caps), the peak applied force (what
    the actuator gave: at most its limit), and the peak command from the switch on; ``fraction``: the ticks
    with any of the group beyond its limit."""
    over = np.abs(cmd) > limit
    first = [float(t[np.argmax(col)]) if col.any() else None for col in over.T]
    after = t >= t_switch
    return {"ticks": over.sum(axis=0).tolist(), "fraction_per_axis": over.mean(axis=0).tolist(), "first_t": first,
            "peak_cmd": np.abs(cmd).max(axis=0).tolist(), "peak_applied": np.abs(applied).max(axis=0).tolist(),
            "peak_cmd_after_switch": np.abs(cmd[after]).max(axis=0).tolist() if after.any() else None,
            "fraction": float(over.any(axis=1).mean())}


def manoeuvre(s, duration: float) -> dict:
    """The keyword arguments of :func:`metrics` for scenario `s`'s manoeuvre read over `duration` s: the switch
    (its reference's t_s), the reach's length, the end of the base's acceleration (half its move), the limits."""
    return {"t_switch": make_reference(s).t_switch, "reach_time": s.trajectory.reach_time,
            "accel_end": 0.5 * s.trajectory.base_move_time, "limits": np.array(s.actuators.tau_max),
            "duration": duration}


def metrics(ticks: dict, *, t_switch: float, reach_time: float, accel_end: float, limits: np.ndarray,
            duration: float, cond: np.ndarray | None = None) -> dict:
    """The figures every claim is computed from (a pure function of one run's ticks)."""
    t = ticks["t"]
    e1 = np.column_stack([ticks[f"e[{i}]"] for i in range(EE1.start + 1, EE1.stop + 1)])
    err = np.linalg.norm(e1, axis=1)
    cmd = np.column_stack([ticks[f"tau_cmd[{i}]"] for i in range(1, 15)])
    applied = np.column_stack([ticks[f"tau[{i}]"] for i in range(1, 15)])
    window = _segment_argmax(err, t, t_switch, t_switch + SWITCH_WINDOW_FRACTION * reach_time)
    k_base = np.column_stack([ticks[f"k[{i}]"] for i in (1, 2, 3)]).mean(axis=1)
    base_err = np.linalg.norm(np.column_stack([ticks[f"e[{i}]"] for i in (1, 2, 3)]), axis=1)
    out = {
        "ee1_rms_m": float(np.sqrt(np.mean(err**2))),
        "ee1_max_m": float(err.max()),
        "ee1_max_accelerating_m": _segment_max(err, t, 0.0, accel_end),
        "ee1_max_before_switch_m": _segment_max(err, t, accel_end, t_switch),
        "ee1_max_just_before_switch_m": _segment_max(err, t, t_switch - 5.0, t_switch),
        "ee1_peak_after_switch_m": _segment_max(err, t, t_switch, t_switch + reach_time + 5.0),
        "ee1_peak_switch_window_m": None if window is None else window[0],
        "ee1_peak_switch_window_t": None if window is None else window[1],
        "switch_window_s": [t_switch, t_switch + SWITCH_WINDOW_FRACTION * reach_time],
        "ee1_final_m": _segment_mean(err, t, duration - 2.0, duration + 1.0),
        "thrusters": saturation(cmd[:, THRUSTERS], applied[:, THRUSTERS], limits[THRUSTERS], t, t_switch),
        "torques": saturation(cmd[:, TORQUES], applied[:, TORQUES], limits[TORQUES], t, t_switch),
        "joints": saturation(cmd[:, JOINTS], applied[:, JOINTS], limits[JOINTS], t, t_switch),
        "k_base_first_10s": _segment_mean(k_base, t, 0.0, 10.0),
        "k_base_last_10s": _segment_mean(k_base, t, duration - 10.0, duration + 1.0),
        "base_err_first_10s_m": _segment_mean(base_err, t, 0.0, 10.0),
        "base_err_last_10s_m": _segment_mean(base_err, t, duration - 10.0, duration + 1.0),
        "base_err_max_m": float(base_err.max()),
        "t_switch": t_switch,
        "duration": duration,
    }
    if cond is not None:
        out["cond_J_max"] = float(cond.max())
    return out


def cond_along(s, folder: Path) -> np.ndarray:
    spec = plant_spec(s, build=False)
    model = truth_model(s, spec)
    t = read_ticks(folder / "ticks.csv")
    q = np.column_stack([t[f"q[{i}]"] for i in range(1, spec.nq + 1)])
    qd = np.zeros(spec.nv)
    return np.array([np.linalg.cond(model.evaluate(q[n], qd).J) for n in range(0, len(q), COND_EVERY)])
