"""The linear analysis of a sweep's points and its agreement with their runs.

Each point's scenario is analysed with ``mtjsim analyze``'s model (the plant linearised at the initial
configuration at rest, sampled at dt, closed with the law): its spectral radius ρ goes into the results
table, and in a block with ``compare_analysis`` a verdict compares it with the run's error growth:
``agree``, ``disagree``, or ``marginal`` when the analysis or the run puts the envelope's change over the
run below a factor :data:`MARGINAL_FACTOR` (too close to ρ = 1 for the run to tell). The curves the
figures draw over a block (the k boundary, the ρ = 1 contour) are computed here too.
"""

from __future__ import annotations

import math

import numpy as np

from controller import analysis as an
from mtjsim.engine import plan as assembly
from mtjsim.engine.scenario import Scenario
from mtjsim.studies.sweep_spec import Sweep

MARGINAL_FACTOR = 2.0
VERDICTS = ("agree", "disagree", "marginal")


class Linearisation:
    """The linear analysis of points (the plant's linearisation cached by what it depends on)."""

    def __init__(self) -> None:
        self._cache: dict = {}

    def parts(self, s: Scenario):
        from mtjsim.studies.analyze import linearise, operating_point

        key = (s.plant.fmu, s.plant.model, tuple(s.plant.q0), s.controller.model, s.controller.model_error,
               s.controller.site, tuple(s.controller.task_axes))
        if key not in self._cache:
            spec = assembly.plant_spec(s, build=False)
            minv, m_hat, _, _ = linearise(s, spec, operating_point(s, spec))
            self._cache[key] = (minv, m_hat)
        return self._cache[key]

    def form(self, s: Scenario):
        from mtjsim.studies.analyze import linear_law

        minv, m_hat = self.parts(s)
        return minv, linear_law(s, m_hat)

    @staticmethod
    def delay(s: Scenario) -> bool:
        return s.timing.mode == "realtime" and s.timing.rt_wait == 0

    def rho(self, s: Scenario) -> float | None:
        try:
            minv, law = self.form(s)
        except Exception:  # a law without a linear form, a plant the analysis cannot read
            return None
        return an.loop_spectral_radius(minv, law, s.timing.dt, self.delay(s))


def verdict(rho: float | None, growth: float | None, span: int | None) -> str | None:
    """agree | disagree | marginal, for a run perturbed from rest against the analysis' ρ."""
    if rho is None or growth is None or not span:
        return None
    limit = math.log(MARGINAL_FACTOR)
    if rho > 0 and abs(math.log(rho)) * span < limit:
        return "marginal"
    if math.isfinite(growth) and growth > 0 and abs(math.log(growth)) * span < limit:
        return "marginal"
    return "agree" if (rho < 1) == (growth < 1) else "disagree"


def agreement(rows: list[dict]) -> dict:
    """How a block's verdicts fall: ``agree``, ``disagree``, ``marginal`` and ``undecided`` (no run or no
    analysis) counted, and the points that disagree."""
    verdicts = [r.get("verdict") for r in rows]
    counts = {v: verdicts.count(v) for v in VERDICTS}
    counts["undecided"] = sum(v is None for v in verdicts)
    return {"verdicts": counts, "disagreements": [r["point"] for r in rows if r.get("verdict") == "disagree"]}


def base_form(sweep: Sweep, block: str, lin: Linearisation):
    """The block's first point's scenario, its task-space inverse inertia and its law's linear form."""
    for p in sweep.points:
        if p.block == block and p.scenario is not None:
            minv, law = lin.form(p.scenario)
            return p.scenario, minv, law
    raise ValueError(f"block {block!r} has no point with a scenario")


def k_boundary_curve(sweep: Sweep, block: str, lin: Linearisation, ratios: np.ndarray) -> np.ndarray:
    """The largest stable constant k over Δt·Kp/Kd = `ratios` (at the block's Kd)."""
    s, minv, law = base_form(sweep, block, lin)
    dt, kd = s.timing.dt, np.array(s.controller.kd, dtype=float)
    delay = lin.delay(s)
    return np.array([an.k_boundary_fast(minv, law.replace(kp=r * kd / dt, kd=kd, k=1.0), dt, delay) for r in ratios])


def rho_map(sweep: Sweep, block: str, lin: Linearisation, kds: np.ndarray, kps: np.ndarray):
    """ρ over (Kp rows, Kd columns) at the block's law (its k for MTJ); and that k (None: no memory)."""
    s, minv, law = base_form(sweep, block, lin)
    n = len(s.controller.kp)
    rho = np.array([[an.loop_spectral_radius(minv, law.replace(kp=np.full(n, kp), kd=np.full(n, kd)), s.timing.dt,
                                             lin.delay(s)) for kd in kds] for kp in kps])
    return rho, law.k
