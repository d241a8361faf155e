"""``mtjsim paper example2``: the paper's Example 2, the 14-DOF free-flyer capturing a drifting object,
reproduced through the real co-simulation path.

TJ, MB (computed torque with its model's masses and inertias 5 % off) and MTJ with Table III's gains
each run the whole manoeuvre (``mtjsim/scenarios/example2.toml``) as two processes over the default bus,
lockstep, at the paper's 10 ms. The claims table is computed from those runs (:mod:`.claims`, a pure
function of each run's :mod:`.metrics`) and, as further readings (columns): evidence runs at dt = 1 ms
in-process (the same channel, an ideal one, one without limits: MTJ's memory then 1 ms old) and at 1 ms
with the paper's 10 ms memory; the continuous reading that reproduced Example 1 (:mod:`.continuous`: the
laws every substep, MTJ's memory F(t − 10 ms), each law on a ladder of substeps, a law that had not
converged measuring nothing); and the 10 ms design (:mod:`.sampled_design`) over the bus, with TJ at MTJ's
stiffness beside it. Beside them: the linear analysis of each law at the manoeuvre's start (spectral radius
of the sampled loop, MTJ's k boundary) and along the manoeuvre every 0.5 s (:mod:`.along`), MTJ's delayed
loop, what the planned manoeuvre needs of each actuator (the rule the limits follow) and cond(J) along
every run. Where a claim does not hold the report says why, from these figures. Writes example2.json,
example2.md, example2.html and the figures (Figs. 6 and 7 for every reading).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mtjsim.engine.convergence import step_label
from mtjsim.engine.errors import BadInput
from mtjsim.engine.plan import make_plan
from mtjsim.engine.results import read_ticks
from mtjsim.studies.kit import (
    FAILS,
    CaseRunner,
    ClaimsMatrix,
    Outcome,
    completed,
    did_not_complete,
    pick,
    study_folder,
    transport,
)
from mtjsim.studies.kit import ladder as lad
from mtjsim.studies.paper_example2 import continuous
from mtjsim.studies.paper_example2 import sampled_design as sd
from mtjsim.studies.paper_example2.along import along_laws, states_from
from mtjsim.studies.paper_example2.along import summary as along_summary
from mtjsim.studies.paper_example2.cases import (
    CASES,
    CONTINUOUS,
    CONTINUOUS_STEPS,
    EVIDENCE,
    LABELS,
    MEMORY_DELAY,
    MEMORY_ONLY,
    scenario,
)
from mtjsim.studies.paper_example2.claims import claims, diagnosis, why
from mtjsim.studies.paper_example2.evidence import linear_analysis, plan_needs
from mtjsim.studies.paper_example2.figures import figures
from mtjsim.studies.paper_example2.metrics import cond_along, manoeuvre, metrics
from mtjsim.studies.paper_example2.report import write

SHORT = ("ticks", "sim_s", "wall_s", "real_time_factor", "rms_error_m", "max_error_m", "partial", "failure",
         "bus_load", "frames_tx", "cmd_clipped_ticks", "ct_ill_conditioned_ticks", "interface", "peak_tau")


@dataclass(frozen=True)
class Options:
    duration: float | None = None  # None: the scenario's (80 s)
    interface: str = "auto"
    evidence: bool = True  # the dt = 1 ms runs (EVIDENCE), the continuous reading, the 10 ms design
    fine_dt: float = 0.001
    steps: tuple[float, ...] = CONTINUOUS_STEPS  # the continuous reading's ladder
    workers: int = field(default_factory=lad.workers_default)  # processes for the continuous reading's ladders


EVIDENCE_TEXT = ", the dt = 1 ms evidence and the continuous reading in-process, the 10 ms design"
CONTINUOUS_LABEL = f"continuous, memory F(t − {MEMORY_DELAY * 1e3:g} ms)"
DESIGN_LABEL = "10 ms design (sampled_design), over the bus"


def _block(label: str, dt: float | None, kind: str) -> dict:
    """A reading's results. `kind`: ``sampled`` (the law once a tick, MTJ's memory the last tick's), ``memory``
    (sampled, MTJ's memory older than the tick), ``continuous``, ``design`` (the 10 ms design's gains)."""
    return {"label": label, "dt": dt, "kind": kind, "summaries": {}, "metrics": {}, "ticks": {}}


def reproduce(out: Path, opts: Options = Options(), runner: CaseRunner | None = None) -> dict:
    """Runs the study into `out` (example2.json, .md, .html, the figures, every run's folder); returns its
    results (``matrix``: the claims × readings)."""
    out.mkdir(parents=True, exist_ok=True)
    runner = runner or CaseRunner("mtjsim paper example2")
    base = scenario()
    duration = opts.duration or base.timing.duration
    common = manoeuvre(base, duration)
    limits, t_switch = common["limits"], common["t_switch"]
    where = "in-process" if opts.interface == "inproc" else "over the bus"
    bus = (transport(opts.interface),)
    readings: dict = {"10ms": (f"dt = {base.timing.dt * 1e3:g} ms, {where} (MTJ memory 10 ms)", base.timing.dt, bus,
                               CASES, "sampled")}
    if opts.evidence:
        for name, (label, sets) in EVIDENCE.items():
            kind = "memory" if name in MEMORY_ONLY else "sampled"
            readings[name] = (label.replace("1 ms", f"{opts.fine_dt * 1e3:g} ms"), opts.fine_dt,
                              (*sets, f"timing.dt={opts.fine_dt}"), CASES, kind)
        d = sd.design(base.timing.dt)
        readings["10ms_design"] = (DESIGN_LABEL.replace("over the bus", where), base.timing.dt, bus,
                                   {law: d.sets("tj_same" if law == "tj" else law) for law in CASES}, "design")
    results: dict = {"duration_s": duration, "interface_requested": opts.interface, "t_switch": t_switch,
                     "quick": not opts.evidence, "limits": limits.tolist(), "readings": {}, "incomplete": []}
    matrix = ClaimsMatrix(labels=LABELS)
    results["plan_needs"] = plan_needs(out / "runs" / "plan_needs", duration, runner)
    need = results["plan_needs"]["peak_after_switch"]

    def measured(block: dict, law: str, summary: dict, folder: Path, full: tuple[str, ...], failures: dict) -> None:
        block["summaries"][law] = pick(summary, SHORT)
        block["ticks"][law] = str(folder / "ticks.csv")
        if not completed(summary):
            failures[law] = did_not_complete(summary)
            results["incomplete"].append(f"{block['label']} {LABELS[law]}: {summary.get('failure')}")
            return
        block["metrics"][law] = metrics(read_ticks(folder / "ticks.csv"), cond=cond_along(scenario(full), folder),
                                        **common)

    runner.phase("runs", sum(len(cases) - (name in MEMORY_ONLY) * (len(cases) - 1)
                             for name, (_, _, _, cases, _) in readings.items()))
    for reading, (label, dt, sets, cases, kind) in readings.items():
        block, failures = _block(label, dt, kind), {}
        for law, law_sets in cases.items():
            if reading in MEMORY_ONLY and law != "mtj":  # no memory: the same run as the reading's it names
                other = results["readings"][MEMORY_ONLY[reading]]
                for key in ("summaries", "metrics", "ticks"):
                    if law in other[key]:
                        block[key][law] = other[key][law]
                if law not in other["metrics"]:
                    failures[law] = other["summaries"][law].get("failure") or "did not complete"
                continue
            folder = out / "runs" / reading / law
            full = (*sets, *law_sets, f"timing.duration={duration}")
            measured(block, law, runner.run(f"{reading}/{law}", make_plan(scenario(full)), folder).summary, folder,
                     full, failures)
        cannot = {"mtj_k": "the design's MTJ has a constant k (a leaky memory): the claim is about eq. (15b)'s"} \
            if reading == "10ms_design" else None
        matrix.add(reading, claims(block["metrics"], failures, limits=limits, need=need, not_measurable=cannot), label)
        results["readings"][reading] = block
    if opts.evidence:
        block, failures = _block(CONTINUOUS_LABEL, None, "continuous"), {}
        block["substeps"] = list(opts.steps)
        ladders = continuous.ladders(out / "runs" / "continuous", duration, opts.steps, opts.workers, runner)
        for law, summary in ladders.items():
            full = (*CONTINUOUS, *CASES[law], f"timing.duration={duration}")
            measured(block, law, summary, Path(summary["out"]), full, failures)
            block["summaries"][law].update(substep=summary.get("substep"), converged=summary.get("converged"),
                                           ladder=summary.get("ladder"),
                                           first_saturation_s={f"{g['substep'] * 1e3:g}ms": continuous.first_saturation(
                                               out / "runs" / "continuous" / law / step_label(g["substep"]) /
                                               "ticks.csv", limits) for g in summary.get("ladder", [])})
        block["unconverged"] = continuous.unconverged(ladders)
        matrix.add("continuous", claims(block["metrics"], failures, limits=limits, need=need,
                                        unconverged=continuous.unconverged_claims(ladders)), CONTINUOUS_LABEL)
        results["readings"]["continuous"] = block
        results["delayed_loop"] = continuous.delayed_loop((*opts.steps, opts.fine_dt))
        folder = out / "runs" / "10ms_design" / "tj_stiff"  # TJ at MTJ's low-frequency stiffness (peaks measured)
        full = (*bus, *d.sets("tj"), f"timing.duration={duration}")
        runner.phase("10 ms design: TJ at MTJ's stiffness", 1)
        stiff = runner.run("10ms_design/tj_stiff", make_plan(scenario(full)), folder).summary
        results["design_tj_stiff"] = (metrics(read_ticks(folder / "ticks.csv"), **common) if completed(stiff)
                                      else {"failure": did_not_complete(stiff)})
    dts = (base.timing.dt, opts.fine_dt) if opts.evidence else (base.timing.dt,)
    results["linear"] = linear_analysis(dts)
    times, qs = states_from(out / "runs" / "plan_needs" / "ticks.csv")
    if opts.evidence:
        results["design"] = sd.summary(d, times, qs, base.timing.dt)
    results["along"] = along_laws(CASES, dts, times, qs)
    results["along_summary"] = {key: {law: along_summary(rows, t_switch) for law, rows in laws.items()}
                                for key, laws in results["along"].items()}
    for reading, block in results["readings"].items():
        block["diagnosis"] = diagnosis(block, results)
        for c in matrix.column(reading):
            if c.verdict == FAILS:
                c.why = why(c, reading, results, matrix)
    for reading, block in results["readings"].items():
        block["claims"] = [c.as_dict() for c in matrix.column(reading)]
    results["claims_matrix"] = matrix.as_dict()
    plots = figures(out, results)
    write(out, results, matrix, plots)
    results["matrix"] = matrix
    return results


def main(args) -> Outcome:
    """``mtjsim paper example2``."""
    out = Path(args.out)
    jobs = getattr(args, "jobs", None)
    jobs = lad.workers_default() if jobs is None else jobs
    if jobs < 1:
        raise BadInput(f"--jobs: needs at least 1 process, got {jobs}")
    opts = Options(duration=args.duration, interface=args.interface, evidence=not args.quick, workers=jobs)
    length = f"{args.duration:g} s" if args.duration else "the whole manoeuvre"
    with study_folder(out, f"Reproducing the paper's Example 2 over the bus ({args.interface}), {length} per law"
                           f"{'' if args.quick else EVIDENCE_TEXT}") as tmp:
        r = reproduce(tmp, opts)
    m = r["matrix"]
    notes = [f"* {b['label']}: " + "; ".join(b["diagnosis"]) for b in r["readings"].values() if b.get("diagnosis")]
    notes += [f"- {c.id} ({m.readings[k]}): {c.why}" for k in m.readings for c in m.column(k) if c.why]
    return Outcome(matrix=m, notes=notes, report=f"{out / 'example2.md'} (and example2.html, example2.json)",
                   incomplete=r["incomplete"],
                   failed=None if any(b["metrics"] for b in r["readings"].values())
                   else "no run completed: the reproduction can say nothing")
