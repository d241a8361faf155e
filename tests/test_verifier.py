"""The verifier (bridge/secoc.py) against a hostile bus: attacks that bury a genuine set among forged candidates,
flood the bus with replays, or replay a set the plant never received as a later tick's; and its properties
on its own (no processes): arbitrary frames around a genuine stream leave the genuine sets unchanged, and its
work per received frame is bounded."""

from __future__ import annotations

import json
import random

import adversary
import pytest
from inproc_helpers import EXAMPLE1, run, run_case

from mtjsim.engine.errors import RunFailed
from mtjsim.engine.plan import load_scenario

DURATION = "timing.duration=3"


def _group() -> tuple[str, int]:
    rng = random.SystemRandom()
    return f"ff11::4d54:4a53:{rng.randrange(1, 0xFFFF):x}:{rng.randrange(1, 0xFFFF):x}", rng.randrange(40000, 60000)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("unattacked")
    run_case(out, DURATION)
    return (out / "ticks.csv").read_bytes()


def attacked(tmp_path, name: str, n: int, extra=(), lossy: bool = False) -> tuple[dict, dict]:
    """A run over udp_multicast with the rogue `name` of tests/adversary.py beside it; (summary, what it sent).
    `lossy`: the transport loses what it receives, the end of the run too (the controller may then stop on stale
    sensors after the plant's last tick): the summary the run wrote, whatever its end."""
    channel, port = _group()
    sets = ["bus.interface=udp_multicast", f"bus.channel={channel}", f"bus.port={port}", DURATION,
            "timing.cmd_timeout=5", *extra]
    rogue = adversary.wait_ready(adversary.launch(name, EXAMPLE1, "udp_multicast", channel, port, n))
    try:
        try:
            summary = run(load_scenario(EXAMPLE1, sets), tmp_path, plots=False)
        except RunFailed as exc:
            if not lossy or "plant: done" not in str(exc):
                raise
            summary = json.loads((tmp_path / "summary.json").read_text())
    except BaseException:
        rogue.kill()
        raise
    return summary, adversary.finish(rogue)


def test_bury_a_genuine_set_among_forged_candidates(tmp_path, reference):
    summary, sent = attacked(tmp_path, "bury", 6000)
    assert sent["forged_sync"] > 50 and sent["forged_sensor"] > 256, sent
    assert (tmp_path / "ticks.csv").read_bytes() == reference
    ctrl = summary["controller"]["auth"]["rejected"]
    assert ctrl["unauthenticated"] >= sent["forged_sync"] + sent["forged_sensor"] - 64, (ctrl, sent)
    assert summary["e2e_rejected"] == 0 and not summary["partial"]


def test_a_flood_of_replayed_traffic(tmp_path, reference):
    summary, sent = attacked(tmp_path, "replay_flood", 15000)
    assert sent["replayed"] > 1000, sent
    assert (tmp_path / "ticks.csv").read_bytes() == reference
    by = summary["auth_rejected_by_reason"]
    assert by["replay"] + by["stale_freshness"] > 0 and by["bad_mac"] == 0, by
    assert summary["e2e_rejected"] == 0 and not summary["partial"]


def _rows(path) -> list[dict]:
    import csv

    with path.open() as f:
        return list(csv.DictReader(f))


def applied_commands_are_the_controllers(out) -> int:
    """Every command the plant applied (its cmd_tick and tau_cmd) is the one the controller computed for that tick
    (quantised as the frames carry it); how many rows applied one."""
    ctrl = {int(r["tick"]): [float(v) for k, v in r.items() if k.startswith("tau_cmd")]
            for r in _rows(out / "nodes" / "controller_ticks.csv")}
    applied = 0
    for r in _rows(out / "nodes" / "plant_ticks.csv"):
        n = int(r["cmd_tick"])
        tau = [float(v) for k, v in r.items() if k.startswith("tau_cmd")]
        if n < 0 or not any(tau):  # none yet, or the watchdog's zero torque
            continue
        applied += 1
        assert n in ctrl and tau == pytest.approx(ctrl[n], abs=1e-3), (r["t"], n, tau, ctrl.get(n))
    return applied


def test_an_old_set_the_plant_never_received_is_never_applied_as_a_later_ticks(tmp_path):
    """Realtime, each node's transport losing a share of what it receives (so the plant misses some command sets
    for good): the rogue replays, right after each SYNC(n), the command set of tick n − 16 (the same counter)."""
    summary, sent = attacked(tmp_path, "old_set", 10_000, ("timing.mode=realtime", "bus.rx_loss=0.2"),
                            lossy=True)
    assert sent["old_sets"] > 30, sent
    assert applied_commands_are_the_controllers(tmp_path) > 100
    by = summary["plant"]["auth"]["rejected"]
    assert by["replay"] + by["stale_freshness"] >= sent["old_sets"] // 2, (by, sent)
