"""The ``mtjsim`` command line: an explicit list of subcommands, each a small function over the engine
(:mod:`cosim`) or a study (:mod:`studies`).

Exit status: 0 success, 2 bad input (the message names what is wrong), 1 a run that failed, 130
interrupted (Ctrl-C or SIGTERM: what was written is marked partial).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from cosim.errors import BadInput, RunFailed
from cosim.scenario import ScenarioError
from mtjsim import __version__
from plant_fmu.build import BuildError, UnknownModelError, available_models, build_fmu

SET_HELP = ("override a scenario key (dotted name; the value is a TOML literal, a bare word is a string), e.g. "
            "--set controller.law=tj --set 'controller.kp=[30,30]'; repeatable; mtjsim run --help lists the keys")


class Interrupted(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C."""


def _default_out(scenario: str, suffix: str = "") -> Path:
    return Path("out") / f"{Path(scenario).stem}{suffix}"


def cmd_fmu_build(args: argparse.Namespace) -> None:
    print(build_fmu(args.name, Path(args.out)))


def _plan(args: argparse.Namespace):
    from cosim.plan import load_scenario, make_plan

    return make_plan(load_scenario(args.scenario, args.set))


def cmd_run(args: argparse.Namespace) -> None:
    from cosim.execute import run

    plan = _plan(args)
    out = Path(args.out) if args.out else _default_out(args.scenario)
    r = run(plan, out, plots=not args.no_plots, progress=True)
    if r.interrupted:
        raise KeyboardInterrupt(f"partial results ({r.log.rows} of {plan.ticks} ticks) written to {out}")
    if not r.ok:
        raise RunFailed(f"{r.failure}; partial results ({r.log.rows} of {plan.ticks} ticks) written to {out}")
    summary = r.summary
    steady = summary["rms_error_steady_m"]
    print(f"{out}: {summary['law']} {summary['ticks']} ticks, rms error {summary['rms_error_m']:.3e} m "
          f"(steady {'-' if steady is None else f'{steady:.3e}'} m), max {summary['max_error_m']:.3e} m, "
          f"energy {summary['energy_J']:.1f} J, {summary['real_time_factor']:.0f}x real time")
    if summary["degraded"]:
        text = "; ".join(summary["degraded_reasons"])
        if args.strict or plan.scenario.timing.strict:
            raise RunFailed(f"degraded run (--strict): {text}; results written to {out}")
        print(f"mtjsim: warning: degraded run, its figures are not those of a healthy rig: {text}", file=sys.stderr)


def cmd_scenarios(args: argparse.Namespace) -> None:
    import scenarios

    for name, path in scenarios.shipped().items():
        print(f"{name:12} {scenarios.description(path)}")


def _node(args: argparse.Namespace, role: str) -> None:
    from bridge import bus as busmod
    from bridge.link import NodeStop
    from cosim.nodes import run_node

    def stop(signum, frame):
        raise NodeStop()

    signal.signal(signal.SIGTERM, stop)
    plan = _plan(args)
    if plan.engine == "inproc" or plan.scenario.bus.interface == "virtual":
        raise BadInput(f"{args.scenario}: a node alone needs a bus other processes share "
                       f"(engine = can, bus.interface not virtual): use mtjsim run for this one")
    config = busmod.resolve(plan.bus_config(), fresh=False)
    if not args.quiet:
        print(f"mtjsim {role}: on {busmod.describe(config)}, waiting for the "
              f"{'controller' if role == 'plant' else 'plant'} ...", file=sys.stderr, flush=True)
    try:
        ending, figures = run_node(plan, role, Path(args.node_out) if args.node_out else None, config)
    except busmod.BusError as exc:
        raise RunFailed(str(exc)) from None
    if ending != "done":
        raise RunFailed(f"{role} node: {ending}")
    if not args.quiet:
        print(f"mtjsim {role}: done, {figures.get('rows', 0)} ticks, {figures.get('frames_tx', 0)} frames sent",
              file=sys.stderr)


def cmd_plant(args: argparse.Namespace) -> None:
    _node(args, "plant")


def cmd_controller(args: argparse.Namespace) -> None:
    _node(args, "controller")


def cmd_dbc(args: argparse.Namespace) -> None:
    import scenarios
    from cosim.plan import codec, load_scenario, plant_spec

    if args.name.endswith((".toml", ".json")) or args.name in scenarios.shipped():
        scenario = load_scenario(args.name, args.set)
    else:
        available = available_models()
        if args.name not in available:
            raise BadInput(f"unknown model {args.name!r}; valid: {', '.join(available)}, a shipped scenario "
                           f"({', '.join(scenarios.shipped())}) or a scenario .toml")
        scenario = load_scenario(scenarios.path("example1"), [f"plant.fmu={args.name}", *_neutral_sets(), *args.set])
    text = codec(scenario, plant_spec(scenario, build=False)).text
    if args.out:
        Path(args.out).write_text(text)
        print(args.out)
    else:
        sys.stdout.write(text)


def _neutral_sets() -> list[str]:
    """Overrides that make example1.toml's per-axis values fit any model (one value for every axis)."""
    return ["controller.kp=30", "controller.kd=60", "controller.e_max=1000", "controller.edot_max=1000",
            "actuators.tau_max=inf", "trajectory.kind=hold", "trajectory.point=0"]


def cmd_analyze(args: argparse.Namespace) -> None:
    from cosim.plan import load_scenario
    from studies.analyze import analyse

    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out) if args.out else _default_out(args.scenario, "-analysis")
    r = analyse(scenario, out, delay=True if args.delay else None, check=not args.no_check)
    verdict = "stable" if r["stable"] else "UNSTABLE"
    extra = f", k_boundary {r['k_boundary']:.6f}" if "k_boundary" in r else ""
    print(f"{out}: {r['law']} at dt = {r['dt'] * 1e3:g} ms: spectral radius {r['spectral_radius']:.6f} "
          f"({verdict}){extra}")


def cmd_paper(args: argparse.Namespace) -> None:
    from studies.paper_example1 import Options, claims_table, reproduce
    from studies.readings import QUICK_FINEST, STEPS, workers_default

    out = Path(args.out)
    jobs = getattr(args, "jobs", None)
    jobs = workers_default() if jobs is None else jobs
    if jobs < 1:
        raise BadInput(f"--jobs: needs at least 1 process, got {jobs}")
    opts = Options(duration=args.duration, interface=args.interface, evidence=not args.quick, noise=not args.quick,
                   identify=not args.quick, design=not args.quick,
                   finest_step=QUICK_FINEST if args.quick else STEPS[-1], workers=jobs)
    print(f"Reproducing the paper's Example 1 over the bus ({args.interface}), {args.duration:g} s per case "
          f"-> {out}/ ...", flush=True)
    r = reproduce(out, opts)
    print("\n".join(claims_table(r["claims"])))
    for c in r["claims"]:
        if c.get("why"):
            print(f"- {c['id']}: {c['why']}")
    print(f"report: {out / 'example1.md'} (and example1.html, example1.json)")
    if r.get("incomplete"):
        print(f"mtjsim: {len(r['incomplete'])} case(s) did not complete: " + "; ".join(r["incomplete"]),
              file=sys.stderr)
        if not any(c.get("measured") is not None for c in r["claims"]):
            raise RunFailed("no case completed: the reproduction can say nothing")


def cmd_demo(args: argparse.Namespace) -> None:
    from studies.demo import run_demo

    run_demo(Path(args.out), duration=args.duration)


def _parser() -> argparse.ArgumentParser:
    from cosim.scenario import keys_text

    ap = argparse.ArgumentParser(
        prog="mtjsim",
        description="Co-simulation of TJ / MTJ / CT robot control with FMU plants. "
        "Without a subcommand: the reproduction of the paper's Example 1 over a real bus (mtjsim paper example1).",
    )
    ap.add_argument("--version", action="version", version=f"mtjsim {__version__}")
    ap.set_defaults(func=cmd_paper, example="example1", duration=20.0, out="out/paper", interface="auto",
                    quick=False)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    fmu = sub.add_parser("fmu", help="plant FMUs")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", metavar="ACTION", required=True)
    build = fmu_sub.add_parser("build", help="build NAME.fmu from plant_fmu/models/NAME.xml")
    build.add_argument("name", metavar="NAME", help=f"model name ({', '.join(available_models())})")
    build.add_argument("--out", default=".", metavar="DIR", help="output directory (default: .)")
    build.set_defaults(func=cmd_fmu_build)

    run = sub.add_parser("run", help="run one co-simulation of a scenario",
                         formatter_class=argparse.RawDescriptionHelpFormatter,
                         epilog="scenario keys (--set KEY=VALUE; defaults after =):\n" + keys_text()
                         + "\n\nbus.interface: auto (vcan0 if up, else udp_multicast on an interface-local "
                           "ff11:: group), virtual, udp_multicast, socketcan, or any python-can interface")
    run.add_argument("scenario", metavar="SCENARIO", help="scenario: a TOML file, a resolved scenario.json, or "
                                                          "the name of a shipped one (mtjsim scenarios)")
    run.add_argument("--out", metavar="DIR", help="output directory (default: out/<scenario name>)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    run.add_argument("--no-plots", action="store_true", help="skip report.md's plots")
    run.add_argument("--strict", action="store_true", help="a degraded run (see timing.strict) fails with exit 1")
    run.set_defaults(func=cmd_run)

    scen = sub.add_parser("scenarios", help="list the shipped scenarios (found by name from anywhere)")
    scen.set_defaults(func=cmd_scenarios)

    paper = sub.add_parser("paper", help="reproduce the paper's Example 1: its figures, claims and energies")
    paper.add_argument("example", choices=["example1"])
    paper.add_argument("--out", default="out/paper", metavar="DIR", help="output directory (default out/paper)")
    paper.add_argument("--duration", type=float, default=20.0, help="simulated seconds per case (default 20)")
    paper.add_argument("--interface", default="auto", help="bus.interface for the runs (default auto)")
    paper.add_argument("--quick", action="store_true", help="the runs and claims only: no extra evidence, no noise, "
                       "no identification nor 10 ms study, continuous ladders stopped at 0.25 ms")
    paper.add_argument("--jobs", type=int, default=None, metavar="N",
                       help="processes for the in-process runs (default: up to 2)")
    paper.set_defaults(func=cmd_paper)

    analyze = sub.add_parser("analyze", help="linearised error dynamics of the scenario's law (python-control)")
    analyze.add_argument("scenario", metavar="SCENARIO")
    analyze.add_argument("--out", metavar="DIR", help="output directory (default: out/<scenario>-analysis)")
    analyze.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    analyze.add_argument("--delay", action="store_true", help="one tick of transport delay (realtime CAN path)")
    analyze.add_argument("--no-check", action="store_true", help="skip the checks against the co-simulation")
    analyze.set_defaults(func=cmd_analyze)

    for role, func, text in (("plant", cmd_plant, "the plant node alone: the FMU on the bus (the rig side)"),
                             ("controller", cmd_controller, "the controller node alone: the law on the bus")):
        node = sub.add_parser(role, help=text)
        node.add_argument("scenario", metavar="SCENARIO")
        node.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
        node.add_argument("--node-out", metavar="DIR", help="write this node's logs and figures here")
        node.add_argument("--quiet", action="store_true", help="no start and end lines on stderr")
        node.set_defaults(func=func)

    dbc = sub.add_parser("dbc", help="the CAN database (DBC) of a model or a scenario")
    dbc.add_argument("name", metavar="NAME", help="model name, or a scenario (its actuators, bus.fd)")
    dbc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    dbc.add_argument("--out", metavar="FILE", help="write to FILE (default: stdout)")
    dbc.set_defaults(func=cmd_dbc)

    demo = sub.add_parser("demo", help="a short table of the paper's Fig. 4 cases (TJ, MTJ, MB 1 and 2) over the bus")
    demo.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    demo.add_argument("--out", default="out/demo", metavar="DIR", help="output directory (default out/demo)")
    demo.set_defaults(func=cmd_demo)
    return ap


def _sigterm(signum, frame) -> None:
    raise Interrupted()


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    func: Callable[[argparse.Namespace], None] = args.func
    if func not in (cmd_plant, cmd_controller):
        signal.signal(signal.SIGTERM, _sigterm)
    try:
        func(args)
    except (BadInput, UnknownModelError, ScenarioError) as exc:
        print(f"mtjsim: error: {exc}", file=sys.stderr)
        return 2
    except (RunFailed, BuildError) as exc:
        print(f"mtjsim: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        detail = f": {exc}" if str(exc) else ""
        print(f"mtjsim: interrupted{detail}", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not the user's input: say what happened, keep the traceback on request
        if os.environ.get("MTJSIM_DEBUG"):
            traceback.print_exc()
        print(f"mtjsim: failed: internal error: {type(exc).__name__}: {exc} (MTJSIM_DEBUG=1 for the traceback)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
