"""Under load nothing changes: lockstep runs on a machine whose every core is busy, and over a transport
that loses datagrams below the codec, give the unloaded in-process loop's ticks.csv byte for byte, and
their CAN logs hold every frame the nodes sent."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from inproc_helpers import EXAMPLE1, run, run_case

from mtjsim.engine.plan import load_scenario

SHORT = ("timing.duration=2",)
NOISE = ("noise.q_std=1e-4", "noise.qd_std=1e-3", "noise.seed=7")


@pytest.fixture
def cpu_stress():
    """One spinning process per core (twice over), for as long as the test runs."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 * (os.cpu_count() or 2))]
    yield len(spinners)
    for p in spinners:
        p.kill()
        p.wait()


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """The unloaded in-process loop, clean and noisy."""
    out = tmp_path_factory.mktemp("reference")
    run_case(out / "clean", *SHORT)
    run_case(out / "noisy", *SHORT, *NOISE)
    return {"clean": (out / "clean" / "ticks.csv").read_bytes(), "noisy": (out / "noisy" / "ticks.csv").read_bytes()}


@pytest.mark.parametrize("interface", ["udp_multicast", "virtual"])
@pytest.mark.parametrize("noise", ["clean", "noisy"])
def test_lockstep_under_cpu_load_is_the_unloaded_inproc_run(tmp_path, cpu_stress, references, interface, noise):
    s = load_scenario(EXAMPLE1, [f"bus.interface={interface}", *SHORT, *(NOISE if noise == "noisy" else ())])
    summary = run(s, tmp_path, plots=False)
    assert (tmp_path / "ticks.csv").read_bytes() == references[noise]
    assert summary["frames_logged"] == summary["frames_tx"] and summary["log_complete"]
    assert summary["ticks"] == 200 and not summary["partial"] and not summary["degraded"]
    print(interface, noise, "resends", summary["lockstep_resends"], "wall", summary["run_wall_s"])


def test_datagrams_lost_below_the_codec_cost_time_not_results(tmp_path, references):
    s = load_scenario(EXAMPLE1, ["bus.interface=udp_multicast", *SHORT, *NOISE, "bus.rx_loss=0.1",
                                 "timing.resend_after=0.01"])
    summary = run(s, tmp_path, plots=False)
    assert (tmp_path / "ticks.csv").read_bytes() == references["noisy"]
    assert summary["transport_discarded"] > 50  # ~10 % of ~2500 frames received
    assert summary["lockstep_resends"] > 0 and summary["frames_retransmitted"] > 0
    assert summary["e2e_rejected"] == 0  # a recovered frame is not a rejected one
    # authentication: a genuine frame never fails its MAC; what the transport lost of the heartbeats (never
    # sent again) is counted as incomplete sets or frames no authenticator covered, not as bad MACs
    assert summary["auth_rejected_by_reason"]["bad_mac"] == 0 and summary["auth_verified"] > 0
    assert summary["frames_logged"] == summary["frames_tx"] and summary["log_complete"]
    print("discarded", summary["transport_discarded"], "resends", summary["lockstep_resends"],
          "retransmitted", summary["frames_retransmitted"], "wall", summary["run_wall_s"])
