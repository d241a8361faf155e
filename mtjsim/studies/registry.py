"""The study registry: a study is a module with ``main(args) -> Outcome`` and one :func:`register` call;
the command line makes a subcommand of each registered command and lists every study in ``--help``.

A :class:`Command` is a subcommand and its arguments; several studies may share one (``mtjsim paper
example1|example2``: the command's `choice` argument names the study). Modules are imported when their
study runs, so ``mtjsim --help`` imports none of them.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mtjsim.engine.errors import BadInput


@dataclass(frozen=True)
class Command:
    name: str
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    choice: str | None = None  # the positional argument that names the study, when several share the command


@dataclass(frozen=True)
class Study:
    name: str
    command: str
    module: str  # defines main(args: argparse.Namespace) -> mtjsim.studies.kit.Outcome
    summary: str

    def main(self) -> Callable:
        return importlib.import_module(self.module).main


_COMMANDS: dict[str, Command] = {}
_STUDIES: dict[tuple[str, str], Study] = {}


def register_command(command: Command) -> Command:
    if command.name in _COMMANDS:
        raise ValueError(f"study command {command.name!r} is registered already")
    _COMMANDS[command.name] = command
    return command


def register(study: Study, command: Command | None = None) -> Study:
    """Registers a study (and its own command, when it does not share one)."""
    if command is not None:
        register_command(command)
    if study.command not in _COMMANDS:
        raise ValueError(f"study {study.name!r}: no command {study.command!r} registered")
    if (study.command, study.name) in _STUDIES:
        raise ValueError(f"study {study.command} {study.name} is registered already")
    _STUDIES[(study.command, study.name)] = study
    return study


def commands() -> list[Command]:
    return list(_COMMANDS.values())


def studies(command: str | None = None) -> list[Study]:
    return [s for (c, _), s in _STUDIES.items() if command is None or c == command]


def find(command: str, name: str | None = None) -> Study:
    """The study `name` of `command` (the command's only study when it has no choice)."""
    of = studies(command)
    if not of:
        raise BadInput(f"no study command {command!r} (known: {', '.join(_COMMANDS)})")
    if _COMMANDS[command].choice is None:
        return of[0]
    for s in of:
        if s.name == name:
            return s
    raise BadInput(f"{command}: no study {name!r} (known: {', '.join(s.name for s in of)})")


def add_commands(sub) -> None:
    """A subcommand per registered command (the `choice` positional listing its studies), its func the
    command line's to set."""
    for c in commands():
        p = sub.add_parser(c.name, help=c.help)
        if c.choice is not None:
            p.add_argument(c.choice, choices=[s.name for s in studies(c.name)])
        c.arguments(p)
        p.set_defaults(study_command=c.name)


def listing() -> str:
    """Every study, one line each (for ``mtjsim --help``)."""
    rows = []
    for s in studies():
        choice = _COMMANDS[s.command].choice
        rows.append((f"{s.command} {s.name}" if choice else s.command, s.summary))
    width = max((len(a) for a, _ in rows), default=0)
    return "studies:\n" + "\n".join(f"  mtjsim {a:<{width}}  {b}" for a, b in rows)


def run(args: argparse.Namespace):
    """Runs the study the arguments name; returns its Outcome."""
    command = args.study_command
    choice = _COMMANDS[command].choice
    return find(command, getattr(args, choice) if choice else None).main()(args)


# -- the studies -------------------------------------------------------------------------------------------

SET_HELP = ("override a scenario key (dotted name; the value is a TOML literal, a bare word is a string), e.g. "
            "--set controller.law=tj --set 'controller.kp=[30,30]'; repeatable; mtjsim run --help lists the keys")


SCENARIO_HELP = "scenario: a TOML file, a resolved scenario.json, or the name of a shipped one (mtjsim scenarios)"


def scenario_arguments(parser: argparse.ArgumentParser, out: str | None = None) -> None:
    """SCENARIO, --set (and --out DIR with its default said) for a command that runs a scenario."""
    parser.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    if out is not None:
        parser.add_argument("--out", metavar="DIR", help=f"output directory (default: {out})")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)


def default_out(name: str, suffix: str = "") -> Path:
    """A command's default output folder: ``out/<the scenario's or sweep's stem><suffix>``."""
    return Path("out") / f"{Path(name).stem}{suffix}"


def _analyze_arguments(analyze: argparse.ArgumentParser) -> None:
    scenario_arguments(analyze, "out/<scenario>-analysis")
    analyze.add_argument("--delay", action="store_true", help="one tick of transport delay (realtime CAN path)")
    analyze.add_argument("--bus-timing", action="store_true",
                         help="the command lands when its frames have arrived on the wire (bus.bitrate, "
                              "timing.compute): a fractional input delay (the scenario's bus.timing = wire does this)")
    analyze.add_argument("--no-check", action="store_true", help="skip the checks against the co-simulation")


def _sweep_arguments(sweep: argparse.ArgumentParser) -> None:
    sweep.add_argument("sweep", metavar="SWEEP", help="sweep file (TOML), or the name of a shipped one "
                                                      "(mtjsim/scenarios/sweeps/: mtj_stability, mc_laws, stand_in)")
    sweep.add_argument("--out", metavar="DIR", help="output directory (default: out/<sweep name>); a re-run into "
                                                    "the same directory skips the finished points")
    sweep.add_argument("--scheduler", metavar="ADDR", help="an existing dask cluster, e.g. tcp://host:8786 (its "
                                                          "workers need mtjsim installed); default: a LocalCluster")
    sweep.add_argument("--workers", type=int, metavar="N", help="worker processes of the LocalCluster "
                                                               "(default: one per core)")
    sweep.add_argument("--serial", action="store_true", help="no cluster: the points one after the other in this "
                                                             "process (debugging, the benchmark's baseline)")
    sweep.add_argument("--plots", action="store_true", help="each point's own report.md and plots too")
    sweep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help=SET_HELP + "; applies to every point (not to a key the sweep varies)")


def _paper_arguments(paper: argparse.ArgumentParser) -> None:
    paper.add_argument("--out", default="out/paper", metavar="DIR", help="output directory (default out/paper)")
    paper.add_argument("--duration", type=float, default=None,
                       help="simulated seconds per case (default: example1 20, example2 the scenario's 80)")
    paper.add_argument("--interface", default="auto", help="bus.interface for the runs (default auto)")
    paper.add_argument("--quick", action="store_true", help="the runs and claims only: no extra evidence, no noise, "
                       "no identification nor 10 ms study, continuous ladders stopped at 0.25 ms (example2: the 10 ms "
                       "runs only: no dt = 1 ms runs, continuous reading or 10 ms design)")
    paper.add_argument("--jobs", type=int, default=None, metavar="N",
                       help="processes for the in-process runs (example2: the continuous reading's ladders; "
                       "default: up to 2)")


def _stand_in_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/stand-in", metavar="DIR", help="output directory (default out/stand-in)")
    p.add_argument("--quick", action="store_true", help="the quick grid: wrist inertia ×1, ×64 and length 0.5, 0.7 m "
                   "at the nominal mounts (4 variants; the full grid: ×1, ×4, ×16, ×64 × 0.3, 0.5, 0.7 m × y ±0.25, "
                   "±0.35 m, 24 variants)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default 5; the "
                   "manoeuvre is 80, the switch at 58: the later claims need --duration 80)")
    p.add_argument("--linear-only", action="store_true", help="the linear analysis of every variant only, no runs")
    p.add_argument("--scheduler", metavar="ADDR", help="an existing dask cluster for the runs, e.g. tcp://host:8786; "
                   "default: a LocalCluster")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes of the LocalCluster "
                   "(default: one per core)")
    p.add_argument("--serial", action="store_true", help="no cluster: the runs one after the other in this process")


def _faults_arguments(faults: argparse.ArgumentParser) -> None:
    scenario_arguments(faults, "out/<scenario>-faults")
    faults.add_argument("--quick", action="store_true", help="one rate per fault")
    faults.add_argument("--laws", default="", help="comma-separated laws to run the matrix for (default: the "
                                                     "scenario's), e.g. mtj,tj")


def _bus_timing_arguments(bus: argparse.ArgumentParser) -> None:
    scenario_arguments(bus, "out/<scenario>-bus-timing")
    bus.add_argument("--quick", action="store_true", help="runs of at most 3 s, a coarser scan of the bitrate")
    bus.add_argument("--laws", default="", help="comma-separated laws to study (default: tj,mtj,ct)")
    bus.add_argument("--duration", type=float, default=None,
                     help="simulated seconds per run (default: the scenario's; --quick: at most 3)")
    bus.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="processes for the runs (default: up to 2)")


def _demo_arguments(demo: argparse.ArgumentParser) -> None:
    demo.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    demo.add_argument("--out", default="out/demo", metavar="DIR", help="output directory (default out/demo)")


register_command(Command("paper", "reproduce the paper's Example 1 (the 2-link arm: figures, claims, energies) or "
                                  "Example 2 (the 14-DOF free-flyer)", _paper_arguments, choice="example"))
register(Study("example1", "paper", "mtjsim.studies.paper_example1.study",
               "the paper's Example 1, the 2-link arm: Figs. 2-4, Table II's energies (the default job)"))
register(Study("example2", "paper", "mtjsim.studies.paper_example2.study",
               "the paper's Example 2, the 14-DOF free-flyer: Figs. 6 and 7"))
register(Study("stand-in", "stand-in", "mtjsim.studies.stand_in",
               "how much the stand-in free-flyer's assumed parts (wrist, mounts) decide Example 2's verdicts"),
         Command("stand-in", "Example 2's verdicts (linear analysis and claims) across variants of the stand-in "
                 "free-flyer's assumed wrist and mounts, each law at 10 ms and 1 ms; the runs on dask",
                 _stand_in_arguments))
register(Study("faults", "faults", "mtjsim.studies.faults", "the fault matrix of a scenario"),
         Command("faults", "the fault matrix: each fault at several rates against the fault-free run",
                 _faults_arguments))
register(Study("bus-timing", "bus-timing", "mtjsim.studies.bus_timing.study",
               "each law's loop on a modelled CAN bus at several layouts, and where it loses stability"),
         Command("bus-timing", "each law on the modelled CAN wire (bus.timing = wire) at 125 k - 1 Mbit/s and CAN FD: "
                               "the sampled loop's spectral radius, a co-simulation per layout, the bitrate at which "
                               "each loop loses stability", _bus_timing_arguments))
register(Study("demo", "demo", "mtjsim.studies.demo", "the paper's Fig. 4 cases side by side over the bus"),
         Command("demo", "a short table of the paper's Fig. 4 cases (TJ, MTJ, MB 1 and 2) over the bus",
                 _demo_arguments))
register(Study("analyze", "analyze", "mtjsim.studies.analyze",
               "the linearised error dynamics of a scenario's law, checked against the co-simulation"),
         Command("analyze", "linearised error dynamics of the scenario's law (python-control)", _analyze_arguments))
register(Study("sweep", "sweep", "mtjsim.studies.sweep_run", "a sweep or Monte Carlo of a scenario's runs on dask"),
         Command("sweep", "a sweep or Monte Carlo of scenario runs on dask (a local cluster, or an existing one by "
                          "--scheduler)", _sweep_arguments))
