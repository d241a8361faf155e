"""The builder: reproducible FMUs, the content-hash cache, the model description it writes."""

from __future__ import annotations

import zipfile

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from plant_fmu import build
from plant_fmu.build import UnknownModelError, build_fmu, fmu_path


def test_fmpy_validate_reports_no_problems(two_link_fmu):
    assert validate_fmu(str(two_link_fmu)) == []


def test_model_description_contract(two_link_fmu):
    md = read_model_description(str(two_link_fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == "two_link"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    for name, causality in [("tau[1]", "input"), ("tau[2]", "input"), ("q[1]", "output"), ("q[2]", "output"),
                            ("qd[1]", "output"), ("qd[2]", "output"), ("q0[1]", "parameter"),
                            ("q0[2]", "parameter"), ("qd0[1]", "parameter"), ("qd0[2]", "parameter"),
                            ("h", "parameter")]:
        assert by_name[name].causality == causality, name
    assert by_name["tau[1]"].unit == "N.m" and by_name["q[1]"].unit == "rad" and by_name["qd[2]"].unit == "rad/s"
    assert float(by_name["h"].start) == 1e-3
    assert [float(by_name[f"q0[{i}]"].start) for i in (1, 2)] == [0.03, 1.5707963267948966]
    assert [float(by_name[f"qd0[{i}]"].start) for i in (1, 2)] == [1.5, -1.0]
    assert len(by_name) == 11


def test_build_is_reproducible(two_link_fmu, tmp_path):
    again = build_fmu("two_link", tmp_path)
    assert again.read_bytes() == two_link_fmu.read_bytes()


def test_cache_builds_once_per_content(tmp_path, monkeypatch):
    monkeypatch.setenv("MTJSIM_CACHE", str(tmp_path))
    calls = []
    real_build = build.build_fmu
    monkeypatch.setattr(build, "build_fmu",
                        lambda name, out, xml=None: calls.append(name) or real_build(name, out, xml))
    first = fmu_path("two_link")
    second = fmu_path("two_link")
    assert first == second and first.is_file() and first.is_relative_to(tmp_path)
    assert calls == ["two_link"]
    assert zipfile.ZipFile(first).testzip() is None


def test_cache_key_follows_the_model(tmp_path, monkeypatch):
    """Changing the model (or the C source) changes the hash, so a stale FMU is never served."""
    models = tmp_path / "models"
    models.mkdir()
    xml = (build.MODELS_DIR / "two_link.xml").read_text()
    (models / "two_link.xml").write_text(xml)
    monkeypatch.setattr(build, "MODELS_DIR", models)
    before = build.content_hash("two_link")
    (models / "two_link.xml").write_text(xml.replace('mass="3.0"', 'mass="3.1"'))
    assert build.content_hash("two_link") != before


def test_a_variant_is_cached_by_its_own_content(tmp_path, monkeypatch):
    """An FMU built from another MJCF of the model (a variant) is keyed by that file's content, holds it as
    resources/NAME.xml, and the shipped model's FMU is unchanged."""
    monkeypatch.setenv("MTJSIM_CACHE", str(tmp_path / "cache"))
    xml = (build.MODELS_DIR / "two_link.xml").read_text()
    variant = tmp_path / "v" / "two_link.xml"
    variant.parent.mkdir()
    variant.write_text(xml.replace('mass="3.0"', 'mass="3.1"'))
    assert build.content_hash("two_link", variant) != build.content_hash("two_link")
    assert build.content_hash("two_link", build.MODELS_DIR / "two_link.xml") == build.content_hash("two_link")
    path = fmu_path("two_link", variant)
    assert path.parent.name == build.content_hash("two_link", variant)[:20] and path.name == "two_link.fmu"
    assert zipfile.ZipFile(path).read("resources/two_link.xml") == variant.read_bytes()
    assert fmu_path("two_link").parent.name == build.content_hash("two_link")[:20]


def test_unknown_model_names_the_choices():
    with pytest.raises(UnknownModelError,
                       match="unknown model 'three_link'; available: free_flyer, point_mass, two_link"):
        build_fmu("three_link", build.MODELS_DIR)
