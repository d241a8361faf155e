"""What the C source is built for comes from the Python side, once: the generated mtj_config.h."""

from __future__ import annotations

import re
import zipfile

import pytest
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


def test_value_references_are_written_from_model_description(two_link_fmu, tmp_path):
    """mtj_config.h and modelDescription.xml carry the one layout, for models of different sizes."""
    for name, fmu in (("two_link", two_link_fmu), ("point_mass", build_fmu("point_mass", tmp_path))):
        iface = model_description.read_interface(name, build.model_xml(name))
        defines = config_defines(fmu)
        assert {g: int(defines[f"MTJ_VR_{g.upper()}"]) for g in iface.value_references} == iface.value_references
        declared = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
        assert {g: declared[g if g == "h" else f"{g}[1]"] for g in iface.value_references} == iface.value_references
    source = (build.C_DIR / "mujoco_fmu.c").read_text()
    enum = dict(re.findall(r"^  (VR_\w+) = ([^,\n]+)", source, flags=re.MULTILINE))
    groups = ("H", "Q0", "QD0", "TAU", "Q", "QD")
    assert enum == {f"VR_{g}": f"MTJ_VR_{g}" for g in groups} | {"VR_END": "VR_QD + NV"}


def test_a_layout_the_source_does_not_implement_fails_the_build(tmp_path, monkeypatch):
    def reordered(self):  # outputs first: what the C lookups do not implement
        return {"q": 0, "qd": self.nq, "h": self.nq + self.nv, "q0": self.nq + self.nv + 1,
                "qd0": 2 * self.nq + self.nv + 1, "tau": 2 * self.nq + 2 * self.nv + 1}

    monkeypatch.setattr(model_description.ModelInterface, "value_references", property(reordered))
    with pytest.raises(build.BuildError, match="not the layout"):
        build_fmu("two_link", tmp_path)
