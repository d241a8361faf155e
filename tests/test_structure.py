"""The extension points and the shared policies: a new law is one module plus its registration, a new
frame protection is its class plus registration and brings its own counter, the one hold/watchdog policy on
both engines, the command-set completion arithmetic, the resolved scenario."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, run

from bridge.dbc import ID_COMMAND
from bridge.e2e import E2EProfile2
from bridge.errors import BadInput
from bridge.hold import CommandHold
from bridge.protection import PROTECTIONS, make_protection
from bridge.protection import register as register_protection
from controller.law import LAWS, register
from controller.tj import TransposeJacobian
from mtjsim.engine.plan import load_scenario, make_plan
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


class Counter3(E2EProfile2):
    """Profile 2's CRC with a 3-bit counter (a test protection: a narrower counter than E2E's)."""

    name = "test_counter3"
    counter_bits = 3
    header_signals = (("E2E_CRC", 0, 8), ("E2E_Counter", 8, 3))
    description = "CRC-8 and a 3-bit counter (a test protection)"


class Counter8(E2EProfile2):
    """Profile 2's CRC with an 8-bit counter, all of byte 1 (a test protection, profile 5-like)."""

    name = "test_counter8"
    counter_bits = 8
    header_signals = (("E2E_CRC", 0, 8), ("E2E_Counter", 8, 8))
    description = "CRC-8 and an 8-bit counter (a test protection)"


@pytest.fixture(scope="module")
def counters():
    for cls in (Counter3, Counter8):
        register_protection(cls)
    yield
    for cls in (Counter3, Counter8):
        PROTECTIONS.pop(cls.name)


@pytest.mark.parametrize("name, modulus", [("e2e", 16), ("test_counter3", 8), ("test_counter8", 256)])
def test_command_set_completion_arithmetic_is_the_protections(counters, name, modulus):
    p = make_protection(name)
    assert (p.counter_modulus, p.counter_window) == (modulus, modulus // 2)
    # a set's counter names the newest tick with that counter at or before the plant's tick
    for tick in (0, 5, modulus - 1, modulus, modulus + 1, 1000, 2**31):
        assert p.counter_for(tick) == tick % modulus
        for back in range(min(modulus, tick + 1)):
            assert p.tick_of(p.counter_for(tick - back), tick) == tick - back
    window = modulus // 2
    assert p.counter_recent(p.counter_for(100 - window + 1), p.counter_for(100))  # window − 1 behind: recent
    assert p.counter_recent(p.counter_for(100), p.counter_for(100))
    assert not p.counter_recent(p.counter_for(100 - window), p.counter_for(100))  # a stale half, dropped
    assert not p.counter_recent(p.counter_for(101), p.counter_for(100))  # ahead: not recent but new
    # what a frame carries is that counter, in the protection's bits only (the rest of byte 1 kept)
    payload = bytes([0, 0xFF, 1, 2, 3, 4, 5, 6])
    for tick in (0, 7, 8, 15, 16, 255, 256, 1001):
        data = p.protect(ID_COMMAND + 1, payload, tick)
        assert p.counter(data) == tick % modulus
        assert data[1] | (modulus - 1) == 0xFF and data[2:] == payload[2:]
        assert p.supervisor().intact(ID_COMMAND + 1, bytes(data))


def _sync_counters(out) -> list[tuple[int, int]]:
    """(Tick, E2E_Counter) of every SYNC frame in a run's bus log, decoded with the run's own DBC."""
    import can
    import cantools

    from bridge.dbc import ID_SYNC

    db = cantools.database.load_file(str(out / "bus.dbc"), strict=False)
    sync = db.get_message_by_frame_id(ID_SYNC)
    with can.BLFReader(str(out / "bus.blf")) as log:
        decoded = [sync.decode(bytes(m.data)) for m in log if m.arbitration_id == ID_SYNC]
    return [(int(d["Tick"]), int(d["E2E_Counter"])) for d in decoded]


def test_a_new_protection_is_its_class_plus_registration_and_brings_its_counter(tmp_path, counters):
    """A protection with a 3-bit counter: offered by bus.protection at once; a lockstep run over the bus
    (authenticated, the default) completes with it, every frame carrying tick mod 8, and gives the ticks.csv
    of the default protection (a protection changes the frames, never the results)."""
    assert any(r["key"] == "bus.protection" and Counter3.name in r["choices"] for r in schema())
    sets = ["bus.interface=virtual", "timing.duration=1"]
    base = run(load_scenario(EXAMPLE1, sets), tmp_path / "e2e", plots=False)
    narrow = run(load_scenario(EXAMPLE1, [*sets, f"bus.protection={Counter3.name}"]), tmp_path / "c3", plots=False)
    assert narrow["ticks"] == base["ticks"] == 100 and not narrow["partial"]
    assert (tmp_path / "c3" / "ticks.csv").read_bytes() == (tmp_path / "e2e" / "ticks.csv").read_bytes()
    assert narrow["e2e_rejected"] == 0 and narrow["security"]["auth"] == "secoc"
    assert "E2E_Counter : 8|3@1+" in (tmp_path / "c3" / "bus.dbc").read_text()  # the DBC says its width
    syncs = _sync_counters(tmp_path / "c3")
    assert [t for t, _ in syncs] == list(range(100))
    assert [c for _, c in syncs] == [t % 8 for t in range(100)]
    assert all(c == t % 16 for t, c in _sync_counters(tmp_path / "e2e"))  # and E2E's its own 4 bits
    # what follows from the counter follows the protection: a set delayed past its window is refused, naming the key
    late = ["engine=can", "faults.command_delay=0.1", "faults.delay_ticks=5"]
    make_plan(load_scenario(EXAMPLE1, late))  # within E2E's window of 8
    with pytest.raises(ScenarioError, match=r"faults\.delay_ticks: 5 ticks: .*counter window is 4 ticks\); at most 3"):
        make_plan(load_scenario(EXAMPLE1, [*late, f"bus.protection={Counter3.name}"]))
    from bridge.e2e import E2EMonitor

    monitor = E2EMonitor(Counter3())  # heartbeats may jump up to the window less one, not E2E's 7
    assert monitor._status_max_delta == 3 and E2EMonitor()._status_max_delta == 7


def test_a_wider_counter_runs_where_the_authenticator_can_carry_it(tmp_path, counters):
    """An 8-bit counter does not fit a classical authenticator frame's 4-bit counter field: bad input, naming
    the key, before anything runs; on CAN FD (the authenticator in each frame) or unauthenticated it runs,
    its frames carrying tick mod 256."""
    wide = [f"bus.protection={Counter8.name}", "bus.interface=virtual", "timing.duration=2"]
    with pytest.raises(BadInput, match=r"bus.protection = test_counter8: its 8-bit counter does not fit"):
        make_plan(load_scenario(EXAMPLE1, wide))
    fd = run(load_scenario(EXAMPLE1, [*wide, "bus.fd=true"]), tmp_path / "fd", plots=False)
    plain = run(load_scenario(EXAMPLE1, [*wide, "security.auth=none"]), tmp_path / "none", plots=False)
    for out, summary in ((tmp_path / "fd", fd), (tmp_path / "none", plain)):
        assert summary["ticks"] == 200 and not summary["partial"] and summary["e2e_rejected"] == 0
        syncs = _sync_counters(out)
        assert max(c for _, c in syncs) == 199  # past 15: the whole byte
        assert all(c == t % 256 for t, c in syncs)
    assert (tmp_path / "fd" / "ticks.csv").read_bytes() == (tmp_path / "none" / "ticks.csv").read_bytes()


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
