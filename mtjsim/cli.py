"""The ``mtjsim`` command line: an explicit list of subcommands, each a small function over the engine
(:mod:`mtjsim.engine`: run, the nodes, dbc, fmu build, scenarios, key), and a subcommand for every study
the study registry holds (:mod:`mtjsim.studies.registry`: paper, faults, demo, analyze, sweep). Nothing
imports this module but ``python -m mtjsim`` and the ``mtjsim`` script.

Exit status: 0 success, 2 bad input (the message names what is wrong), 1 a run that failed, 130
interrupted (Ctrl-C or SIGTERM: what was written is marked partial).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from mtjsim import __version__
from mtjsim.engine.errors import BadInput, RunFailed, report
from mtjsim.studies.registry import SET_HELP, default_out, scenario_arguments
from plant_fmu.build import available_models, build_fmu


class Interrupted(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C."""


def cmd_fmu_build(args: argparse.Namespace) -> None:
    from mtjsim.engine.outdir import make_folder

    print(build_fmu(args.name, make_folder(Path(args.out))))


def _load(args: argparse.Namespace):
    """The scenario of the command line; its warnings said on stderr."""
    from mtjsim.engine.plan import load_scenario

    scenario = load_scenario(args.scenario, args.set)
    for w in scenario.warnings:
        print(f"mtjsim: warning: {w}", file=sys.stderr)
    return scenario


def _plan(args: argparse.Namespace):
    from mtjsim.engine.plan import make_plan

    return make_plan(_load(args))


def cmd_run(args: argparse.Namespace) -> None:
    from mtjsim.engine import convergence
    from mtjsim.engine.execute import run

    plan = _plan(args)
    out = Path(args.out) if args.out else default_out(args.scenario)
    r = run(plan, out, plots=not args.no_plots, progress=True)
    if r.interrupted:
        raise KeyboardInterrupt(f"partial results ({r.log.rows} of {plan.ticks} ticks) written to {out}")
    if not r.ok:
        raise RunFailed(f"{r.failure}; partial results ({r.log.rows} of {plan.ticks} ticks) written to {out}")
    summary = r.summary
    steady = summary["rms_error_steady_m"]
    where = "in process" if summary["engine"] == "inproc" else f"over {summary.get('interface', 'the bus')}"
    print(f"{out}: {summary['law']} {summary['ticks']} ticks, {summary['engine']} engine {where}, "
          f"rms error {summary['rms_error_m']:.3e} m "
          f"(steady {'-' if steady is None else f'{steady:.3e}'} m), max {summary['max_error_m']:.3e} m, "
          f"energy {summary['energy_J']:.1f} J, {summary['real_time_factor']:.0f}x real time")
    check = summary.get("convergence")
    if check and check["converged"]:
        apart = check["change"].get("energy_J")
        print(f"{out}: converged in its substep: {check['substep'] * 1e3:g} ms against "
              f"{check['halved_substep'] * 1e3:g} ms (energy "
              f"{'not measured' if apart is None else f'{apart * 100:.2g} % apart'}; {check['folder']})")
    if summary["degraded"]:
        reasons = summary["degraded_reasons"]
        text = "; ".join(reasons)
        if args.strict or plan.scenario.timing.strict:
            raise RunFailed(f"degraded run (--strict): {text}; results written to {out}")
        unconverged = convergence.reason(summary)
        if unconverged:
            print(f"mtjsim: warning: {unconverged} (results written to {out})", file=sys.stderr)
        rig = "; ".join(r for r in reasons if r != unconverged)
        if rig:
            print(f"mtjsim: warning: degraded run, its figures are not those of a healthy rig: {rig}", file=sys.stderr)


def cmd_scenarios(args: argparse.Namespace) -> None:
    from mtjsim import scenarios

    if args.keys:
        from mtjsim.engine.scenario import keys_markdown

        sys.stdout.write(keys_markdown())
        return
    shipped = scenarios.shipped()
    width = max(map(len, shipped), default=0) + 1
    for name, path in shipped.items():
        print(f"{name:{width}} {scenarios.description(path)}")


def _node(args: argparse.Namespace, role: str) -> int:
    from mtjsim.engine.node import node_main

    return node_main(role, _load(args), Path(args.node_out) if args.node_out else None, quiet=args.quiet)


def cmd_plant(args: argparse.Namespace) -> int:
    return _node(args, "plant")


def cmd_controller(args: argparse.Namespace) -> int:
    return _node(args, "controller")


def cmd_dbc(args: argparse.Namespace) -> None:
    from mtjsim import scenarios
    from mtjsim.engine.plan import codec, load_scenario, plant_spec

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
        from mtjsim.engine.outdir import make_folder

        out = Path(args.out)
        if out.is_dir():
            raise BadInput(f"--out {out}: is a folder; give a file name (e.g. {out / 'bus.dbc'})")
        make_folder(out.parent, "--out")
        out.write_text(text)
        print(out)
    else:
        sys.stdout.write(text)


def _neutral_sets() -> list[str]:
    """Overrides that make example1.toml's per-axis values fit any model (one value for every axis)."""
    return ["controller.kp=30", "controller.kd=60", "controller.e_max=1000", "controller.edot_max=1000",
            "actuators.tau_max=inf", "trajectory.kind=hold", "trajectory.point=0"]


def cmd_replay(args: argparse.Namespace) -> int:
    """Replays a recorded run (mtjsim.engine.replay): prints the outcome; 0 within tolerance, 1 beyond it."""
    from mtjsim.engine.replay import default_out, parse_tolerance, replay

    log = Path(args.log)
    out = Path(args.out) if args.out else default_out(log, args.role)
    r = replay(log, args.role, scenario=args.scenario, overrides=args.set, tolerance=parse_tolerance(args.tolerance),
               out=out, plots=not args.no_plots)
    print("\n".join(r.lines()), flush=True)
    if not r.ok:
        div = r.divergence
        assert div is not None
        print(f"mtjsim: replay diverged: tick {div.tick}, signal {div.signal}", file=sys.stderr)
    return r.exit_status


def cmd_study(args: argparse.Namespace) -> None:
    """Any registered study (mtjsim.studies.registry): its outcome through the kit's one printer."""
    from mtjsim.studies import registry
    from mtjsim.studies.kit import print_outcome

    print_outcome(registry.run(args))


def cmd_key(args: argparse.Namespace) -> None:
    from bridge import secoc

    path = Path(args.file)
    if path.exists():
        raise BadInput(f"{path}: exists already; a key file is never overwritten (remove it first)")
    try:
        secoc.new_key_file(path, args.mac)
    except OSError as exc:
        raise BadInput(f"{path}: cannot create the key file: {exc.strerror or exc}") from None
    key = secoc.read_key_file(path, args.mac)
    print(f"{path}: new {args.mac} key, id {key.key_id} (mode 0600; give both nodes "
          f"--set 'security.key_file=\"{path}\"' or {secoc.ENV_KEY_FILE}={path})")


def _parser() -> argparse.ArgumentParser:
    from mtjsim.engine.scenario import keys_text
    from mtjsim.studies import registry

    ap = argparse.ArgumentParser(
        prog="mtjsim",
        description="Co-simulation of TJ / MTJ / CT robot control with FMU plants. "
        "Without a subcommand: the reproduction of the paper's Example 1 over a real bus (mtjsim paper example1).",
        epilog=registry.listing(), formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"mtjsim {__version__}")
    ap.set_defaults(func=cmd_study, study_command="paper", example="example1", duration=20.0, out="out/paper",
                    interface="auto", quick=False)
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
    scenario_arguments(run, "out/<scenario name>")
    run.add_argument("--no-plots", action="store_true", help="skip report.md's plots")
    run.add_argument("--strict", action="store_true",
                     help="a degraded run (see timing.strict; a continuous run not converged in its substep, "
                          "timing.substep_check) fails with exit 1")
    run.set_defaults(func=cmd_run)

    scen = sub.add_parser("scenarios", help="list the shipped scenarios (found by name from anywhere)")
    scen.add_argument("--keys", action="store_true", help="print every scenario key as a Markdown table instead")
    scen.set_defaults(func=cmd_scenarios)

    registry.add_commands(sub)  # the studies: paper, faults, demo, and any registered
    for name in (c.name for c in registry.commands()):
        sub.choices[name].set_defaults(func=cmd_study)

    for role, func, text in (("plant", cmd_plant, "the plant node alone: the FMU on the bus (the rig side)"),
                             ("controller", cmd_controller, "the controller node alone: the law on the bus")):
        node = sub.add_parser(role, help=text)
        scenario_arguments(node)
        node.add_argument("--node-out", metavar="DIR", help="write this node's logs and figures here")
        node.add_argument("--quiet", action="store_true", help="no start and end lines on stderr")
        node.set_defaults(func=func)

    rp = sub.add_parser("replay", help="replay a recorded run open loop: one side again from the other's frames",
                        description="Feeds a recorded run's plant frames to a fresh controller (--role controller) "
                        "or its commands to a fresh plant (--role plant) and compares what it sends with the recorded "
                        "frames, signal by signal. Exit 0 within tolerance, 1 beyond it, 2 for a log that is not a "
                        "run of the scenario (docs/replay.md).")
    rp.add_argument("log", metavar="LOG", help="the run's CAN log (bus.blf, bus.asc, ...), its ticks.csv (an "
                                               "in-process run), or its folder")
    rp.add_argument("--role", required=True, choices=["controller", "plant"], help="the side run again")
    rp.add_argument("--scenario", metavar="FILE", help="the run's scenario (default: scenario.json beside the log)")
    rp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help=SET_HELP + " (e.g. a changed gain of the replayed controller)")
    rp.add_argument("--tolerance", action="append", default=[], metavar="[SIGNAL=]NUMBER",
                    help="largest |replayed - recorded| taken as equal, in the signal's DBC unit: one NUMBER for "
                         "every signal or SIGNAL=NUMBER (repeatable); default: each signal's resolution (DBC scale)")
    rp.add_argument("--out", metavar="DIR", help="write replay.md, replay.json, replay.png here (default: "
                                                 "replay-ROLE/ beside the log)")
    rp.add_argument("--no-plots", action="store_true", help="skip replay.png")
    rp.set_defaults(func=cmd_replay)

    dbc = sub.add_parser("dbc", help="the CAN database (DBC) of a model or a scenario")
    dbc.add_argument("name", metavar="NAME", help="model name, or a scenario (its actuators, bus.fd)")
    dbc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    dbc.add_argument("--out", metavar="FILE", help="write to FILE (default: stdout)")
    dbc.set_defaults(func=cmd_dbc)

    key = sub.add_parser("key", help="write a new random key for the frames' authentication (mode 0600)")
    key.add_argument("file", metavar="FILE", help="the key file to create (never overwritten)")
    key.add_argument("--mac", default="aes-cmac", choices=["aes-cmac", "hmac-sha256"], help="security.mac")
    key.set_defaults(func=cmd_key)

    return ap


def _sigterm(signum, frame) -> None:
    raise Interrupted()


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    func: Callable[[argparse.Namespace], int | None] = args.func
    if func not in (cmd_plant, cmd_controller):  # a node handles SIGTERM itself (mtjsim.engine.node)
        signal.signal(signal.SIGTERM, _sigterm)
    try:
        return func(args) or 0
    except BaseException as exc:  # one mapping for every command and the nodes alike (mtjsim.engine.errors)
        return report(exc)


if __name__ == "__main__":
    sys.exit(main())
