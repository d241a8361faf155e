"""The ``mtjsim`` command line: an explicit list of subcommands, each a small function.

Exit status: 0 success, 2 bad input (the message names what is wrong), 1 a run that failed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from plant_fmu.build import BuildError, UnknownModelError, available_models, build_fmu


class BadInput(Exception):
    """Bad input from the user: exit status 2."""


class RunFailed(Exception):
    """The run itself failed: exit status 1."""


def cmd_fmu_build(args: argparse.Namespace) -> None:
    print(build_fmu(args.name, Path(args.out)))


def cmd_demo(args: argparse.Namespace) -> None:
    from cosim.demo import run_demo

    run_demo(duration=args.duration)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mtjsim",
        description="Co-simulation of TJ / MTJ / CT robot control with FMU plants. "
        "Without a subcommand: the demo of the paper's Example 1 arm.",
    )
    ap.set_defaults(func=cmd_demo, duration=10.0)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    fmu = sub.add_parser("fmu", help="plant FMUs")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", metavar="ACTION", required=True)
    build = fmu_sub.add_parser("build", help="build NAME.fmu from plant_fmu/models/NAME.xml")
    build.add_argument("name", metavar="NAME", help=f"model name ({', '.join(available_models())})")
    build.add_argument("--out", default=".", metavar="DIR", help="output directory (default: .)")
    build.set_defaults(func=cmd_fmu_build)

    demo = sub.add_parser("demo", help="the embedded default: simulate the paper's Example 1 arm")
    demo.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    demo.set_defaults(func=cmd_demo)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    func: Callable[[argparse.Namespace], None] = args.func
    try:
        func(args)
    except (BadInput, UnknownModelError) as exc:
        print(f"mtjsim: error: {exc}", file=sys.stderr)
        return 2
    except (RunFailed, BuildError) as exc:
        print(f"mtjsim: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("mtjsim: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
