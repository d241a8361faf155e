"""``mtjsim stand-in`` on a tiny grid with short runs: the report names the assumption beside a verdict that
changes across it (TJ's 10 ms loop, unstable with the model's wrist, ρ = 10.35, stable with a wrist of 64 times its
inertia, ρ = 0.995: the linear analysis' own flip), MB's 10 ms radius is the same at every variant (Kd·dt = 3 > 2
whatever the plant), and the shipped sweep file is the study's full grid."""

from __future__ import annotations

import json

import pytest

from mtjsim import scenarios
from mtjsim.studies import stand_in as si
from mtjsim.studies.kit import FAILS, HOLDS
from mtjsim.studies.sweep_spec import load_sweep

TINY = {"wrist_inertia": (1.0, 64.0), "mount_y": (0.25, 0.35)}


@pytest.fixture(autouse=True)
def own_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("MTJSIM_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("stand_in")
    mp = pytest.MonkeyPatch()
    mp.setenv("MTJSIM_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    try:
        return out, si.reproduce(out, TINY, 0.3, serial=True, progress=False)
    finally:
        mp.undo()


def test_the_report_names_the_assumption_beside_the_verdict_that_changes_across_it(study):
    out, r = study
    tj = next(c for c in r["readings"]["10ms"]["changes"] if c["id"] == "stable_tj")
    assert tj["nominal"] == FAILS and tj["nominal_measured"] == pytest.approx(10.348, abs=1e-3)
    assert tj["differs_at"] == ["I64x L0.5 y0.25", "I64x L0.5 y0.35"] and tj["depends_on"] == ["wrist_inertia"]
    heavy = r["matrices"]["10ms"].cell("stable_tj", "I64x L0.5 y0.25")
    assert heavy.verdict == HOLDS and heavy.measured == pytest.approx(0.995, abs=1e-3)
    md = (out / "stand_in.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| TJ's sampled loop") and "10.35 " in line)
    assert "**wrist_inertia**" in row and "I64x L0.5 y0.25: 0.995" in row, row
    assert "short runs" in md
    # the mounts decide no linear verdict (the short runs' figures may move with them)
    for reading in si.READINGS:
        assert all("mount_y" not in c["depends_on"] for c in r["readings"][reading]["changes"]
                   if c["id"].startswith("stable_"))
    data = json.loads((out / "stand_in.json").read_text())
    assert data["readings"]["10ms"]["changes"][0]["id"] == "stable_tj"


def test_mb_10ms_radius_is_the_same_at_every_variant(study):
    _, r = study
    radii = {v["label"]: r["linear"][v["label"]]["mb"]["10ms"]["spectral_radius"] for v in r["variants"]}
    assert len(radii) == 4 and max(radii.values()) - min(radii.values()) < 1e-9, radii
    assert min(radii.values()) > 2  # unstable whatever the plant
    row = next(c for c in r["readings"]["10ms"]["changes"] if c["id"] == "stable_mb")
    assert row["differs_at"] == [] and row["depends_on"] == []


def test_every_run_completed_and_the_claims_are_judged_on_them(study):
    out, r = study
    assert r["incomplete"] == []
    assert len(list((out / "runs" / "points").iterdir())) == 4 * 3 * 2
    # a run-based claim's cells exist for every variant (the runs are too short for most to be measurable)
    assert set(r["matrices"]["1ms"].row("fig7_mtj_saturates")) == {v["label"] for v in r["variants"]}


def test_the_variants_and_their_edits():
    assert si.NOMINAL.edits() == [] and si.variants(si.QUICK_GRID)[0] == si.NOMINAL
    v = si.Variant(4.0, 0.7, 0.35)
    assert v.differs(si.NOMINAL) == ["wrist_inertia", "wrist_length", "mount_y"]
    assert "arm2_mount pos=0.375 -0.35 0" in v.edits() and "arm1_link4 length=0.7" in v.edits()
    assert "arm1_link4 inertial diaginertia=0.2 0.2 0.2" in v.edits()
    with pytest.raises(si.BadInput, match="unknown assumption"):
        si.variants({"wrist_mass": (1.0,)})


def test_the_shipped_sweep_is_the_full_grid_over_the_whole_manoeuvre():
    text = scenarios.shipped_sweeps()["stand_in"].read_text()
    assert text == si.sweep_text(si.FULL_GRID, si.FULL_DURATION), "regenerate with stand_in.sweep_text"
    sweep = load_sweep("stand_in", validate=False)
    assert len(sweep.points) == 24 * 3 * 2
    assert {p.case for p in sweep.points} == {v.label for v in si.variants(si.FULL_GRID)}
