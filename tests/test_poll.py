"""The poll governor: a node polls the bus only while no other task waits for a CPU."""

from __future__ import annotations

import time

import bridge.poll as poll
from bridge.poll import PollGovernor


def _pressure(path, total_us: int) -> None:
    path.write_text(f"some avg10=0.00 avg60=0.00 avg300=0.00 total={total_us}\nfull avg10=0.00 total=0\n")


def test_polls_while_nobody_waits_and_holds_off_while_others_wait(tmp_path, monkeypatch):
    monkeypatch.setattr(poll, "CHECK_S", 0.02)
    monkeypatch.setattr(poll, "HOLD_S", 0.1)
    f = tmp_path / "cpu"
    _pressure(f, 1_000_000)
    g = PollGovernor(1e-3, str(f))
    assert g.poll_s() == 1e-3
    time.sleep(0.03)
    _pressure(f, 1_000_100)  # 100 µs of waiting in 30 ms: 0.3 %, below the limit
    assert g.poll_s() == 1e-3
    time.sleep(0.03)
    _pressure(f, 1_000_100 + 20_000)  # 20 ms in 30 ms: others wait, stop polling
    assert g.poll_s() == 0.0
    time.sleep(0.03)
    assert g.poll_s() == 0.0  # held, though nobody waited since
    time.sleep(0.12)
    g.poll_s()
    time.sleep(0.03)
    assert g.poll_s() == 1e-3  # after the hold, calm again: polls
    fig = g.figures()
    assert fig["poll_us"] == 1000 and fig["polled_s"] > 0 and fig["poll_held_s"] > 0


def test_without_pressure_information_or_budget_it_never_polls(tmp_path, monkeypatch):
    monkeypatch.setattr(poll, "CHECK_S", 0.0)
    g = PollGovernor(5e-4, str(tmp_path / "missing"))
    assert g.poll_s() == 0.0 and g.poll_s() == 0.0 and g.figures()["poll_us"] == 0
    f = tmp_path / "cpu"
    _pressure(f, 10)
    assert PollGovernor(0.0, str(f)).poll_s() == 0.0
    g = PollGovernor(5e-4, str(f))
    assert g.poll_s() == 5e-4
    f.unlink()  # the information goes away: it stops polling
    assert g.poll_s() == 0.0
