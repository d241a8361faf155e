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


def cmd_demo(args: argparse.Namespace) -> None:
    from cosim.demo import run_demo

    run_demo(Path(args.out), duration=args.duration)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mtjsim",
        description="Co-simulation of TJ / MTJ / CT robot control with FMU plants. "
        "Without a subcommand: the demo of the paper's Example 1 arm.",
    )
    ap.set_defaults(func=cmd_demo, duration=10.0, out="out/demo")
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
