"""One node of the CAN engine, from a plan: open its end of the bus and run it.

The CAN engine runs both nodes this way (as child processes given the resolved ``scenario.json``, or
as threads over the ``virtual`` bus); ``mtjsim plant`` / ``mtjsim controller`` run one of them alone,
for a split HIL set-up.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from bridge import bus as busmod
from bridge.framelog import FrameRecords
from bridge.impairments import FrameFaults
from bridge.link import Link, LossyBus
from bridge.poll import PollGovernor
from controller.node import run_controller_node
from mtjsim.engine.errors import BadInput
from mtjsim.engine.plan import RunPlan, check_bus_here
from mtjsim.engine.plan import security as node_security
from plant_fmu.node import run_plant_node

ROLES = ("plant", "controller")


def open_link(plan: RunPlan, role: str, config: busmod.BusConfig | None = None) -> Link:
    """This node's end of the (resolved) bus: it receives the other side's IDs. BusError if it cannot."""
    codec = plan.codec.for_node()
    if config is None:
        config = busmod.resolve(plan.bus, fresh=False)
    receive = codec.ctrl_ids if role == "plant" else codec.plant_ids
    security = node_security(plan.scenario, codec, role)  # before the bus opens: a missing key is bad input (exit 2)
    opened = busmod.open_bus(config, codec.plant_ids | codec.ctrl_ids)  # its own too: a third party's frames on
    # them are counted (bridge.link's foreign_frames), and at start-up they tell a twin (bridge.twins)
    loss = plan.scenario.bus.rx_loss
    bus = LossyBus(opened, loss, seed=plan.scenario.noise.seed * 7 + (role == "plant")) if loss > 0 else opened
    poll = PollGovernor(0.0 if config.interface == "virtual" else plan.scenario.bus.poll_us * 1e-6)
    rates, seed = plan.fault_rates[role]
    # what it records of third parties: the frames on its peer's IDs that never verify, and (the plant alone, as
    # both see them) the frames on IDs of no node's, up to bus.foreign_log_max (bridge.framelog)
    records = FrameRecords(run_ids=codec.plant_ids | codec.ctrl_ids, others=role == "plant",
                           foreign_max=plan.scenario.bus.foreign_log_max)
    return Link(bus, codec, receive, FrameFaults(rates, seed), records=records, security=security, poll=poll)


def run_node(plan: RunPlan, role: str, out: Path | None, config: busmod.BusConfig | None = None,
             ) -> tuple[str, dict]:
    """Runs the `role` node of the plan to its end; returns (ending, figures). The bus is closed after."""
    if role not in ROLES:
        raise BadInput(f"unknown node {role!r}; valid: {', '.join(ROLES)}")
    check_bus_here(plan.scenario)
    link = open_link(plan, role, config)
    try:
        if role == "plant":
            return run_plant_node(replace(plan.plant_node, out=out), link.codec, link)
        return run_controller_node(replace(plan.controller_node, out=out), link.codec, link, plan.law,
                                   plan.reference)
    finally:
        link.bus.shutdown()
