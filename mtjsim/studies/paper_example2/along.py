"""The linear analysis along the manoeuvre: each law's sampled loop linearised every 0.5 s along the planned
path (the arms moving after the switch included), not only at its start.

The configurations are those of the reference run (:func:`mtjsim.studies.paper_example2.evidence.reference_run`:
computed torque with the exact model on an ideal channel, no limits, which follows the plan to 0.1 mm),
read every :data:`EVERY` seconds. At each one the loop is linearised at rest, as at the start
(``controller/analysis.py``: the Coriolis terms are quadratic in q̇ and vanish to first order; the
reference run's rates are at most 0.070 m/s and 0.024 rad/s of the base and 0.038 rad/s at a joint, against
loop bandwidths of Kp/Kd = 0.5 s⁻¹ and more), and sampled at the reading's dt:
its spectral radius, its dominant mode (rate, frequency, the task axis that carries it) and, for MTJ, the
constant-k boundary.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from controller import analysis as an
from mtjsim.engine import plan as assembly
from mtjsim.engine.results import read_ticks
from mtjsim.studies.analyze import linearise_models
from mtjsim.studies.kit import CaseRunner
from mtjsim.studies.paper_example2.cases import scenario

EVERY = 0.5  # s between analysed points


def axis_names(s) -> list[str]:
    """The task's axes as the report names them: ``position base x``, …, ``angle ee1 arm1_link1 y``."""
    from controller.task import parse

    names = []
    for block in parse(s.controller.task):
        names += [block.text] if block.dim == 1 else [f"{block.text} {'xyz'[i]}" for i in range(block.dim)]
    return names


def states_from(ticks: Path, every: float = EVERY) -> tuple[np.ndarray, np.ndarray]:
    """(times, configurations) of a run's ticks.csv, every `every` seconds from t = 0."""
    t = read_ticks(ticks)
    n = len([k for k in t if k.startswith("q[")])
    q = np.column_stack([t[f"q[{i}]"] for i in range(1, n + 1)])
    step = max(1, round(every / float(t["t"][1] - t["t"][0]))) if len(t["t"]) > 1 else 1
    rows = np.arange(0, len(t["t"]), step)
    return np.asarray(t["t"])[rows], q[rows]


def reference_states(every: float = EVERY, duration: float | None = None, out: Path | None = None,
                     runner: CaseRunner | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The configurations along the planned manoeuvre (times, q rows): the reference run into `out` (a
    temporary folder if None), read every `every` s."""
    import tempfile

    from mtjsim.studies.paper_example2.evidence import reference_run

    duration = duration or scenario().timing.duration
    runner = runner or CaseRunner("mtjsim paper example2")
    if out is not None:
        reference_run(Path(out), duration, runner)
        return states_from(Path(out) / "ticks.csv", every)
    with tempfile.TemporaryDirectory(prefix="mtjsim-reference-") as tmp:
        reference_run(Path(tmp) / "run", duration, runner)
        return states_from(Path(tmp) / "run" / "ticks.csv", every)


def along(sets: Sequence[str], dt: float, times: Sequence[float], qs: np.ndarray, *,
          k_boundary: bool | None = None) -> list[dict]:
    """One law (`sets`: its --set lines on example2.toml) sampled at `dt`, at each configuration: ``t``,
    ``spectral_radius``, ``dominant`` (:class:`controller.analysis.DominantMode` as a dict, with the axis's
    name) and, for a law with a memory (MTJ) unless `k_boundary` is False, ``k_boundary``."""
    s = scenario(("engine=inproc", *sets, f"timing.dt={dt}"))
    spec = assembly.plant_spec(s, build=False)
    truth, model = assembly.truth_model(s, spec), assembly.controller_model(s, spec)
    law = assembly.make_law(s, spec)
    names = axis_names(s)
    out = []
    for t, q in zip(times, qs, strict=True):
        minv, m_hat, _, _ = linearise_models(truth, model, np.asarray(q, dtype=float))
        lin = law.linear_form(m_hat)
        mode = an.dominant_mode(minv, lin, dt)
        row = {"t": float(t), "spectral_radius": mode.radius,
               "dominant": {**mode.as_dict(), "axis_name": names[mode.axis] if mode.axis < len(names) else None}}
        if lin.k is not None and k_boundary is not False:
            row["k_boundary"] = an.k_boundary_fast(minv, lin, dt)
        out.append(row)
    return out


def along_laws(cases: Mapping[str, Sequence[str]], dts: Sequence[float], times, qs) -> dict:
    """Every law of `cases` at every dt: {"10ms": {law: rows}}."""
    return {f"{dt * 1e3:g}ms": {law: along(sets, dt, times, qs) for law, sets in cases.items()} for dt in dts}


def summary(rows: Sequence[dict], t_switch: float) -> dict:
    """A law's figures along the manoeuvre: the largest spectral radius before and from the switch, when, and
    the axis of its dominant mode there; whether the loop is stable at every analysed point."""
    out: dict = {"points": len(rows), "stable_everywhere": all(r["spectral_radius"] < 1 for r in rows)}
    for name, part in (("before_switch", [r for r in rows if r["t"] < t_switch]),
                       ("from_switch", [r for r in rows if r["t"] >= t_switch])):
        if not part:
            out[name] = None
            continue
        worst = max(part, key=lambda r: r["spectral_radius"])
        out[name] = {"max_spectral_radius": worst["spectral_radius"], "min_spectral_radius":
                     min(r["spectral_radius"] for r in part), "at_t": worst["t"],
                     "axis": worst["dominant"]["axis_name"], "rate_per_s": worst["dominant"]["rate_per_s"],
                     "frequency_hz": worst["dominant"]["frequency_hz"]}
        if "k_boundary" in worst:
            kb = [r["k_boundary"] for r in part if r.get("k_boundary") is not None]
            out[name]["min_k_boundary"] = float(np.nanmin(kb)) if kb and not np.all(np.isnan(kb)) else float("nan")
    return out
