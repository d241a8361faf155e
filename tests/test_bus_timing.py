"""bus.timing = "wire": each command acts from its frames' arrival on the modelled wire (bridge/wiretime.py), the
plant's step split there — checked against the FMU stepped by hand, the frames timed by hand, and the plan's
refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from inproc_helpers import EXAMPLE1, mtjsim, run_case

from bridge.wiretime import Wire, WireModel
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.scenario import ScenarioError
from plant_fmu.stepper import FmuStepper

WIRE = ("engine=inproc", "bus.timing=wire", "timing.duration=0.3")


@pytest.fixture(scope="module")
def wire_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("wire")
    summary, ticks = run_case(out, *WIRE, "bus.bitrate=250000")
    return out, summary, ticks


def test_each_command_lands_at_its_arrival_the_fmu_stepped_by_hand_agrees(wire_run):
    """Row n's state is the FMU stepped by hand: tick n − 1's torque until command_at[n], then row n's."""
    _, summary, ticks = wire_run
    plan = make_plan(load_scenario(EXAMPLE1, [*WIRE, "bus.bitrate=250000"]))
    rows = summary["ticks"]
    tau = np.column_stack([ticks["tau[1]"], ticks["tau[2]"]])
    at = ticks["command_at"]
    assert np.all((at > 0) & (at < 0.01)) and summary["wire"]["late_commands"] == 0
    with FmuStepper(plan.spec.fmu, plan.dt, start_values=plan.plant_node.start_values) as fmu:
        before = np.zeros(2)
        for n in range(rows - 1):
            fmu.set_inputs(tau=before)
            fmu._advance(n * plan.dt, at[n])  # by hand: two doSteps, H₁ = command_at, H₂ = dt − H₁
            fmu.set_inputs(tau=tau[n])
            fmu._advance(n * plan.dt + at[n], plan.dt - at[n])
            before = tau[n]
            out = fmu.outputs()
            np.testing.assert_array_equal(out["q"], [ticks["q[1]"][n + 1], ticks["q[2]"][n + 1]])
            np.testing.assert_array_equal(out["qd"], [ticks["qd[1]"][n + 1], ticks["qd[2]"][n + 1]])


def test_the_timeline_is_the_frames_timed_by_hand(wire_run):
    """Row n's arrivals are the wire model's for the values row n carries: sensors after the set's frames, the command
    after timing.compute and the command set's frames (each frame's bits at 250 kbit/s)."""
    out, summary, ticks = wire_run
    plan = make_plan(load_scenario(EXAMPLE1, [*WIRE, "bus.bitrate=250000"]))
    model = WireModel(plan.codec, Wire(250_000), plan.scenario.timing.compute, plan.dt)
    for n in range(summary["ticks"]):
        q = np.array([ticks["q_meas[1]"][n], ticks["q_meas[2]"][n]])
        qd = np.array([ticks["qd_meas[1]"][n], ticks["qd_meas[2]"][n]])
        tau = np.array([ticks["tau_cmd[1]"][n], ticks["tau_cmd[2]"][n]])
        timed = model.timeline(n, q, qd, tau)
        assert ticks["sensors_at"][n] == pytest.approx(timed.sensors, rel=1e-12)
        assert ticks["command_at"][n] == pytest.approx(timed.commands, rel=1e-12)
        ids = [o.frame.arbitration_id for o in timed.frames]
        assert ids == [0x07F, 0x07F, 0x080, 0x101, 0x102, 0x1F0, 0x1FF, 0x201, 0x2F0]
    assert (out / "wire.png").stat().st_size > 0 and "wire.png" in (out / "report.md").read_text()
    wire = summary["wire"]
    assert wire["latency_s"]["mean"] == pytest.approx(float(np.mean(ticks["command_at"])))
    assert wire["latency_s"]["max"] == float(np.max(ticks["command_at"]))
    assert wire["sensors_at_s"]["min"] == float(np.min(ticks["sensors_at"]))
    assert wire["compute_s"] == plan.scenario.timing.compute and wire["bitrate"] == 250_000


@pytest.mark.parametrize("sets", [(), ("bus.fd=true",), ("security.auth=none",)])
def test_wire_over_every_transport_is_the_in_process_run_byte_for_byte(tmp_path, sets):
    """The plant node times the frames it exchanged, the in-process engine the frames it would have: the same
    values, the same frames, the same ticks.csv over virtual, udp_multicast and in process."""
    ticks = {}
    for engine in ("inproc", "virtual", "udp_multicast"):
        where = ["engine=inproc"] if engine == "inproc" else ["engine=can", f"bus.interface={engine}"]
        run_case(tmp_path / engine, "bus.timing=wire", "timing.duration=0.3", "bus.bitrate=250000", *where, *sets)
        ticks[engine] = (tmp_path / engine / "ticks.csv").read_bytes()
    assert ticks["virtual"] == ticks["inproc"] and ticks["udp_multicast"] == ticks["inproc"]
    assert b"command_at" in ticks["inproc"].split(b"\n", 1)[0]


def test_the_ideal_bus_is_unchanged_and_the_wire_costs_the_loop_margin(tmp_path):
    ideal, ticks0 = run_case(tmp_path / "ideal", "engine=inproc", "timing.duration=0.3")
    assert "command_at" not in ticks0 and "wire" not in ideal
    slow, _ = run_case(tmp_path / "slow", *WIRE, "bus.bitrate=125000")
    fast, _ = run_case(tmp_path / "fast", *WIRE, "bus.bitrate=1000000")
    assert slow["wire"]["latency_s"]["mean"] > fast["wire"]["latency_s"]["mean"] > 0


@pytest.mark.parametrize("sets,key", [
    (("timing.mode=realtime", "engine=can"), "bus.timing"),
    (("engine=inproc", "timing.control=continuous"), "timing.control"),
    (("engine=inproc", "timing.delay_ticks=1"), "timing.delay_ticks"),
    (("engine=inproc", "bus.fd=true", "bus.data_bitrate=500000"), "bus.data_bitrate"),
])
def test_what_the_wire_cannot_model_is_refused_naming_the_key(sets, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        make_plan(load_scenario(EXAMPLE1, ["bus.timing=wire", *sets]), build=False)


def test_a_tick_whose_frames_cannot_fit_its_bus_exits_2_naming_the_bitrate_and_the_load(tmp_path):
    """The free flyer's 23 classical frames a tick (and their tag and authenticator frames) at 125 kbit/s: more than
    10 ms of wire time."""
    r = mtjsim("run", "example2", "--set", "engine=inproc", "--set", "bus.timing=wire", "--set", "bus.bitrate=125000",
               "--set", "timing.duration=0.1", "--out", str(tmp_path / "run"))
    assert r.returncode == 2, r.stderr
    assert "bus.bitrate" in r.stderr and "125000 bit/s" in r.stderr and "%" in r.stderr and "bus.spill" in r.stderr
    assert "Traceback" not in r.stderr
    # spilling allowed: it runs, and the sets that could not arrive within their tick are counted
    ok = mtjsim("run", "example2", "--set", "engine=inproc", "--set", "bus.timing=wire", "--set", "bus.bitrate=125000",
                "--set", "bus.spill=true", "--set", "timing.duration=0.1", "--no-plots",
                "--out", str(tmp_path / "spill"))
    assert ok.returncode in (0, 1), ok.stderr  # (the free flyer's law may or may not survive a spilling bus)
    summary = json.loads((tmp_path / "spill" / "summary.json").read_text())
    assert summary["wire"]["late_commands"] == summary["ticks"]


@pytest.mark.parametrize("bitrate,stable", [(1_000_000, True), (125_000, False)])
def test_the_analysis_with_the_bus_timing_predicts_the_wire_co_simulation(tmp_path, bitrate, stable):
    """TJ at Kp = 60, Kd = 120 on the 2-link arm: stable with its command 1.4 ms into the tick (1 Mbit/s), unstable
    with it 9.5 ms in (125 kbit/s) — the fractional-delay model's dominant pole against the decay (or growth) of a
    co-simulation whose commands land when their frames have arrived."""
    from mtjsim.studies.analyze import analyse

    s = load_scenario(EXAMPLE1, ["controller.law=tj", "controller.kp=[60,60]", "controller.kd=[120,120]",
                                 f"bus.bitrate={bitrate}"])
    r = analyse(s, tmp_path, bus_timing=True)
    wire = r["bus_timing"]
    assert 0 < wire["tau_s"] == r["input_delay_s"] <= wire["bound_s"] < s.timing.dt
    assert r["stable"] is stable
    assert r["checks"]["perturbation"]["within_10_percent"], r["checks"]["perturbation"]
    ideal = analyse(s, tmp_path / "ideal", check=False)  # the ideal bus: today's analysis, no delay
    assert ideal["input_delay_s"] == 0 and ideal["bus_timing"] is None and ideal["stable"]
    assert r["spectral_radius"] > ideal["spectral_radius"]
    assert "into its tick" in (tmp_path / "analysis.md").read_text()


def test_a_realtime_run_has_its_modelled_latency_beside_the_measured_one(tmp_path):
    """Realtime runs on the transport's own timing; the summary says what a bus.bitrate wire would have given the
    same frames (never a wall-clock figure: the modelled one is the wire model's for the run's rows)."""
    summary, ticks = run_case(tmp_path, "engine=can", "timing.mode=realtime", "bus.interface=udp_multicast",
                              "timing.duration=0.3",
                              "bus.bitrate=500000")
    timing = summary["timing"]
    assert timing["latency_us"]["n"] > 0  # measured: SYNC sent to command set complete
    modelled = timing["modelled_latency_us"]
    plan = make_plan(load_scenario(EXAMPLE1, ["timing.mode=realtime", "engine=can", "bus.bitrate=500000"]))
    model = WireModel(plan.codec, Wire(500_000), plan.scenario.timing.compute, plan.dt)
    by_hand = [model.tick(n, np.array([ticks["q_meas[1]"][n], ticks["q_meas[2]"][n]]),
                          np.array([ticks["qd_meas[1]"][n], ticks["qd_meas[2]"][n]]),
                          np.array([ticks["tau_cmd[1]"][n], ticks["tau_cmd[2]"][n]])).commands * 1e6
               for n in range(summary["ticks"])]
    assert modelled["n"] == summary["ticks"] and modelled["max"] == pytest.approx(max(by_hand))
    assert modelled["p50"] == pytest.approx(float(np.percentile(by_hand, 50))) and modelled["bitrate"] == 500_000
