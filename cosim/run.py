"""``mtjsim run``: one co-simulation of a scenario, and everything it writes.

Writes into the output directory: ``ticks.csv``, ``summary.json``, ``scenario.json`` (the resolved
scenario), ``report.md`` and the plots. A run that fails part-way still writes what it has, marked
``"partial": true`` with the reason, and then fails (exit 1).
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim import assembly
from cosim.errors import RunFailed
from cosim.inproc import run_inproc
from cosim.progress import Progress
from cosim.report import write_report
from cosim.results import summarize, write_summary
from cosim.scenario import Scenario


def run(s: Scenario, out: Path) -> dict:
    if s.bus.interface != "inproc":
        raise assembly.scenario_error(s, "bus.interface",
                              f"{s.bus.interface!r} needs the CAN co-simulation runner (two processes over "
                              "python-can), which is not built yet; use --set bus.interface=inproc")
    if s.timing.mode != "lockstep":
        raise assembly.scenario_error(s, "timing.mode",
                                      "the in-process loop is lockstep only (realtime is for the CAN path)")
    spec = assembly.plant_spec(s)
    law, trajectory = assembly.make_controller(s, spec)  # bad input shows here, before anything is written
    out.mkdir(parents=True, exist_ok=True)
    log, figures = run_inproc(s, spec, law, trajectory, Progress(s.ticks, f"{s.controller.law} inproc"))
    failure = figures.pop("failure", None)
    wall = figures.pop("wall_s")
    summary = summarize(log, law=s.controller.law, t_settle=s.metrics.t_settle, wall_s=wall,
                        partial=failure is not None,
                        extra={**figures, "real_time_factor": log.rows * log.dt / wall if wall > 0 else None,
                               "interface": "inproc", "scenario": s.source, "overrides": s.overrides,
                               **({"failure": failure} if failure else {})})
    log.write_csv(out / "ticks.csv")
    write_summary(out / "summary.json", summary)
    (out / "scenario.json").write_text(json.dumps(s.to_dict(), indent=2) + "\n")
    write_report(out, log, summary, s.to_dict(), f"{Path(s.source).stem}: {s.controller.law.upper()}")
    if failure:
        raise RunFailed(f"{failure}; partial results ({log.rows} ticks) written to {out}")
    return summary
