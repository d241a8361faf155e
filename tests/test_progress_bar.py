"""mtjsim.engine.progress: a bar on a terminal, a line per step elsewhere, with the count and the elapsed time."""

from __future__ import annotations

import io

from mtjsim.engine.progress import Progress, fmt_elapsed


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_off_a_terminal_each_step_is_one_line_with_count_and_elapsed_time():
    out, clock = io.StringIO(), Clock()
    p = Progress(3, "analyze example1", out, unit="steps", clock=clock)
    p.start("linearisation")
    clock.t += 1.25
    p.step("linearisation")
    p.start("check: perturbation")
    clock.t += 70
    p.step("check: perturbation", ok=False)
    lines = out.getvalue().splitlines()
    assert lines == ["analyze example1: linearisation ... (0/3 steps done, 0.0 s)",
                     "analyze example1: 1/3 steps done, 1.2 s: linearisation",
                     "analyze example1: check: perturbation ... (1/3 steps done, 1.2 s)",
                     "analyze example1: 2/3 steps done, 1 failed, 1 min 11 s: check: perturbation"]
    assert "\r" not in out.getvalue()


def test_off_a_terminal_a_run_says_each_tenth_once():
    out, clock = io.StringIO(), Clock()
    p = Progress(100, "mtj can", out, clock=clock)
    for n in range(1, 101):
        clock.t += 0.5
        p(n)
        p(n)  # called again at the same count: nothing more
    lines = out.getvalue().splitlines()
    assert lines == [f"mtj can: {10 * k}/100 ticks, {5.0 * k:.1f} s" for k in range(1, 11)]
    p = Progress(7, "short", io.StringIO())
    p(7)  # a jump past several tenths (or a run shorter than ten ticks): one line
    assert len(p.stream.getvalue().splitlines()) == 1


def test_on_a_terminal_the_bar_is_redrawn_in_place_and_its_line_ended_at_the_end():
    out, clock = io.StringIO(), Clock()
    p = Progress(2, "sweep s", out, unit="points", tty=True, clock=clock, eta=True)
    clock.t += 10
    p.step("point 0 ok")
    assert out.getvalue().startswith(f"\rsweep s [{'#' * 15:<30}] 1/2 points done, 10.0 s, about 10.0 s left")
    assert not out.getvalue().endswith("\n")
    clock.t += 10
    p.step("point 1 ok")
    assert out.getvalue().count("\r") == 2 and out.getvalue().endswith("\n")
    assert f"[{'#' * 30}] 2/2 points done, 20.0 s: point 1 ok" in out.getvalue()
    p.close()  # already ended: no second newline
    assert out.getvalue().count("\n") == 1


def test_the_estimate_can_leave_out_a_start_up_but_the_elapsed_time_does_not():
    out, clock = io.StringIO(), Clock()
    p = Progress(3, "sweep s", out, unit="points", clock=clock, eta=True)
    clock.t += 30  # a cluster starting
    p.rate_from_now()
    clock.t += 5
    p.step("point 0 ok")
    assert out.getvalue() == "sweep s: 1/3 points done, 35.0 s, about 10.0 s left: point 0 ok\n"


def test_on_a_terminal_a_failed_step_keeps_its_own_line():
    out, clock = io.StringIO(), Clock()
    p = Progress(3, "sweep s", out, unit="points", tty=True, clock=clock)
    p.step("point 0 ok")
    p.step("point 1 failed: diverged", ok=False)
    p.step("point 2 ok")
    lines = out.getvalue().split("\n")
    assert lines[0].split("\r")[-1] == "sweep s: failed: point 1 failed: diverged\x1b[K"
    assert "3/3 points done, 1 failed" in lines[1] and lines[2] == ""


def test_a_job_stopped_early_ends_the_terminal_line_on_close():
    out = io.StringIO()
    with Progress(5, "x", out, unit="steps", tty=True, clock=Clock()) as p:
        p.start("first")
    assert out.getvalue().endswith("\n") and "first" in out.getvalue()


def test_the_tick_bar_redraws_at_most_ten_times_a_second_but_always_at_the_end():
    out, clock = io.StringIO(), Clock()
    p = Progress(1000, "mtj inproc", out, tty=True, clock=clock)
    for n in range(1, 1001):
        clock.t += 0.001  # 1 ms a tick: 1 s in all
        p(n)
    draws = out.getvalue().count("\r")
    assert 9 <= draws <= 12
    assert out.getvalue().endswith("(1000/1000 ticks)\x1b[K\n")


def test_elapsed_times_read_as_seconds_minutes_hours():
    assert fmt_elapsed(0.04) == "0.0 s" and fmt_elapsed(59.94) == "59.9 s"
    assert fmt_elapsed(125) == "2 min 05 s" and fmt_elapsed(3720) == "1 h 02 min"
