"""What the C source is built for comes from the Python side, once: the generated mtj_config.h."""

from __future__ import annotations

import re
import zipfile

from fmpy import read_model_description

from plant_fmu import build, model_description
from plant_fmu.build import build_fmu
from plant_fmu.stepper import FmuStepper


def config_defines(fmu) -> dict[str, str]:
    text = zipfile.ZipFile(fmu).read("sources/mtj_config.h").decode()
    return dict(re.findall(r"^#define (\w+) (\S+)", text, flags=re.MULTILINE))


def test_default_h_is_written_from_model_description(two_link_fmu):
    assert float(config_defines(two_link_fmu)["MTJ_DEFAULT_H"]) == model_description.DEFAULT_H
    source = (build.C_DIR / "mujoco_fmu.c").read_text()
    assert "DEFAULT_H = MTJ_DEFAULT_H;" in source and not re.search(r"\b(1e-3|0\.001)\b", source)


def test_the_instance_starts_with_the_default_h(two_link_fmu):
    start = {v.name: v.start for v in read_model_description(str(two_link_fmu)).modelVariables}["h"]
    with FmuStepper(two_link_fmu, 0.01) as plant:
        assert plant.get("h")[0] == float(start) == model_description.DEFAULT_H


def test_another_default_h_changes_both_sides(tmp_path, monkeypatch):
    """One edit of DEFAULT_H moves the C default and the model description's start value together."""
    monkeypatch.setattr(model_description, "DEFAULT_H", 2.5e-4)
    fmu = build_fmu("two_link", tmp_path)
    assert config_defines(fmu)["MTJ_DEFAULT_H"] == "0.00025"
    start = {v.name: v.start for v in read_model_description(str(fmu)).modelVariables}["h"]
    with FmuStepper(fmu, 0.01) as plant:
        assert plant.get("h")[0] == float(start) == 2.5e-4
