"""The ``mtjsim`` command line: an explicit list of subcommands, each a small function.

Exit status: 0 success, 2 bad input (the message names what is wrong), 1 a run that failed.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from cosim.errors import BadInput, RunFailed
from cosim.scenario import ScenarioError
from plant_fmu.build import BuildError, UnknownModelError, available_models, build_fmu


def cmd_fmu_build(args: argparse.Namespace) -> None:
    print(build_fmu(args.name, Path(args.out)))


def cmd_run(args: argparse.Namespace) -> None:
    from cosim.assembly import load_scenario
    from cosim.run import run

    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out) if args.out else Path("out") / Path(args.scenario).stem
    summary = run(scenario, out)
    steady = summary["rms_error_steady_m"]
    print(f"{out}: {summary['law']} {summary['ticks']} ticks, rms error {summary['rms_error_m']:.3e} m "
          f"(steady {'-' if steady is None else f'{steady:.3e}'} m), max {summary['max_error_m']:.3e} m, "
          f"energy {summary['energy_J']:.1f} J, {summary['real_time_factor']:.0f}x real time")


def _node_setup(args: argparse.Namespace):
    """Scenario, plant spec, codec and an open link for a node started on its own (or by the runner)."""
    import signal
    from dataclasses import replace

    from bridge import bus as busmod
    from bridge.link import Link, NodeStop
    from cosim import assembly

    def stop(signum, frame):
        raise NodeStop()

    signal.signal(signal.SIGTERM, stop)
    scenario = assembly.load_scenario(args.scenario, args.set)
    if scenario.bus.interface in ("inproc", "virtual"):
        raise BadInput(f"bus.interface={scenario.bus.interface} runs inside one process: use mtjsim run")
    spec = assembly.plant_spec(scenario, build=args.role == "plant" and not args.fmu)
    if args.fmu:
        spec = replace(spec, fmu=Path(args.fmu))
    codec = assembly.codec(scenario, spec)
    config = busmod.resolve(assembly.bus_config(scenario), fresh=False)
    receive = codec.ctrl_ids if args.role == "plant" else codec.plant_ids
    try:
        link = Link(busmod.open_bus(config, receive), codec, receive, assembly.frame_faults(scenario, args.role))
    except busmod.BusError as exc:
        raise RunFailed(str(exc)) from None
    out = Path(args.node_out) if args.node_out else None
    return scenario, spec, codec, link, out


def _node_exit(role: str, ending: str) -> None:
    if ending != "done":
        raise RunFailed(f"{role} node: {ending}")


def cmd_plant(args: argparse.Namespace) -> None:
    from cosim import assembly
    from plant_fmu.node import run_plant_node

    args.role = "plant"
    scenario, spec, codec, link, out = _node_setup(args)
    try:
        ending, _ = run_plant_node(assembly.plant_node_config(scenario, spec, out), codec, link)
    finally:
        link.bus.shutdown()
    _node_exit("plant", ending)


def cmd_controller(args: argparse.Namespace) -> None:
    from controller.node import run_controller_node
    from cosim import assembly

    args.role = "controller"
    scenario, spec, codec, link, out = _node_setup(args)
    law, trajectory = assembly.make_controller(scenario, spec)
    try:
        ending, _ = run_controller_node(assembly.controller_node_config(scenario, out), codec, link, law,
                                        trajectory)
    finally:
        link.bus.shutdown()
    _node_exit("controller", ending)


def cmd_dbc(args: argparse.Namespace) -> None:
    from cosim import assembly

    if args.name.endswith(".toml"):
        scenario = assembly.load_scenario(args.name, args.set)
    else:
        available = available_models()
        if args.name not in available:
            raise BadInput(f"unknown model {args.name!r}; valid: {', '.join(available)} or a scenario .toml")
        base = Path(__file__).resolve().parents[1] / "scenarios" / "example1.toml"
        scenario = assembly.load_scenario(base, [f"plant.fmu={args.name}", *_neutral_sets(), *args.set])
    text = assembly.codec(scenario, assembly.plant_spec(scenario, build=False)).text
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
    from cosim.analyze import analyse
    from cosim.assembly import load_scenario

    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out) if args.out else Path("out") / f"{Path(args.scenario).stem}-analysis"
    r = analyse(scenario, out, delay=True if args.delay else None, check=not args.no_check)
    verdict = "stable" if r["stable"] else "UNSTABLE"
    extra = f", k_boundary {r['k_boundary']:.6f}" if "k_boundary" in r else ""
    print(f"{out}: {r['law']} at dt = {r['dt'] * 1e3:g} ms: spectral radius {r['spectral_radius']:.6f} "
          f"({verdict}){extra}")


def cmd_paper(args: argparse.Namespace) -> None:
    from cosim.paper import Options, claims_table, reproduce

    if args.example != "example1":
        raise BadInput(f"mtjsim paper {args.example}: only example1 is reproduced so far (the free-flyer of "
                       "Example 2 has no model yet)")
    out = Path(args.out)
    opts = Options(duration=args.duration, interface=args.interface, evidence=not args.quick, noise=not args.quick)
    print(f"Reproducing the paper's Example 1 over the bus ({args.interface}), {args.duration:g} s per case "
          f"-> {out}/ ...", flush=True)
    r = reproduce(out, opts)
    print("\n".join(claims_table(r["claims"])))
    for c in r["claims"]:
        if c.get("why"):
            print(f"- {c['id']}: {c['why']}")
    print(f"report: {out / 'example1.md'} (and example1.html, example1.json)")


def cmd_demo(args: argparse.Namespace) -> None:
    from cosim.demo import run_demo

    run_demo(Path(args.out), duration=args.duration)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mtjsim",
        description="Co-simulation of TJ / MTJ / CT robot control with FMU plants. "
        "Without a subcommand: the reproduction of the paper's Example 1 over a real bus (mtjsim paper example1).",
    )
    ap.set_defaults(func=cmd_paper, example="example1", duration=20.0, out="out/paper", interface="auto",
                    quick=False)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    fmu = sub.add_parser("fmu", help="plant FMUs")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", metavar="ACTION", required=True)
    build = fmu_sub.add_parser("build", help="build NAME.fmu from plant_fmu/models/NAME.xml")
    build.add_argument("name", metavar="NAME", help=f"model name ({', '.join(available_models())})")
    build.add_argument("--out", default=".", metavar="DIR", help="output directory (default: .)")
    build.set_defaults(func=cmd_fmu_build)

    run = sub.add_parser("run", help="run one co-simulation of a scenario")
    run.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    run.add_argument("--out", metavar="DIR", help="output directory (default: out/<scenario name>)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario key (dotted name; the value is a TOML literal, a bare word "
                          "is a string), e.g. --set controller.law=tj --set 'controller.kp=[30,30]'")
    run.set_defaults(func=cmd_run)

    paper = sub.add_parser("paper", help="reproduce a paper example: its figures, claims and energies")
    paper.add_argument("example", choices=["example1", "example2"])
    paper.add_argument("--out", default="out/paper", metavar="DIR", help="output directory (default out/paper)")
    paper.add_argument("--duration", type=float, default=20.0, help="simulated seconds per case (default 20)")
    paper.add_argument("--interface", default="auto", help="bus.interface for the runs (default auto)")
    paper.add_argument("--quick", action="store_true", help="the runs and claims only: no extra evidence, no noise")
    paper.set_defaults(func=cmd_paper)

    analyze = sub.add_parser("analyze", help="linearised error dynamics of the scenario's law (python-control)")
    analyze.add_argument("scenario", metavar="SCENARIO")
    analyze.add_argument("--out", metavar="DIR", help="output directory (default: out/<scenario>-analysis)")
    analyze.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    analyze.add_argument("--delay", action="store_true", help="one tick of transport delay (realtime CAN path)")
    analyze.add_argument("--no-check", action="store_true", help="skip the checks against the co-simulation")
    analyze.set_defaults(func=cmd_analyze)

    for role, func, text in (("plant", cmd_plant, "the plant node alone: the FMU on the bus (the rig side)"),
                             ("controller", cmd_controller, "the controller node alone: the law on the bus")):
        node = sub.add_parser(role, help=text)
        node.add_argument("scenario", metavar="SCENARIO")
        node.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
        node.add_argument("--node-out", metavar="DIR", help="write this node's log and figures here")
        node.add_argument("--fmu", metavar="FILE", help="plant: use this FMU file (default: build plant.fmu)")
        node.set_defaults(func=func)

    dbc = sub.add_parser("dbc", help="the CAN database (DBC) of a model or a scenario")
    dbc.add_argument("name", metavar="NAME", help="model name, or a scenario .toml (its actuators, bus.fd)")
    dbc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    dbc.add_argument("--out", metavar="FILE", help="write to FILE (default: stdout)")
    dbc.set_defaults(func=cmd_dbc)

    demo = sub.add_parser("demo", help="the embedded default: the paper's Example 1, Fig. 4 cases")
    demo.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    demo.add_argument("--out", default="out/demo", metavar="DIR", help="output directory (default out/demo)")
    demo.set_defaults(func=cmd_demo)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    func: Callable[[argparse.Namespace], None] = args.func
    try:
        func(args)
    except (BadInput, UnknownModelError, ScenarioError) as exc:
        print(f"mtjsim: error: {exc}", file=sys.stderr)
        return 2
    except (RunFailed, BuildError) as exc:
        print(f"mtjsim: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("mtjsim: interrupted", file=sys.stderr)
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
