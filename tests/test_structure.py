"""The extension points and the shared policies: a new law is one module plus its registration, the
one hold/watchdog policy on both engines, the command-set completion arithmetic, the resolved scenario."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, run

from bridge.e2e import COUNTER_MODULUS, counter_for, counter_recent, tick_of
from bridge.hold import CommandHold
from controller.law import LAWS, register
from controller.tj import TransposeJacobian
from mtjsim.engine.plan import load_scenario
from mtjsim.engine.results import read_ticks
from mtjsim.engine.scenario import ScenarioError, schema

NAN_TICKS = range(50, 60)  # ten ticks without a valid command: longer than the watchdog's five


class NanWindow(TransposeJacobian):
    """TJ that gives a non-finite command on NAN_TICKS (a law that fails now and then)."""

    name = "test_nan_window"
    description = "TJ with a non-finite command on ticks 50-59 (a test law)"

    def compute(self, t, q, qd, ref, memory):
        out, memory = super().compute(t, q, qd, ref, memory)
        if round(t / self.config.dt) in NAN_TICKS:
            out = type(out)(**{**out.__dict__, "tau": np.full_like(out.tau, np.nan)})
        return out, memory


@pytest.fixture(scope="module")
def nan_law():
    register(NanWindow)
    yield NanWindow.name
    LAWS.pop(NanWindow.name)


def test_a_new_law_is_its_class_plus_registration(nan_law):
    s = load_scenario(EXAMPLE1, [f"controller.law={nan_law}", "engine=inproc"])
    assert s.controller.law == nan_law  # the schema's choices are the registry's, as registered now
    assert any(r["key"] == "controller.law" and nan_law in r["choices"] for r in schema())
    with pytest.raises(ScenarioError, match="'pid' is not one of"):
        load_scenario(EXAMPLE1, ["controller.law=pid"])


def test_hold_policy_unit():
    hold = CommandHold(2, watchdog_ticks=3)
    a = np.array([1.0, 2.0])
    assert hold.update(0, None)[1] == 1 and not hold.tripped  # before any command: n + 1 ticks past it
    np.testing.assert_array_equal(hold.update(1, a)[0], a)
    taus = [hold.update(n, None) for n in (2, 3, 4, 5)]
    assert [age for _, age in taus] == [1, 2, 3, 4]
    np.testing.assert_array_equal(taus[1][0], a)  # held
    np.testing.assert_array_equal(taus[2][0], [0.0, 0.0])  # zero from the watchdog limit on
    assert hold.trips == 1 and hold.tripped
    assert hold.update(6, a)[1] == 0 and not hold.tripped
    hold.update(9, None)
    assert hold.trips == 2  # a second trip after recovering counts again


def test_one_watchdog_policy_on_both_engines(tmp_path, nan_law):
    sets = [f"controller.law={nan_law}", "controller.kp=[60,60]", "controller.kd=[120,120]", "timing.duration=1"]
    inproc = run(load_scenario(EXAMPLE1, [*sets, "engine=inproc"]), tmp_path / "inproc", plots=False)
    can = run(load_scenario(EXAMPLE1, [*sets, "bus.interface=virtual"]), tmp_path / "can", plots=False)
    assert (tmp_path / "inproc" / "ticks.csv").read_bytes() == (tmp_path / "can" / "ticks.csv").read_bytes()
    t = read_ticks(tmp_path / "can" / "ticks.csv")
    ages = t["cmd_age"][list(NAN_TICKS)]
    np.testing.assert_array_equal(ages, np.arange(1, 11))
    held = [n for n in NAN_TICKS if t["cmd_age"][n] < 5]
    zero = [n for n in NAN_TICKS if t["cmd_age"][n] >= 5]
    for n in held:  # the last valid command, held
        assert t["tau[1]"][n] == t["tau[1]"][NAN_TICKS[0] - 1] and t["tau[2]"][n] == t["tau[2]"][NAN_TICKS[0] - 1]
    assert all(t["tau[1]"][n] == 0.0 == t["tau[2]"][n] for n in zero)
    assert t["cmd_age"][NAN_TICKS[-1] + 1] == 0  # the run goes on with the next valid command
    for summary in (inproc, can):
        assert summary["watchdog_trips"] == 1 and summary["nonfinite_commands"] == 10 and not summary["partial"]
    assert can["no_command_ticks"] == 10  # the controller said so for each: the plant did not wait


def test_command_set_completion_arithmetic():
    # a set's counter names the newest tick with that counter at or before the plant's tick
    for tick in (0, 5, 15, 16, 17, 1000, 2**31):
        for back in range(COUNTER_MODULUS):
            if back <= tick:
                assert tick_of(counter_for(tick - back), tick) == tick - back
    assert counter_recent(counter_for(98), counter_for(100)) and counter_recent(counter_for(100), counter_for(100))
    assert not counter_recent(counter_for(90), counter_for(100))  # 10 behind: a stale half, dropped
    assert not counter_recent(counter_for(101), counter_for(100))  # ahead: not recent but new


def test_plant_completes_a_set_only_from_its_whole_frames_and_never_goes_back(two_link_fmu):
    from bridge.codec import Codec
    from bridge.dbc import Layout, dbc_text
    from bridge.link import Link
    from plant_fmu.node import PlantNode, PlantNodeConfig

    layout = Layout(3, 3, False, (10.0, 10.0, 10.0))  # 3 torques of 24 bits: two command frames
    codec = Codec(layout, dbc_text(layout, [""] * 3, [""] * 3, [""] * 3))
    assert len(codec.command_msgs) == 2

    class NoBus:
        def send(self, msg):
            pass

        def recv(self, timeout=None):
            return None

    cfg = PlantNodeConfig(fmu=two_link_fmu, dt=0.01, ticks=10, start_values={}, q_std=np.zeros(3),
                          qd_std=np.zeros(3), seed=0, tau_max=np.full(3, math.inf))
    node = PlantNode(cfg, codec, Link(NoBus(), codec, codec.ctrl_ids))

    def deliver(tick, tau):
        for msg in codec.commands(tick, np.array(tau)):
            node.handle(codec.decode(msg))

    node.tick = 20
    first, second = codec.commands(20, np.array([1.0, 2.0, 3.0]))
    node.handle(codec.decode(first))
    assert node.newest_cmd_tick == -1  # half a set is not a command
    node.handle(codec.decode(second))
    assert node.newest_cmd_tick == 20
    np.testing.assert_allclose(node.newest_cmd, [1.0, 2.0, 3.0], atol=1e-5)  # as quantised by the frames
    node.tick = 21
    deliver(19, [9.0, 9.0, 9.0])  # an older set completing late: never go back in time
    assert node.newest_cmd_tick == 20 and node.link.monitor.rejected["repeated"] == 1
    deliver(21, [4.0, 5.0, 6.0])
    assert node.newest_cmd_tick == 21
    np.testing.assert_allclose(node.newest_cmd, [4.0, 5.0, 6.0], atol=1e-5)


def test_nodes_run_from_the_resolved_scenario(tmp_path):
    run(load_scenario(EXAMPLE1, ["timing.duration=0.3", "bus.interface=udp_multicast", "noise.q_std=1e-5"]),
        tmp_path, plots=False)
    resolved = json.loads((tmp_path / "nodes" / "scenario.json").read_text())
    assert resolved["bus"]["channel"].startswith("ff11:") and resolved["bus"]["port"] > 0
    assert resolved["plant"]["fmu"].endswith(".fmu") and resolved["noise"]["q_std"] == [1e-5, 1e-5]
    again = load_scenario(tmp_path / "scenario.json")  # a run's scenario.json runs again as it is
    assert again.to_dict() == json.loads((tmp_path / "scenario.json").read_text())


def test_inproc_is_an_engine_not_a_bus():
    with pytest.raises(ScenarioError, match=r'bus\.interface: inproc is an engine, not a bus: use engine = "inproc"'):
        load_scenario(EXAMPLE1, ["bus.interface=inproc"])
    assert load_scenario(EXAMPLE1, ["engine=inproc"]).engine == "inproc"
    with pytest.raises(ScenarioError, match="engine: 'bus' is not one of can, inproc"):
        load_scenario(EXAMPLE1, ["engine=bus"])


def test_a_law_registered_after_import_brings_its_own_keys(tmp_path):
    """The schema sees every registration whenever it happens: a law with an option of its own, registered
    long after the scenario module was imported, is set with --set and reaches the law."""
    import dataclasses

    from bridge.params import param
    from mtjsim.cli import main
    from mtjsim.engine import scenario as scn
    from mtjsim.engine.plan import make_plan

    @dataclasses.dataclass(frozen=True)
    class Options(TransposeJacobian.Options):
        late_gain: float = param(1.0, "float", low=0.0, doc="a test law's own key (scales TJ's command)")

    class LateLaw(TransposeJacobian):
        name = "test_late"
        description = "TJ times controller.late_gain (a test law registered after import)"

        def compute(self, t, q, qd, ref, memory):
            out, memory = super().compute(t, q, qd, ref, memory)
            return dataclasses.replace(out, tau=self.config.options.late_gain * out.tau), memory

    LateLaw.Options = Options
    assert "late_gain" not in {r["key"].split(".")[-1] for r in schema()}
    register(LateLaw)
    try:
        assert any(r["key"] == "controller.late_gain" for r in schema())
        s = load_scenario(EXAMPLE1, ["controller.law=test_late", "controller.late_gain=0.5", "engine=inproc"])
        assert s.controller.late_gain == 0.5 and s.to_dict()["controller"]["late_gain"] == 0.5
        assert make_plan(s).law.config.options.late_gain == 0.5
        with pytest.raises(ScenarioError, match=r"controller\.late_gain: must be ≥ 0"):
            load_scenario(EXAMPLE1, ["controller.late_gain=-1"])
        assert "controller.late_gain" in scn.keys_text()  # mtjsim run --help lists it
        out = tmp_path / "run"
        assert main(["run", str(EXAMPLE1), "--set", "controller.law=test_late", "--set", "controller.late_gain=0",
                     "--set", "engine=inproc", "--set", "timing.duration=0.2", "--no-plots", "--out", str(out)]) == 0
        assert json.loads((out / "scenario.json").read_text())["controller"]["late_gain"] == 0.0
        ticks = read_ticks(out / "ticks.csv")
        assert not np.any(ticks["tau_cmd[1]"]) and not np.any(ticks["tau_cmd[2]"])  # the option reached the law
    finally:
        LAWS.pop(LateLaw.name)
    assert not any(r["key"] == "controller.late_gain" for r in schema())  # and leaves with it
    with pytest.raises(ScenarioError, match="unknown key 'late_gain'"):
        load_scenario(EXAMPLE1, ["controller.late_gain=1"])
