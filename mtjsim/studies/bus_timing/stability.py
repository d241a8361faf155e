"""The analysis side of the bus-timing study: a case's linearised, sampled loop with the wire's input delay.

The loop is :mod:`mtjsim.studies.analyze`'s (linearised at the scenario's initial configuration, at rest), the delay
:func:`mtjsim.studies.analyze.bus_latency`'s: when the command set of a tick at rest arrives on the modelled wire.
A layout whose tick's frames cannot fit the tick (their bound at worst-case stuffing ≥ dt: what the plan refuses)
has no steady latency — each tick's frames start later than the last's — and counts as not stable.

:func:`edge` finds where the loop loses stability over the classical bitrate: a scan on a log grid from
:data:`LOW` to :data:`HIGH` (ρ need not be monotonic in the delay: a delay can also move a loop into stability),
each change of the verdict between two neighbours bisected on log(bitrate).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from bridge.wiretime import Wire, WireModel
from controller import analysis as an
from controller.law import LinearForm
from mtjsim.engine import plan as assembly
from mtjsim.engine.scenario import Scenario
from mtjsim.studies.analyze import bus_latency, linear_law, linearise, operating_point

LOW, HIGH = 20e3, 10e6  # bit/s: the classical range scanned
GRID = 61  # scan points (quick: 25)
BISECT = 40  # bisections of log(bitrate) per edge


@dataclass
class Loop:
    """A case's loop at the scenario's operating point: what ρ at any delay needs."""

    scenario: Scenario
    minv: np.ndarray
    law: LinearForm
    q0: np.ndarray
    x0: np.ndarray  # the task position there
    nv: int
    dt: float
    compute: float
    frames: object  # the classical codec (the scan's frames)

    @classmethod
    def of(cls, s: Scenario) -> Loop:
        spec = assembly.plant_spec(s)
        q0 = operating_point(s, spec)
        minv, m_hat, _, x0 = linearise(s, spec, q0)
        classical = replace(s, bus=replace(s.bus, fd=False))
        return cls(s, minv, linear_law(s, m_hat), q0, np.asarray(x0), spec.nv, s.timing.dt, s.timing.compute,
                   assembly.codec(classical, spec))

    def rho(self, tau: float) -> float:
        return an.loop_spectral_radius(self.minv, self.law, self.dt, tau=tau)

    def ideal(self) -> float:
        """ρ on the ideal bus (the command acting from t_n)."""
        return self.rho(0.0)

    def at(self, s: Scenario) -> dict:
        """The layout of `s` (its bus keys): bus_latency's figures, the tick's frames' bound over dt (the bus load),
        whether they fit the tick, and ρ with the delay (None where they do not fit)."""
        spec = assembly.plant_spec(s, build=False)
        w = bus_latency(s, spec, self.q0)
        load = WireModel(assembly.codec(s, spec), assembly.bus_wire(s), s.timing.compute,
                         s.timing.dt).tick_bound() / s.timing.dt
        fits = load < 1.0
        return {**w, "bus_load": load, "fits": fits, "rho": self.rho(w["tau_s"]) if fits else None}

    def classical(self, bitrate: float) -> tuple[bool, float, float | None]:
        """(fits, τ, ρ) on classical CAN at `bitrate` (the scan: the frames of :meth:`at`, timed at that bitrate)."""
        model = WireModel(self.frames, Wire(float(bitrate)), self.compute, self.dt)
        fits = model.tick_bound() < self.dt
        _, tau, _ = model.land(0, self.q0, np.zeros(self.nv), np.zeros(self.nv))
        return fits, tau, (self.rho(tau) if fits else None)

    def fit_limit(self) -> float:
        """The classical bitrate at or below which a tick's frames cannot fit the tick (bit/s)."""
        return WireModel(self.frames, Wire(1.0), self.compute, self.dt).tick_bound() / self.dt


def _stable(loop: Loop, bitrate: float) -> bool:
    fits, _, rho = loop.classical(bitrate)
    return bool(fits and rho is not None and rho < 1.0)


def _bisect(loop: Loop, lo: float, hi: float, steps: int = BISECT) -> float:
    """The bitrate between lo and hi (verdicts differ at the two) where the verdict changes, on log(bitrate)."""
    at_lo = _stable(loop, lo)
    a, b = math.log(lo), math.log(hi)
    for _ in range(steps):
        mid = 0.5 * (a + b)
        if _stable(loop, math.exp(mid)) == at_lo:
            a = mid
        else:
            b = mid
    return math.exp(0.5 * (a + b))


def edge(loop: Loop, quick: bool = False, low: float = LOW, high: float = HIGH) -> dict:
    """Where the loop loses stability over the classical bitrate: the scan (bitrate, τ, fits, ρ), the stable
    intervals (bisected ends), and the verdict — ``loses`` (stable at `high`, not below ``bitrate``),
    ``stable_everywhere`` (stable on the whole range where the tick fits; ``bitrate``: the fit limit, None if it fits
    everywhere) or ``unstable_everywhere`` (not stable even at `high`)."""
    grid = np.geomspace(low, high, 25 if quick else GRID)
    limit = loop.fit_limit()
    if low < limit < high:  # the fit limit is an edge of its own: the grid brackets it closely
        grid = np.unique(np.concatenate([grid, [limit * (1 - 1e-9), limit * (1 + 1e-9)]]))
    scan: list[dict[str, Any]] = []
    for bitrate in grid:
        fits, tau, rho = loop.classical(bitrate)
        scan.append({"bitrate": float(bitrate), "tau_s": tau, "fits": fits, "rho": rho,
                     "stable": bool(fits and rho is not None and rho < 1)})
    edges = []
    for a, b in itertools.pairwise(scan):
        if a["stable"] != b["stable"]:
            at = limit if abs(math.log(a["bitrate"] / limit)) < 1e-6 else _bisect(loop, a["bitrate"], b["bitrate"])
            edges.append({"bitrate": at, "stable_above": b["stable"], "fit_limit": at == limit})
    intervals: list[list[float | None]] = []
    start = low if scan[0]["stable"] else None
    for e in edges:
        if e["stable_above"]:
            start = e["bitrate"]
        else:
            intervals.append([start, e["bitrate"]])
            start = None
    if start is not None:
        intervals.append([start, high])
    top = scan[-1]
    result = {"low": low, "high": high, "fit_limit_bitrate": limit, "scan": scan, "edges": edges,
              "stable_intervals": intervals, "rho_ideal": loop.ideal(), "rho_at_high": top["rho"]}
    if not top["stable"]:
        return {**result, "kind": "unstable_everywhere", "bitrate": None}
    lost = [e for e in edges if e["stable_above"]]  # going down in bitrate, the loop stops being stable there
    if not lost:
        return {**result, "kind": "stable_everywhere", "bitrate": None}
    last = lost[-1]  # the highest bitrate below which the loop is not stable
    if last["fit_limit"]:
        return {**result, "kind": "stable_everywhere", "bitrate": last["bitrate"]}
    return {**result, "kind": "loses", "bitrate": last["bitrate"]}


def edge_text(e: dict) -> str:
    """The verdict in words."""
    fit = f"{e['fit_limit_bitrate'] / 1e3:.4g} kbit/s"
    islands = [iv for iv in e["stable_intervals"] if iv[1] < e["high"]]
    within = ("; stable within " + ", ".join(f"{a / 1e3:.4g}–{b / 1e3:.4g} kbit/s" for a, b in islands)) if islands \
        else ""
    if e["kind"] == "unstable_everywhere":
        return (f"unstable even at {e['high'] / 1e6:g} Mbit/s (ρ = {e['rho_at_high']:.5g}; the ideal bus: "
                f"ρ = {e['rho_ideal']:.5g}){within}")
    if e["kind"] == "stable_everywhere":
        if e["bitrate"] is None:
            return f"stable at every bitrate in the range ({e['low'] / 1e3:g} kbit/s – {e['high'] / 1e6:g} Mbit/s)"
        return (f"stable at every bitrate in the range at which a tick's frames fit the tick (above {fit}; below it "
                f"they do not){within if len(e['stable_intervals']) > 1 else ''}")
    return (f"loses stability below {e['bitrate'] / 1e3:.4g} kbit/s (a tick's frames fit the tick above {fit})"
            + (within if len(e["stable_intervals"]) > 1 else ""))
