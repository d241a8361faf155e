"""Whether a continuous-time run has converged in its substep: the one tolerance, and the check a run makes.

``timing.control = "continuous"`` evaluates the law every ``timing.substep`` h; its figures are those of the
continuous-time law only if they no longer move as h shrinks. After such a run completes, the engine runs the
same plan once more at h/2 (in process, no plots, into ``convergence/h<h/2>ms/`` inside the run's folder) and
compares the energy, the RMS errors and the largest peak torque (:data:`RUN_FIGURES`) with :func:`agreement`;
summary.json gets the ``convergence`` block (:func:`check_substep`), and a run that has not converged is
degraded (:func:`reason`; ``--strict``: exit 1). ``timing.substep_check = false`` skips it (a caller that runs
its own ladder of substeps: the paper studies).

The tolerance is the one the studies' ladders use (:mod:`mtjsim.studies.kit.ladder`): two
substeps agree when the energy and the largest peak torque change by ≤ :data:`TOL_REL` and each RMS error by
≤ :data:`TOL_ERR_REL` or ≤ :data:`TOL_ERR_ABS` (the errors are millimetres).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mtjsim.engine.plan import RunPlan
    from mtjsim.engine.scenario import Scenario

TOL_REL = 0.01  # energy and largest peak torque: relative change
TOL_ERR_REL, TOL_ERR_ABS = 0.02, 1e-4  # an RMS error: relative change, or absolute (m)
PEAK = "peak"  # the largest of a summary's peak_tau
FOLDER = "convergence"  # the halved run's folder, inside the run's

# A figure → (relative, absolute) tolerance.
Tolerances = Mapping[str, tuple[float, float]]
# What the run's check compares: its energy, its RMS error over the run and over t ≥ metrics.t_settle, the peak.
RUN_FIGURES: Tolerances = {"energy_J": (TOL_REL, 0.0), "rms_error_m": (TOL_ERR_REL, TOL_ERR_ABS),
                           "rms_error_steady_m": (TOL_ERR_REL, TOL_ERR_ABS), PEAK: (TOL_REL, 0.0)}


def step_label(h: float) -> str:
    """A substep's folder name: ``h0.5ms``."""
    return f"h{h * 1e3:g}ms"


def figure(summary: Mapping, key: str) -> float | None:
    """One figure of a summary (:data:`PEAK`: the largest peak torque; a figure it lacks: None)."""
    if key == PEAK:
        peaks = summary.get("peak_tau")
        return float(max(peaks)) if peaks else None
    value = summary.get(key)
    return None if value is None else float(value)


def agreement(a: Mapping, b: Mapping, tolerances: Tolerances) -> dict[str, tuple[bool, float | None]]:
    """Per figure of `tolerances`: whether the summaries `a` (coarser) and `b` (finer) agree on it, and its change
    relative to `b`'s (absolute where `b`'s is 0). A figure neither measured (a run shorter than its window)
    agrees (change None); one that only one of them measured does not."""
    out: dict[str, tuple[bool, float | None]] = {}
    for key, (rel, absolute) in tolerances.items():
        x, y = figure(a, key), figure(b, key)
        if x is None or y is None:
            out[key] = (x is None and y is None, None)
            continue
        out[key] = (abs(y - x) <= max(rel * abs(y), absolute), abs(y - x) / abs(y) if y else abs(y - x))
    return out


def halved_scenario(s: Scenario) -> Scenario:
    """The scenario at half its law's step (timing.substep = step/2, the FMU's RK4 step min(plant.h, it)), with
    no check of its own; recorded among its overrides."""
    from mtjsim.engine.plan import law_timing

    half = law_timing(s).step / 2
    out = copy.deepcopy(s)
    out.timing.substep = half
    out.timing.substep_check = False
    out.overrides = [*s.overrides, f"timing.substep={half!r}", "timing.substep_check=false"]
    out.warnings = []
    return out


def check_substep(plan: RunPlan, summary: Mapping, out: Path, run: Callable[[RunPlan, Path], Mapping]) -> dict:
    """The ``convergence`` block of a continuous run's summary: `run(plan at h/2, folder)` gives the halved run's
    summary, written into ``out/convergence/h…/``. ``checked`` is false (with ``reason``) when the halved run
    cannot be made or did not complete; ``converged`` is then None."""
    from mtjsim.engine.plan import make_plan
    from mtjsim.engine.scenario import ScenarioError

    step = plan.law_timing.step
    block: dict = {"checked": False, "substep": step, "halved_substep": step / 2,
                   "folder": f"{FOLDER}/{step_label(step / 2)}", "converged": None,
                   "tolerance": {k: {"rel": rel, "abs": absolute} for k, (rel, absolute) in RUN_FIGURES.items()}}
    try:
        half = make_plan(halved_scenario(plan.scenario))
    except ScenarioError as exc:
        block["reason"] = f"the plan at half the substep cannot be made: {exc}"
        return block
    folder = out / block["folder"]
    folder.mkdir(parents=True)
    fine = run(half, folder)
    if fine.get("partial"):
        block["reason"] = f"the run at half the substep did not complete: {fine.get('failure')}"
        return block
    each = agreement(summary, fine, RUN_FIGURES)
    block.update(checked=True, converged=all(ok for ok, _ in each.values()),
                 at_substep={k: figure(summary, k) for k in RUN_FIGURES},
                 at_halved_substep={k: figure(fine, k) for k in RUN_FIGURES},
                 change={k: c for k, (_, c) in each.items()}, moved=[k for k, (ok, _) in each.items() if not ok])
    return block


_NAMES = {"energy_J": ("energy", "J", "{:.4g}"), "rms_error_m": ("RMS error", "m", "{:.4e}"),
          "rms_error_steady_m": ("steady RMS error", "m", "{:.4e}"), PEAK: ("largest peak torque", "", "{:.4g}")}


def figure_name(key: str) -> str:
    """A figure's name in words (``energy``, ``largest peak torque``; a study's own figure: its key)."""
    return _NAMES[key][0] if key in _NAMES else _OTHER_NAMES.get(key, key)


_OTHER_NAMES = {"rms_error_tracking_m": "tracking RMS error"}


def describe(block: Mapping, keys: Sequence[str] | None = None) -> str:
    """The block's figures in words, those that moved first (all of :data:`RUN_FIGURES`, or `keys`):
    ``energy 46.87 J at h = 1 ms, 38.27 J at h/2 = 0.5 ms (22.5 % change, tolerance 1 %); …``."""
    h, h2 = block["substep"] * 1e3, block["halved_substep"] * 1e3
    moved = list(block.get("moved", []))
    keys = list(keys) if keys is not None else moved + [k for k in RUN_FIGURES if k not in moved]
    parts = []
    for k in keys:
        name, unit, fmt = _NAMES[k]
        a, b, c = block["at_substep"][k], block["at_halved_substep"][k], block["change"][k]
        if a is None and b is None:
            continue
        tol = RUN_FIGURES[k]
        limit = f"{tol[0] * 100:g} %" + (f" or {tol[1]:g} {unit}" if tol[1] else "")
        parts.append(f"{name} {_show(a, fmt, unit)} at h = {h:g} ms, {_show(b, fmt, unit)} at h/2 = {h2:g} ms "
                     f"({'-' if c is None else f'{c * 100:.3g} %'} change, tolerance {limit})")
    return "; ".join(parts)


def _show(value: float | None, fmt: str, unit: str) -> str:
    return "-" if value is None else fmt.format(value) + (f" {unit}" if unit else "")


def reason(summary: Mapping) -> str | None:
    """Why a run is degraded by its substep check (None: it converged, or was not checked because it was not asked
    for)."""
    block = summary.get("convergence")
    if not block:
        return None
    if not block["checked"]:
        return f"its substep could not be checked ({block.get('reason')})"
    if block["converged"]:
        return None
    return (f"not converged in its substep (timing.substep {block['substep'] * 1e3:g} ms against "
            f"{block['halved_substep'] * 1e3:g} ms): {describe(block)}; give a smaller timing.substep")
