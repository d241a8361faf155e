"""The Python API: what the ``mtjsim`` command does, as functions that return results (docs/python-api.md).

``mtjsim.run("example1", set={"timing.duration": 2.0})`` runs one co-simulation and returns its
:class:`~mtjsim.engine.results.RunResult` (``.summary``: the summary dict; ``.ticks``: ticks.csv as a
pandas DataFrame; ``.out``: the folder it was written to); :func:`analyze`, :func:`sweep` and
:func:`paper` alike. A scenario is a shipped name, a file (TOML or a resolved ``scenario.json``) or a
resolved :class:`~mtjsim.engine.scenario.Scenario`; ``set`` is a dict of the ``--set`` keys (dotted names,
Python values). Bad input raises the :class:`~mtjsim.engine.scenario.ScenarioError` (a
:class:`BadInput`) the CLI turns into exit status 2; a run that fails raises :class:`RunFailed` (exit 1)
with the partial result as ``.result``, unless ``check=False``. Without ``out`` a run is written into a
temporary folder that lives as long as its result.

The heavy imports (NumPy, MuJoCo, FMPy, python-can, pandas) happen on the first call, not on ``import mtjsim``.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bridge.errors import RunFailed

if TYPE_CHECKING:
    from mtjsim.engine.replay import ReplayResult
    from mtjsim.engine.results import RunResult
    from mtjsim.engine.scenario import Scenario



@dataclass
class StudyResult:
    """A study's result: its JSON document as a dict (``data``), and the folder its report was written to."""

    data: dict
    out: Path
    _tmp: Any = field(default=None, repr=False)


def _out(out: str | Path | None, prefix: str) -> tuple[Path, Any]:
    if out is not None:
        return Path(out), None
    tmp = tempfile.TemporaryDirectory(prefix=f"mtjsim-{prefix}-")
    return Path(tmp.name) / "out", tmp


def load(scenario: str | Path | Scenario, set: dict[str, Any] | None = None) -> Scenario:
    """The resolved scenario: a shipped name or a file, or a :class:`Scenario` with `set` applied to it;
    validated as ``mtjsim run`` validates it (ScenarioError naming the file or key and the reason)."""
    from mtjsim.engine import scenario as scn
    from mtjsim.engine.plan import check_scenario, dims, load_scenario

    overrides = scn.overrides_of(set)
    if isinstance(scenario, scn.Scenario):
        base = Path(scenario.source).parent
        return check_scenario(scn.from_raw(scenario.to_dict(), scenario.source, base,
                                           [*scenario.overrides, *overrides], dims=dims))
    return load_scenario(scenario, overrides)


def run(scenario: str | Path | Scenario, *, set: dict[str, Any] | None = None,
        out: str | Path | None = None, plots: bool | None = None, progress: bool = False,
        check: bool = True) -> RunResult:
    """Runs one co-simulation of `scenario` (with the ``--set`` keys of `set`) into `out` (default: a
    temporary folder that lives as long as the result); plots (report.md's figures) by default only when
    `out` is given. Returns the engine's :class:`RunResult` (``.summary``, ``.ticks``, ``.out``, ``.ok``)."""
    from mtjsim.engine.execute import run as execute
    from mtjsim.engine.plan import make_plan

    plan = make_plan(load(scenario, set))
    folder, tmp = _out(out, "run")
    r = execute(plan, folder, plots=(out is not None) if plots is None else plots, progress=progress)
    r.keep = tmp
    if r.interrupted:
        where = f"written to {folder}" if out is not None else "attached to this exception as .result"
        exc: BaseException = KeyboardInterrupt(f"partial results ({r.log.rows} of {plan.ticks} ticks) {where}")
    elif check and not r.ok:
        exc = RunFailed(f"{r.failure}; partial results ({r.log.rows} of {plan.ticks} ticks) in {folder}")
    else:
        return r
    exc.result = r  # type: ignore[attr-defined]
    raise exc


def replay(log: str | Path, role: str = "controller", *, scenario: str | Path | None = None,
           set: dict[str, Any] | None = None, tolerance: dict[str, float] | float | None = None,
           out: str | Path | None = None, plots: bool | None = None) -> ReplayResult:
    """Replays a recorded run open loop (``mtjsim replay``, docs/replay.md): `log` is its CAN log, its ticks.csv or
    its folder; `role` the side run again from the other side's recorded frames (``controller`` or ``plant``);
    `scenario` the run's (default: scenario.json beside the log), with the ``--set`` keys of `set` (a changed
    gain of the replayed controller); `tolerance` one number for every signal or a dict by signal name (default:
    each signal's resolution). Returns a :class:`~mtjsim.engine.replay.ReplayResult` (``.ok``, ``.divergence``,
    ``.data``: replay.json's dict; with `out`, the report written there, plots unless ``plots=False``); a
    divergence is a result, not an error. A log that is not a run of the scenario raises
    :class:`~mtjsim.engine.replay.ReplayLogError` (a BadInput: exit 2 at the command line)."""
    from mtjsim.engine import scenario as scn
    from mtjsim.engine.replay import replay as run_replay

    return run_replay(log, role, scenario=scenario, overrides=scn.overrides_of(set), tolerance=tolerance, out=out,
                      plots=out is not None if plots is None else plots)


def analyze(scenario: str | Path | Scenario, *, set: dict[str, Any] | None = None,
            out: str | Path | None = None, delay: bool | None = None, check: bool = True) -> StudyResult:
    """The linearised error dynamics of the scenario's law (``mtjsim analyze``): ``data`` has the spectral
    radius, the poles, the margins, … and, with `check`, the comparisons with the co-simulation."""
    from mtjsim.engine.outdir import staged
    from mtjsim.studies.analyze import analyse

    s = load(scenario, set)
    folder, tmp = _out(out, "analysis")
    with staged(folder) as staging:
        data = analyse(s, staging, delay=delay, check=check)
    return StudyResult(data, folder, tmp)


def sweep(sweep: str | Path, *, set: dict[str, Any] | None = None, out: str | Path | None = None,
          scheduler: str | None = None, workers: int | None = None, serial: bool = False) -> StudyResult:
    """A sweep file or a shipped sweep's name (``mtjsim sweep``), run on Dask (a LocalCluster, `scheduler`'s
    cluster, or `serial` in this process); ``data`` is its sweep.json with ``counts``; ``.out`` holds the
    results table (``results.parquet``) and the report. Failed points are in the data, not raised."""
    import json

    from mtjsim.engine import scenario as scn
    from mtjsim.studies.sweep_run import run_sweep
    from mtjsim.studies.sweep_spec import load_sweep

    loaded = load_sweep(sweep, scn.overrides_of(set))
    folder, tmp = _out(out, "sweep")
    r = run_sweep(loaded, folder, scheduler=scheduler, workers=workers, serial=serial, progress=False)
    if r.interrupted:
        resume = f"; run again into {folder} to resume" if out is not None else ""
        raise KeyboardInterrupt(f"{r.counts.get('pending', 0)} points not run{resume}")
    data = json.loads((folder / "sweep.json").read_text())
    data["counts"] = dict(r.counts)
    return StudyResult(data, folder, tmp)


def paper(example: str = "example1", *, out: str | Path | None = None, quick: bool = False,
          duration: float | None = None, interface: str = "auto", jobs: int | None = None) -> StudyResult:
    """The paper's reproduction (``mtjsim paper example1|example2``, the same study through the study
    registry): ``data`` is its JSON report (the claims, the runs, the evidence); ``.out`` holds the Markdown
    and HTML reports and the figures. RunFailed when no case completed (nothing could be measured)."""
    import argparse
    import json

    from mtjsim.studies import registry

    study = registry.find("paper", example)  # BadInput naming the studies for an unknown one
    folder, tmp = _out(out, "paper")
    outcome = study.main()(argparse.Namespace(example=example, out=str(folder), quick=quick, duration=duration,
                                              interface=interface, jobs=jobs))
    if outcome.failed:
        raise RunFailed(outcome.failed)
    return StudyResult(json.loads((folder / f"{example}.json").read_text()), folder, tmp)
