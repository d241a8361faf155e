"""The study kit: verdicts (an incomplete case is never evidence), the claims matrix and its one printer,
tables whose rows have their header's cells, the case runner's progress, and the study registry."""

from __future__ import annotations

import io

import pytest
from inproc_helpers import assert_tables_consistent, mtjsim

from mtjsim.engine.errors import RunFailed
from mtjsim.studies import registry
from mtjsim.studies.kit import (
    FAILS,
    HOLDS,
    UNMEASURABLE,
    Alternative,
    CaseRunner,
    Claim,
    ClaimsMatrix,
    Outcome,
    StudyProgress,
    at_one_limit,
    judge,
    matrix_lines,
    md_table,
    print_outcome,
)


def every_law(incomplete: dict[str, str]) -> Claim:
    """A "for every law" claim whose figures, for the laws that ran, all meet the criterion."""
    figures = {law: 3.0 for law in ("tj", "mb", "mtj") if law not in incomplete}
    return judge("all", "errors appear at the switch for every law", criterion="> 2 for every law",
                 measured=figures, holds=all(v > 2 for v in figures.values()), cases=("tj", "mb", "mtj"),
                 incomplete=incomplete)


def test_a_claim_whose_runs_did_not_all_complete_is_not_measurable():
    whole = every_law({})
    assert whole.verdict == HOLDS and whole.holds is True
    c = every_law({"mtj": "MTJ: did not complete (controller node killed by SIGKILL, at t = 2.47 s)"})
    assert c.verdict == UNMEASURABLE and c.holds is None and c.measured is None
    assert "SIGKILL" in c.incomplete and c.as_dict()["holds"] is None
    # a failed case the claim does not need changes nothing
    other = judge("tj_only", "TJ's errors are small", criterion="< 1", measured=0.5, holds=True, cases=("tj",),
                  incomplete={"mtj": "MTJ: did not complete"})
    assert other.verdict == HOLDS


def test_a_figure_the_study_could_not_take_is_not_measurable():
    assert judge("r", "ratio", criterion="> 1", measured=None, holds=False).verdict == UNMEASURABLE
    assert judge("r", "ratio", criterion="> 1", measured=0.5, holds=None).verdict == UNMEASURABLE
    assert judge("r", "ratio", criterion="> 1", measured=0.5, holds=False).verdict == FAILS
    with pytest.raises(ValueError, match="verdict"):
        Claim("x", "s", "c", verdict="yes")


def test_an_unconverged_figure_a_shared_limit_and_a_choice_that_decides_are_said():
    moving = judge("peaks", "peaks about the same", criterion="≤ 1.5", measured=1.2, holds=True, cases=("mtj", "tj"),
                   unconverged={"mtj": "MTJ of fig4 by a substep of 0.03125 ms (peak 47.5 % in the last halving)"})
    assert moving.verdict == UNMEASURABLE and moving.measured == 1.2  # kept for the record, never "holds"
    assert "not converged: MTJ of fig4" in moving.reason
    assert judge("peaks", "s", criterion="c", measured=1.2, holds=True, cases=("tj",),
                 unconverged={"mtj": "x"}).verdict == HOLDS  # a case it does not need changes nothing
    assert at_one_limit({"tj": 2.0, "mb": 2.0}, 2.0) and not at_one_limit({"tj": 2.0, "mb": 1.7}, 2.0)
    assert not at_one_limit({}, 2.0)
    pinned = judge("thrust", "s", criterion="0.5 ≤ ratio ≤ 2", measured=1.0, holds=True,
                   not_measurable="both at the ±2 N limit")
    assert pinned.verdict == UNMEASURABLE and pinned.as_dict()["not_measurable_because"] == "both at the ±2 N limit"
    # a verdict the RMS window decides carries both figures and says which choice it rests on
    c = judge("mb2", "MTJ better than MB case 2", criterion="ratio > 1", measured=1.39, holds=True,
              rests_on="RMS over t ≥ 5 s", alternatives=[Alternative("RMS over t ≥ 2 s", 0.88, False)])
    assert c.verdict == HOLDS and [a.choice for a in c.sensitive] == ["RMS over t ≥ 2 s"]
    assert c.as_dict()["verdict_rests_on_choice"] is True
    m = ClaimsMatrix()
    m.add("r", [c, moving, pinned])
    lines = matrix_lines(m)
    assert "1.39 (holds); rests on RMS over t ≥ 5 s: RMS over t ≥ 2 s gives 0.88 (does not hold)" in lines[2]
    assert "1.2 (not measurable: not converged: MTJ of fig4" in lines[3]
    assert "1 (not measurable: both at the ±2 N limit)" in lines[4]
    steady = judge("mb2", "s", criterion="ratio > 1", measured=1.39, holds=True, rests_on="RMS over t ≥ 5 s",
                   alternatives=[Alternative("RMS over t ≥ 2 s", 1.2, True)])
    assert not steady.sensitive and steady.as_dict()["verdict_rests_on_choice"] is False
    m2 = ClaimsMatrix()
    m2.add("r", [steady])
    assert "rests on" not in matrix_lines(m2)[2]


def test_the_matrix_is_claims_by_readings_and_prints_escaped():
    m = ClaimsMatrix(labels={"tj": "TJ", "mtj": "MTJ"})
    statement = "energy ∫(|τ1 q̇1| + |τ2 q̇2|)dt"  # pipes inside a cell
    for reading, value in (("10ms", 9.0), ("1ms", 1.0)):
        m.add(reading, [judge("e", statement, criterion="≤ 2", unit="|e| ratio", measured=value, holds=value <= 2),
                        every_law({"mtj": "MTJ: did not complete"} if reading == "1ms" else {})],
              f"dt = {reading}")
    assert m.ids() == ["e", "all"] and list(m.readings) == ["10ms", "1ms"]
    assert m.cell("e", "10ms").verdict == FAILS and m.cell("e", "1ms").verdict == HOLDS
    assert [c.id for c in m.column("1ms")] == ["e", "all"]
    lines = matrix_lines(m)
    assert lines[0] == "| paper | measure (criterion) | dt = 10ms | dt = 1ms |"
    assert_tables_consistent("\n".join(lines))
    assert "TJ 3" in lines[3] and "**does not hold**" in lines[2] and "not measurable (MTJ: did not" in lines[3]
    assert m.as_dict()["claims"][1]["readings"]["1ms"]["verdict"] == UNMEASURABLE


def test_md_table_has_the_header_cells_in_every_row():
    lines = md_table(["a", "b"], [["x|y", 1], ["z", None]])
    assert_tables_consistent("\n".join(lines))
    with pytest.raises(ValueError, match="2 cells"):
        md_table(["a", "b", "c"], [["x", "y"]])


def test_print_outcome_prints_the_matrix_and_fails_when_nothing_was_measured(capsys):
    m = ClaimsMatrix()
    m.add("10ms", [every_law({"tj": "TJ: did not complete"})])
    with pytest.raises(RunFailed, match="nothing"):
        print_outcome(Outcome(matrix=m, notes=["- a note"], report="here.md", incomplete=["TJ: x"],
                              failed="it says nothing"))
    out = capsys.readouterr()
    assert "| paper | measure (criterion) | 10ms |" in out.out
    assert "- a note" in out.out and "report: here.md" in out.out
    assert "1 case(s) did not complete" in out.err


def test_progress_says_which_case_runs_how_many_are_done_and_the_time():
    now = [100.0]
    stream = io.StringIO()
    p = StudyProgress("study", stream=stream, clock=lambda: now[0], bar=False)
    now[0] += 3  # the study's time counts from its start, across its phases
    p.begin("cases", 2)
    p.start("fig4/tj")
    now[0] += 65
    p.finish("fig4/tj", ok=False)
    p.start("fig4/mtj")
    lines = stream.getvalue().splitlines()
    assert lines[0] == "study cases: fig4/tj ... (0/2 cases done, 3.0 s)"
    assert lines[1] == "study cases: 1/2 cases done, 1 failed, 1 min 08 s: fig4/tj did not complete"
    assert lines[2] == "study cases: fig4/mtj ... (1/2 cases done, 1 failed, 1 min 08 s)"
    p.begin("evidence", 1, parallel=True)
    p.start("a")  # cases run at once: a line as each ends
    p.finish("a", ok=True)
    assert stream.getvalue().splitlines()[3:] == ["study evidence: 1/1 cases done, 1 min 08 s: a done"]
    bar = io.StringIO()
    p = StudyProgress("study", stream=bar, clock=lambda: now[0], bar=True)
    p.begin("cases", 1)
    p.finish("fig4/tj", ok=True)
    assert "[##############################] 1/1 cases done" in bar.getvalue() and bar.getvalue().endswith("\n")


def _summary(job: dict) -> dict:
    return job


def test_the_runner_records_which_cases_completed():
    runner = CaseRunner("t", StudyProgress("t", stream=io.StringIO(), bar=False))
    jobs = [{"out": "a"}, {"out": "b", "partial": True, "failure": "diverged", "sim_s": 1.5}]
    assert runner.map(_summary, jobs, workers=1, keys=["a", "b"], phase="jobs") == jobs
    assert runner.incomplete == {"b": "did not complete (diverged, at t = 1.50 s)"}


def test_the_registry_lists_the_studies():
    names = {(s.command, s.name) for s in registry.studies()}
    assert {("paper", "example1"), ("paper", "example2"), ("faults", "faults"), ("demo", "demo")} <= names
    assert registry.find("paper", "example2").module == "mtjsim.studies.paper_example2.study"
    for s in registry.studies():
        assert callable(s.main())
    listing = registry.listing()
    assert "mtjsim paper example1" in listing and "mtjsim faults" in listing


def test_help_lists_every_study():
    proc = mtjsim("--help")
    assert proc.returncode == 0, proc.stderr
    for s in registry.studies():
        assert s.summary in proc.stdout, s.name
        assert s.command in proc.stdout


@pytest.mark.parametrize("command", [["paper", "example1"], ["paper", "example2"], ["faults", "example1"], ["demo"]])
def test_a_study_refuses_an_output_folder_below_a_file(tmp_path, command):
    afile = tmp_path / "a_file"
    afile.write_text("mine\n")
    proc = mtjsim(*command, "--out", str(afile / "sub"))
    assert proc.returncode == 2 and str(afile) in proc.stderr and "is a file, not a folder" in proc.stderr, proc.stderr
    assert afile.read_text() == "mine\n"
