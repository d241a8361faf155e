"""``mtjsim run``: one co-simulation of a scenario, and everything it writes.

``bus.interface=inproc`` runs the in-process reference loop; anything else runs the plant and the
controller as two nodes over CAN (:mod:`cosim.runner`). Both give a TickLog; the rest is common:
``ticks.csv``, ``summary.json``, ``scenario.json`` (the resolved scenario), ``report.md`` and the plots
(and, over CAN, the CAN log, ``bus.dbc`` and the nodes' own logs in ``nodes/``). A run that fails
part-way still writes what it has, marked ``"partial": true`` with the reason, then fails (exit 1).
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim import assembly
from cosim.errors import RunFailed
from cosim.inproc import run_inproc
from cosim.progress import Progress
from cosim.report import write_report
from cosim.results import fill_task_columns, summarize, write_summary
from cosim.runner import run_cosim
from cosim.scenario import Scenario


def run(s: Scenario, out: Path, progress: bool = True) -> dict:
    inproc = s.bus.interface == "inproc"
    if inproc and s.timing.mode != "lockstep":
        raise assembly.scenario_error(s, "timing.mode",
                                      "the in-process loop is lockstep only (realtime is for the CAN path)")
    if inproc and assembly.faults_active(s):
        raise assembly.scenario_error(s, "faults", "faults act on CAN frames: the in-process loop has none "
                                                   "(use a bus interface)")
    if s.bus.interface == "virtual" and (s.faults.kill_controller_at >= 0 or s.faults.kill_plant_at >= 0):
        raise assembly.scenario_error(s, "faults", "a node crash needs nodes in processes of their own; "
                                                   "virtual runs them in this one")
    if s.bus.ideal and not inproc:
        raise assembly.scenario_error(s, "bus.ideal", "an ideal channel exists only in the in-process loop")
    spec = assembly.plant_spec(s)
    law, trajectory = assembly.make_controller(s, spec)  # bad input shows here, before anything is written
    codec = assembly.codec(s, spec)
    out.mkdir(parents=True, exist_ok=True)
    bar = Progress(s.ticks, f"{s.controller.law} {s.bus.interface}") if progress else None
    if inproc:
        log, figures = run_inproc(s, spec, law, trajectory, None if s.bus.ideal else codec, bar)
        figures["interface"] = "inproc (ideal channel)" if s.bus.ideal else "inproc"
    else:
        log, figures = run_cosim(s, spec, out, bar)
    fill_task_columns(log, assembly.truth_model(s, spec), trajectory)
    failure = figures.pop("failure", None)
    wall = figures.pop("wall_s")
    extra = {**figures, "real_time_factor": log.rows * log.dt / wall if wall > 0 else None,
             "scenario": s.source, "overrides": s.overrides}
    if failure:
        extra["failure"] = failure
    summary = summarize(log, law=s.controller.law, t_settle=s.metrics.t_settle, wall_s=wall,
                        partial=failure is not None, extra=extra)
    log.write_csv(out / "ticks.csv")
    write_summary(out / "summary.json", summary)
    (out / "scenario.json").write_text(json.dumps(s.to_dict(), indent=2) + "\n")
    write_report(out, log, summary, s.to_dict(), f"{Path(s.source).stem}: {s.controller.law.upper()}")
    if failure:
        raise RunFailed(f"{failure}; partial results ({log.rows} of {s.ticks} ticks) written to {out}")
    return summary
