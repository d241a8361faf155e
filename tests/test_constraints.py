"""ci/constraints.txt, the versions CI installs, against pyproject.toml's ranges: every dependency (and
every package of the test extra) is pinned there, to one version, inside the range pyproject.toml allows.
A dependency added or a range moved without running ci/update-constraints.sh fails here, not on a fresh
machine months later."""

from __future__ import annotations

import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]


def pins() -> dict[str, str]:
    out: dict[str, str] = {}
    for line in (ROOT / "ci" / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, version = line.partition("==")
            assert sep and version and ";" not in version, f"not an exact pin: {line!r}"
            assert canonicalize_name(name) not in out, f"pinned twice: {name}"
            out[canonicalize_name(name)] = version
    return out


def requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [Requirement(r) for r in [*project["dependencies"], *project["optional-dependencies"]["test"]]]


def test_every_requirement_is_pinned_inside_its_range():
    pinned = pins()
    assert "mtjsim" not in pinned  # the project itself is what CI builds
    for req in requirements():
        name = canonicalize_name(req.name)
        assert name in pinned, f"{req.name} is not in ci/constraints.txt: run ci/update-constraints.sh"
        assert req.specifier.contains(pinned[name], prereleases=True), (
            f"{req.name}=={pinned[name]} is outside pyproject.toml's {req.specifier}: run ci/update-constraints.sh")


def test_mujoco_is_held_to_the_minor_version_ci_runs():
    """The FMU's C code uses libmujoco exports outside its public headers: pyproject.toml admits MuJoCo's
    pinned minor version only, and the next one when someone has moved the bound (and the pin) on purpose."""
    mujoco = next(r for r in requirements() if canonicalize_name(r.name) == "mujoco")
    pinned = Version(pins()["mujoco"])
    next_minor = f"{pinned.major}.{pinned.minor + 1}.0"
    assert mujoco.specifier.contains(pinned) and not mujoco.specifier.contains(next_minor, prereleases=True), (
        f"mujoco {mujoco.specifier} admits {next_minor}")
