"""``mtjsim stand-in``: how much the stand-in free-flyer decides Example 2's verdicts.

The paper's free-flyer (its ref. [10]) is not given; ``plant_fmu/models/free_flyer.xml`` is SPART's spacecraft
with an assumed wrist link (5 kg, 0.5 m, 0.05 kg·m² about each axis) and assumed arm mounts (y = ±0.25 m). This
study varies those assumed parts — the wrist's inertia, the wrist's length (``length=``: its geom, centre of mass
and end-effector site scaled, mass and inertia kept), the mounts' |y| — on both arms alike (``plant.edits``), and
for every variant, each law (TJ, MB, MTJ at Table III's gains: ``paper_example2.cases.CASES``) and each reading
(the sampled 10 ms and 1 ms, in-process through the same channel as the bus runs) takes

- the linear analysis at the manoeuvre's start (``paper_example2.evidence.linear_analysis``): each law's sampled
  loop's spectral radius, a verdict "stable (ρ < 1)" per law and reading;
- the runs' claims (``paper_example2.claims`` on ``paper_example2.metrics``), the runs made by the sweep machinery
  (``mtjsim.studies.sweep_run.run_sweep``: a local dask cluster, an existing one with ``--scheduler``, or
  ``--serial``) from a sweep file it writes (``stand_in.toml`` in its folder; the full grid at the whole
  manoeuvre is shipped as ``mtjsim/scenarios/sweeps/stand_in.toml`` for ``mtjsim sweep``).

The report says, per claim and reading, the verdict at the nominal stand-in, the variants where it differs, and
the assumptions it depends on: an assumption a verdict depends on is one for which two variants that differ in it
alone give the claim different (measurable) verdicts.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from mtjsim.engine.errors import BadInput
from mtjsim.engine.plan import load_scenario
from mtjsim.engine.results import read_ticks
from mtjsim.studies.kit import (
    UNMEASURABLE,
    Claim,
    ClaimsMatrix,
    Outcome,
    judge,
    md_table,
    study_folder,
    verdict_text,
    write_report,
)
from mtjsim.studies.paper_example2.cases import CASES, LABELS, SCENARIO

WRIST_INERTIA = 0.05  # kg·m², the model's wrist inertia about each axis (the factors below scale it)
ASSUMPTIONS: dict[str, str] = {
    "wrist_inertia": "the wrist link's inertia (× 0.05 kg·m² about each axis)",
    "wrist_length": "the wrist link's length (m)",
    "mount_y": "the arm mounts' |y| on the front face (m)",
}
FULL_GRID: dict[str, tuple[float, ...]] = {"wrist_inertia": (1.0, 4.0, 16.0, 64.0), "wrist_length": (0.3, 0.5, 0.7),
                                           "mount_y": (0.25, 0.35)}
QUICK_GRID: dict[str, tuple[float, ...]] = {"wrist_inertia": (1.0, 64.0), "wrist_length": (0.5, 0.7),
                                            "mount_y": (0.25,)}
# The readings: name → (label, dt). In-process, through the same channel (quantisation, limits) as the bus runs.
READINGS: dict[str, tuple[str, float]] = {"10ms": ("dt = 10 ms, in-process (MTJ memory 10 ms)", 0.01),
                                          "1ms": ("dt = 1 ms, in-process (MTJ memory 1 ms)", 0.001)}
DEFAULT_DURATION = 5.0  # s per run: the shipped default, runnable on a laptop; the manoeuvre is 80 s
FULL_DURATION = 80.0


@dataclass(frozen=True)
class Variant:
    wrist_inertia: float = 1.0  # factor on WRIST_INERTIA
    wrist_length: float = 0.5  # m
    mount_y: float = 0.25  # m

    @property
    def label(self) -> str:
        return f"I{self.wrist_inertia:g}x L{self.wrist_length:g} y{self.mount_y:g}"

    def edits(self) -> list[str]:
        """The plant.edits of this variant (both arms alike); none for the nominal stand-in."""
        out = []
        for arm, side in ((1, 1.0), (2, -1.0)):
            if self.wrist_inertia != NOMINAL.wrist_inertia:
                i = repr(WRIST_INERTIA * self.wrist_inertia)
                out.append(f"arm{arm}_link4 inertial diaginertia={i} {i} {i}")
            if self.wrist_length != NOMINAL.wrist_length:
                out.append(f"arm{arm}_link4 length={self.wrist_length!r}")
            if self.mount_y != NOMINAL.mount_y:
                out.append(f"arm{arm}_mount pos=0.375 {side * self.mount_y!r} 0")
        return out

    def edits_set(self) -> str:
        return "plant.edits=[" + ", ".join(f"'{e}'" for e in self.edits()) + "]"

    def differs(self, other: Variant) -> list[str]:
        """The assumptions whose values differ between the two variants."""
        return [a for a in ASSUMPTIONS if getattr(self, a) != getattr(other, a)]


NOMINAL = Variant()


def variants(grid: Mapping[str, Sequence[float]]) -> list[Variant]:
    """The grid's variants (its product), the nominal stand-in first if it is among them."""
    unknown = set(grid) - set(ASSUMPTIONS)
    if unknown:
        raise BadInput(f"unknown assumption(s) {', '.join(sorted(unknown))}; valid: {', '.join(ASSUMPTIONS)}")
    axes = [tuple(grid.get(a, (getattr(NOMINAL, a),))) for a in ASSUMPTIONS]
    out = [Variant(*combo) for combo in itertools.product(*axes)]
    return sorted(out, key=lambda v: v != NOMINAL)


def _toml(value) -> str:
    """A TOML string or list of strings (JSON's escapes are TOML's; the text kept readable)."""
    return json.dumps(value, ensure_ascii=False)


def block_name(reading: str, law: str) -> str:
    return f"{reading}_{law}"


def sweep_text(grid: Mapping[str, Sequence[float]], duration: float) -> str:
    """The sweep file of the runs: a block per reading and law, a case per variant (its plant.edits)."""
    vs = variants(grid)
    about = (f"How much the stand-in free-flyer decides: {len(vs)} variants of its assumed parts × TJ, MB, MTJ "
             f"(Table III) × the 10 ms and 1 ms readings ({len(vs) * len(CASES) * len(READINGS)} points)")
    lines = [f"description = {_toml(about)}", "",
             "# Generated by mtjsim/studies/stand_in.py (sweep_text); `mtjsim stand-in` runs it and reports which",
             "# verdicts change across the variants. Each case is a variant: plant.edits of both arms' wrist",
             "# (arm*_link4: inertia, length) and mounts (arm*_mount: |y|); the nominal stand-in has no edits.",
             'scenario = "example2"',
             f'set = ["engine=inproc", "timing.duration={duration:g}"]']
    for reading, (label, dt) in READINGS.items():
        for law, law_sets in CASES.items():
            lines += ["", "[[block]]", f'name = "{block_name(reading, law)}"',
                      f"description = {_toml(f'{LABELS[law]}, {label}')}",
                      "set = " + _toml([f"timing.dt={dt:g}", *law_sets]), "[block.cases]"]
            lines += [f"{_toml(v.label)} = {_toml([v.edits_set()])}" for v in vs]
    return "\n".join(lines) + "\n"


# -- the verdicts ------------------------------------------------------------------------------------------


def linear_claims(linear: dict, reading: str) -> list[Claim]:
    """A verdict per law: its sampled loop at the manoeuvre's start is stable (ρ < 1)."""
    out = []
    for law in CASES:
        rho = linear[law][reading]["spectral_radius"]
        out.append(judge(f"stable_{law}", f"{LABELS[law]}'s sampled loop at the start is stable (linear analysis)",
                         criterion="ρ < 1", unit="spectral radius ρ", measured=rho, holds=rho < 1, cases=(law,)))
    return out


def run_claims(records: Mapping[str, dict], variant: Variant, duration: float) -> list[Claim]:
    """Example 2's claims on one variant's runs of one reading (law → the sweep's point record)."""
    from mtjsim.studies.paper_example2.claims import claims
    from mtjsim.studies.paper_example2.metrics import manoeuvre, metrics

    common = manoeuvre(load_scenario(SCENARIO, [variant.edits_set()]), duration)

    m, failures = {}, {}
    for law, rec in records.items():
        ticks = Path(rec["_out"]) / rec["folder"] / "ticks.csv"
        if rec["status"] != "ok" or not ticks.is_file():
            failures[law] = rec.get("error") or rec["status"]
            continue
        m[law] = metrics(read_ticks(ticks), **common)
    # the base-torque claim is judged beside what the plan needs of the first wheel (mtjsim paper example2: a
    # reference run); this study makes none per variant, so it does not judge that claim
    cannot = {"fig7_torque": "needs what each variant's plan needs of the wheels (a reference run), which this study "
                             "does not make: see mtjsim paper example2 for the nominal stand-in"}
    return claims(m, failures, limits=common["limits"], not_measurable=cannot)


def depends_on(row: Mapping[str, Claim], vs: Sequence[Variant]) -> list[str]:
    """The assumptions a claim's verdict depends on: two variants differing in that one alone give it different
    verdicts (measurable or not: a figure the nominal stand-in cannot measure and a variant can is a change too)."""
    out = []
    for a in ASSUMPTIONS:
        for x, y in itertools.combinations([v for v in vs if v.label in row], 2):
            cx, cy = row[x.label], row[y.label]
            if x.differs(y) == [a] and cx.verdict != cy.verdict:
                out.append(a)
                break
    return out


def changes(matrix: ClaimsMatrix, vs: Sequence[Variant]) -> list[dict]:
    """Per claim of one reading's matrix (columns: the variants): the nominal verdict, the variants where the
    verdict differs, the assumptions it depends on."""
    nominal = vs[0]
    out = []
    for cid in matrix.ids():
        row = matrix.row(cid)
        base = row.get(nominal.label)
        differ = [v.label for v in vs[1:]
                  if v.label in row and base is not None and row[v.label].verdict != base.verdict]
        out.append({"id": cid, "statement": next(iter(row.values())).statement,
                    "nominal": None if base is None else base.verdict,
                    "nominal_measured": None if base is None else base.measured,
                    "differs_at": differ, "depends_on": depends_on(row, vs)})
    return out


# -- the study ---------------------------------------------------------------------------------------------


def reproduce(out: Path, grid: Mapping[str, Sequence[float]], duration: float, *, runs: bool = True,
              scheduler: str | None = None, workers: int | None = None, serial: bool = False,
              progress: bool = True) -> dict:
    """The study into `out` (stand_in.md/.html/.json, stand_in.toml, the runs under runs/); its results (``matrices``:
    reading → ClaimsMatrix over the variants)."""
    from mtjsim.studies.paper_example2.evidence import linear_analysis

    vs = variants(grid)
    if vs[0] != NOMINAL:
        raise BadInput("the grid must hold the nominal stand-in (wrist_inertia 1, wrist_length 0.5, mount_y 0.25): "
                       "the verdicts are compared with it")
    t0 = time.perf_counter()
    dts = tuple(dt for _, dt in READINGS.values())
    linear = {v.label: linear_analysis(dts, (v.edits_set(),), k_boundary=False) for v in vs}
    linear_s = time.perf_counter() - t0
    results: dict = {"grid": {a: list(grid.get(a, (getattr(NOMINAL, a),))) for a in ASSUMPTIONS},
                     "assumptions": ASSUMPTIONS, "duration_s": duration if runs else None,
                     "variants": [{"label": v.label, "edits": v.edits(), **{a: getattr(v, a) for a in ASSUMPTIONS}}
                                  for v in vs],
                     "linear": linear, "linear_wall_s": linear_s, "readings": {}}
    records: dict[tuple[str, str, str], dict] = {}
    if runs:
        from mtjsim.studies.sweep_run import run_sweep
        from mtjsim.studies.sweep_spec import load_sweep

        (out / "stand_in.toml").write_text(sweep_text(grid, duration))
        sweep = load_sweep(out / "stand_in.toml")
        t1 = time.perf_counter()
        outcome = run_sweep(sweep, out / "runs", scheduler=scheduler, workers=workers, serial=serial, plots=False,
                            progress=progress, report=False)
        results["runs_wall_s"] = time.perf_counter() - t1
        results["executor"] = outcome.executor
        results["interrupted"] = outcome.interrupted
        for p, rec in zip(sweep.points, outcome.records, strict=True):
            if rec is not None:
                reading, law = p.block.rsplit("_", 1)
                records[(reading, law, p.case)] = {**rec, "_out": str(out / "runs")}
    matrices: dict[str, ClaimsMatrix] = {}
    incomplete = []
    for reading, (label, _) in READINGS.items():
        matrix = ClaimsMatrix(labels=LABELS)
        for v in vs:
            cells = linear_claims(linear[v.label], reading)
            if runs:
                recs = {law: records.get((reading, law, v.label), {"status": "not run", "folder": ""})
                        for law in CASES}
                incomplete += [f"{label}, {v.label}, {LABELS[law]}: {r.get('error') or r['status']}"
                               for law, r in recs.items() if r["status"] != "ok"]
                cells += run_claims(recs, v, duration)
            matrix.add(v.label, cells, v.label)
        matrices[reading] = matrix
        results["readings"][reading] = {"label": label, "claims_matrix": matrix.as_dict(),
                                        "changes": changes(matrix, vs)}
    results["mb_radius_10ms"] = sorted({round(linear[v.label]["mb"]["10ms"]["spectral_radius"], 12) for v in vs})
    results["incomplete"] = incomplete
    write_report(out, "stand_in", "How much the stand-in decides", report_lines(results, vs, matrices), results)
    results["matrices"] = matrices
    return results


def _fmt(x) -> str:
    return f"{x:.5g}" if isinstance(x, float) else str(x)


def report_lines(r: dict, vs: Sequence[Variant], matrices: Mapping[str, ClaimsMatrix]) -> list[str]:
    lines = ["# How much the stand-in decides", "",
             "The paper's free-flyer (its ref. [10]) is not given: `plant_fmu/models/free_flyer.xml` is SPART's "
             "spacecraft with an **assumed** wrist link (arm*_link4: 5 kg, 0.5 m, 0.05 kg·m² about each axis) and "
             "**assumed** arm mounts (y = ±0.25 m). Each variant below changes those assumed parts on both arms "
             "(`plant.edits`); the controller knows the variant (its 5 % model error on top).", "",
             "Assumptions varied: " + "; ".join(f"`{a}` — {d}: {', '.join(f'{x:g}' for x in r['grid'][a])}"
                                                for a, d in ASSUMPTIONS.items()) + f". Nominal: {NOMINAL.label}.", ""]
    if r["duration_s"] is None:
        lines += ["Linear analysis only (no runs).", ""]
    else:
        short = r["duration_s"] < FULL_DURATION
        lines += [f"Runs: {r['duration_s']:g} s each"
                  + (f" — **short runs**: the manoeuvre is {FULL_DURATION:g} s, the switch at t ≈ 58 s, so the claims "
                     "about what happens later are not measurable here (`--duration 80` with a dask cluster for "
                     "them)" if short else "") + f"; {r.get('executor', '')}, {r.get('runs_wall_s', 0):.0f} s.", ""]
    lines += ["## Spectral radius of each law's sampled loop at the start", ""]
    header = ["variant", *(f"{LABELS[law]} {reading}" for reading in READINGS for law in CASES)]
    rows = [[v.label, *(_fmt(r["linear"][v.label][law][f"{dt * 1e3:g}ms"]["spectral_radius"])
                        for _, dt in READINGS.values() for law in CASES)] for v in vs]
    lines += md_table(header, rows)
    mb = r["mb_radius_10ms"]
    same = "the same: Kd·dt = 3 > 2 in its decoupled loop, whatever the plant" if len(mb) == 1 else "it differs"
    lines += ["", f"MB's 10 ms radius at every variant: {', '.join(f'{x:.6g}' for x in mb)} ({same})."]
    for reading, (label, _) in READINGS.items():
        ch = r["readings"][reading]["changes"]
        lines += ["", f"## Verdicts that change across the variants — {label}", ""]
        rows = []
        for c in ch:
            nominal = verdict_text(matrices[reading].cell(c["id"], vs[0].label), LABELS)
            if c["differs_at"]:
                at = "; ".join(f"{lab}: {verdict_text(matrices[reading].cell(c['id'], lab), LABELS)}"
                               for lab in c["differs_at"])
            else:
                at = "none"
            dep = ", ".join(f"**{a}**" for a in c["depends_on"]) or ("–" if not c["differs_at"] else
                                                                       "(no single assumption: see the variants)")
            rows.append([c["statement"], nominal, at, dep])
        lines += md_table(["claim", f"nominal ({vs[0].label})", "variants where the verdict differs",
                           "depends on the assumption"], rows)
        unmeasured = [c["statement"] for c in ch if c["nominal"] == UNMEASURABLE and not c["differs_at"]]
        if unmeasured:
            lines += ["", f"Not measurable at any variant in this reading: {len(unmeasured)} claim(s)."]
    if r["incomplete"]:
        lines += ["", "## Runs that did not complete", "", *(f"- {x}" for x in r["incomplete"])]
    lines += ["", "Every cell of each reading's matrix (variants as columns) is in stand_in.json "
                  "(`readings.*.claims_matrix`); each run's folder is under runs/points/ (runs/sweep.json maps them)."]
    return lines


def main(args: argparse.Namespace) -> Outcome:
    """``mtjsim stand-in``."""
    grid = QUICK_GRID if args.quick else FULL_GRID
    duration = DEFAULT_DURATION if args.duration is None else args.duration
    if duration <= 0:
        raise BadInput(f"--duration: must be > 0, got {duration:g}")
    n = len(variants(grid))
    what = (f"{n} variants of the stand-in's assumed parts: the linear analysis"
            + ("" if args.linear_only else f" and {n * len(CASES) * len(READINGS)} runs of {duration:g} s"))
    out = Path(args.out)
    with study_folder(out, f"How much the stand-in decides ({'quick grid' if args.quick else 'full grid'}), {what}"
                      ) as tmp:
        r = reproduce(tmp, grid, duration, runs=not args.linear_only, scheduler=args.scheduler,
                      workers=args.workers, serial=args.serial)
    notes = []
    for reading, (label, _) in READINGS.items():
        for c in r["readings"][reading]["changes"]:
            if c["differs_at"]:
                notes.append(f"- {label}: {c['statement']}: {c['nominal']} at the nominal stand-in, differs at "
                             f"{len(c['differs_at'])} variant(s); depends on {', '.join(c['depends_on']) or '–'}")
    return Outcome(notes=notes or ["- no verdict changes across the variants"],
                   report=f"{out / 'stand_in.md'} (and stand_in.html, stand_in.json)", incomplete=r["incomplete"])
