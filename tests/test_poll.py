"""The poll governor: a node polls the bus only while no other task waits for a CPU.

The governor's clock and its CPU-pressure reader are the test's: time moves only when the test moves it,
so each decision is exact (no sleeps, no wall clock)."""

from __future__ import annotations

from bridge.poll import CHECK_S, HOLD_S, LIMIT, PollGovernor, _some_total_us


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Pressure:
    """The "some" total of /proc/pressure/cpu, in µs (None: the kernel does not say)."""

    def __init__(self, total: int | None) -> None:
        self.total = total
        self.reads = 0

    def __call__(self) -> int | None:
        self.reads += 1
        return self.total


def test_polls_while_nobody_waits_and_holds_off_while_others_wait():
    assert (CHECK_S, HOLD_S) == (0.25, 2.0)  # the times below are in these units (exact in binary)
    clock, pressure = Clock(), Pressure(1_000_000)
    g = PollGovernor(1e-3, clock=clock, pressure=pressure)
    start = clock.now
    assert g.poll_s() == 1e-3
    clock.now = start + CHECK_S / 2
    pressure.total += 10**6  # others waited a whole second, but the governor looks only every CHECK_S
    reads = pressure.reads
    assert g.poll_s() == 1e-3 and pressure.reads == reads
    pressure.total = 1_000_000
    # below the limit over the span: still polls
    clock.now = start + CHECK_S
    pressure.total += int(0.9 * LIMIT * CHECK_S * 1e6)
    assert g.poll_s() == 1e-3 and pressure.reads == reads + 1
    # above it: stops polling, for HOLD_S
    clock.now = start + 2 * CHECK_S
    pressure.total += int(1.1 * LIMIT * CHECK_S * 1e6)
    assert g.poll_s() == 0.0
    off_at = clock.now
    for k in range(1, int(HOLD_S / CHECK_S)):  # held though nobody waits since, every check up to the hold's end
        clock.now = off_at + k * CHECK_S
        assert g.poll_s() == 0.0, k
    clock.now = off_at + HOLD_S  # the hold is over and it is calm: polls again
    assert g.poll_s() == 1e-3
    clock.now += CHECK_S
    assert g.poll_s() == 1e-3
    # polled: the two spans before the stop and the one after the hold; held: the hold
    assert g.figures() == {"poll_us": 1000.0, "polled_s": 3 * CHECK_S, "poll_held_s": HOLD_S}


def test_pressure_information_going_away_stops_polling():
    clock, pressure = Clock(), Pressure(10)
    g = PollGovernor(5e-4, clock=clock, pressure=pressure)
    assert g.poll_s() == 5e-4
    pressure.total = None  # the information goes away: it stops polling
    clock.now += CHECK_S
    assert g.poll_s() == 0.0
    pressure.total = 10  # back, and calm: held for HOLD_S all the same
    clock.now += HOLD_S - CHECK_S
    assert g.poll_s() == 0.0
    clock.now += CHECK_S
    assert g.poll_s() == 5e-4


def test_without_pressure_information_or_budget_it_never_polls(tmp_path):
    clock = Clock()
    g = PollGovernor(5e-4, clock=clock, pressure=Pressure(None))
    for _ in range(3):
        clock.now += CHECK_S
        assert g.poll_s() == 0.0
    assert g.figures()["poll_us"] == 0
    never = Pressure(10)
    assert PollGovernor(0.0, clock=clock, pressure=never).poll_s() == 0.0 and never.reads == 0
    # by default it reads the kernel's file at `path`: a missing one is no information
    assert PollGovernor(5e-4, str(tmp_path / "missing"), clock=clock).poll_s() == 0.0


def test_the_pressure_file_is_read_as_the_kernel_writes_it(tmp_path):
    f = tmp_path / "cpu"
    f.write_text("some avg10=0.12 avg60=0.05 avg300=0.01 total=123456789\nfull avg10=0.00 avg60=0.00 avg300=0.00 "
                 "total=42\n")
    assert _some_total_us(str(f)) == 123456789  # the "some" line's total, not the "full" one's
    clock = Clock()
    g = PollGovernor(1e-3, str(f), clock=clock)
    assert g.poll_s() == 1e-3
    f.write_text(f"some avg10=9.00 avg60=0.05 avg300=0.01 total={123456789 + int(CHECK_S * 1e6)}\n")
    clock.now += CHECK_S  # others waited all of the span
    assert g.poll_s() == 0.0
    f.write_text("garbage\n")
    assert _some_total_us(str(f)) is None and _some_total_us(str(tmp_path / "missing")) is None
