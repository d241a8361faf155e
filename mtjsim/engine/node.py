"""A node's own entry point: :func:`node_main` runs one node (the plant or the controller) of a resolved
scenario to its end and returns its exit status. The CAN engine starts its nodes through it (forked from
the runner, or spawned as ``python -m mtjsim.engine.node ROLE SCENARIO.json --out DIR``); ``mtjsim plant``
and ``mtjsim controller`` (a split HIL set-up) delegate to it. It never raises: every ending is an exit
status (:func:`mtjsim.engine.errors.report`: 0 done, 2 bad input, 1 a failed run, 130 interrupted), and
SIGTERM stops the node cleanly (its logs are written, marked partial).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from bridge import bus as busmod
from bridge.link import STOP_SIGNAL
from mtjsim.engine.errors import BadInput, RunFailed, report
from mtjsim.engine.nodes import ROLES, run_node
from mtjsim.engine.plan import RunPlan, load_scenario, make_plan
from mtjsim.engine.scenario import Scenario


def node_main(role: str, scenario: RunPlan | Scenario | str | Path, out: Path | None = None, *, quiet: bool = True,
              prog: str = "mtjsim") -> int:
    """Runs the `role` node of `scenario` (a plan made already, as a forked node inherits it; a resolved
    :class:`Scenario`; or a scenario file such as the ``scenario.json`` the engine writes) on the bus it
    names; its logs and figures go into `out`. Returns the exit status (a node stopped by SIGTERM or Ctrl-C:
    130); what went wrong is said on stderr."""
    if threading.current_thread() is threading.main_thread():
        STOP_SIGNAL.arm()
        signal.signal(signal.SIGTERM, STOP_SIGNAL)
        signal.signal(signal.SIGINT, STOP_SIGNAL)
    try:
        if role not in ROLES:
            raise BadInput(f"unknown node {role!r}; valid: {', '.join(ROLES)}")
        if isinstance(scenario, RunPlan):
            plan = scenario
        else:
            plan = make_plan(scenario if isinstance(scenario, Scenario) else load_scenario(scenario))
        s = plan.scenario
        if plan.engine == "inproc" or s.bus.interface == "virtual":
            raise BadInput(f"{s.source}: a node alone needs a bus other processes share "
                           f"(engine = can, bus.interface not virtual): use mtjsim run for this one")
        config = busmod.resolve(plan.bus, fresh=False)
        if not quiet:
            print(f"{prog} {role}: on {busmod.describe(config)}, waiting for the "
                  f"{'controller' if role == 'plant' else 'plant'} ...", file=sys.stderr, flush=True)
        ending, figures = run_node(plan, role, out, config)
        if ending.startswith("stopped"):  # SIGTERM or Ctrl-C: an interrupt, its logs written (partial)
            raise KeyboardInterrupt(f"{role} node {ending}")
        if ending != "done":
            raise RunFailed(f"{role} node: {ending}")
        if not quiet:
            print(f"{prog} {role}: done, {figures.get('rows', 0)} ticks, {figures.get('frames_tx', 0)} frames sent",
                  file=sys.stderr)
        return 0
    except BaseException as exc:  # every ending is an exit status, said on stderr
        return report(exc, prog)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mtjsim.engine.node",
                                 description="one node of a resolved scenario (as the CAN engine starts it)")
    ap.add_argument("role", choices=ROLES)
    ap.add_argument("scenario", help="a resolved scenario.json (or any scenario file)")
    ap.add_argument("--out", help="write the node's logs and figures here")
    ap.add_argument("--verbose", action="store_true", help="a start and an end line on stderr")
    args = ap.parse_args(argv)
    return node_main(args.role, args.scenario, Path(args.out) if args.out else None, quiet=not args.verbose)


if __name__ == "__main__":
    sys.exit(main())
