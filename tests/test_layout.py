"""The layout (docs/architecture.md): the wheel installs exactly four top-level packages, and the import
rule holds — which package may import which, walked over every module's imports (its syntax tree, so an
import inside a function counts too)."""

from __future__ import annotations

import ast
import importlib.metadata
import importlib.util
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP_LEVEL = {"bridge", "controller", "mtjsim", "plant_fmu"}

# what each part may import of the project (a part is the longest prefix of a module's name listed here);
# nothing but the CLI's own entry (mtjsim.__main__) imports the CLI
MAY_IMPORT: dict[str, set[str]] = {
    "bridge": {"bridge"},
    "controller": {"bridge", "controller"},
    "plant_fmu": {"bridge", "plant_fmu"},
    "mtjsim.scenarios": set(),
    "mtjsim.engine": {"bridge", "controller", "plant_fmu", "mtjsim.engine", "mtjsim.scenarios"},
    "mtjsim.studies": {"bridge", "controller", "plant_fmu", "mtjsim.engine", "mtjsim.scenarios", "mtjsim.studies"},
    "mtjsim.api": {"bridge", "mtjsim.engine", "mtjsim.studies"},
    "mtjsim.__init__": {"bridge", "mtjsim.api", "mtjsim.engine"},
    "mtjsim.cli": {"bridge", "controller", "plant_fmu", "mtjsim", "mtjsim.engine", "mtjsim.scenarios",
                   "mtjsim.studies"},
    "mtjsim.__main__": {"mtjsim.cli"},
}


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.submodule_search_locations, name
    return Path(next(iter(spec.submodule_search_locations)))


def _modules() -> dict[str, Path]:
    found = {}
    for top in TOP_LEVEL:
        base = _package_dir(top)
        for path in base.rglob("*.py"):
            parts = [top, *path.relative_to(base).with_suffix("").parts]
            if parts[-1] == "__init__" and len(parts) > 2:
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _imports(path: Path, module: str, modules: set[str] | None = None) -> set[str]:
    """The project's modules (or names in them) that `module` imports: ``from pkg import mod`` is mod."""
    modules = set(_modules()) if modules is None else modules
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert not node.level, f"{module}: a relative import (the project writes absolute ones)"
            name = node.module or ""
            subs = {f"{name}.{a.name}" for a in node.names}
            out.update(s for s in subs if s in modules)  # `from mtjsim import scenarios`: the module
            if not subs <= modules:
                out.add(name)  # names defined in `name` itself
    return {n for n in out if n.split(".")[0] in TOP_LEVEL}


def _part(module: str) -> str:
    if module == "mtjsim":
        return "mtjsim.__init__"
    return max((p for p in MAY_IMPORT if module == p or module.startswith(p + ".")), key=len)


def _allowed(target: str, allowed: set[str]) -> bool:
    return any(target == a or target.startswith(a + ".") for a in allowed)


def test_the_import_rule_holds_for_every_module():
    modules = _modules()
    assert len(modules) > 60 and "mtjsim.engine.node" in modules and "mtjsim.cli" in modules
    broken = []
    for module, path in sorted(modules.items()):
        allowed = MAY_IMPORT[_part(module)]
        for target in sorted(_imports(path, module, set(modules))):
            if target.startswith("mtjsim.cli") and module not in ("mtjsim.cli", "mtjsim.__main__"):
                broken.append(f"{module} imports the CLI ({target})")
            elif not _allowed(target, allowed):
                broken.append(f"{module} imports {target} ({_part(module)} may import {sorted(allowed)})")
    assert not broken, "\n".join(broken)


def test_the_rule_is_checked_not_assumed(tmp_path):
    # the walker sees an import inside a function, and a forbidden one is reported
    path = tmp_path / "probe.py"
    path.write_text("def f():\n    from mtjsim.cli import main\n    import controller.node\n")
    found = _imports(path, "plant_fmu.probe")
    assert found >= {"mtjsim.cli", "controller.node"}
    assert not _allowed("controller.node", MAY_IMPORT["plant_fmu"])
    assert _allowed("bridge.errors", MAY_IMPORT["plant_fmu"])


def test_the_wheel_installs_exactly_the_four_packages(tmp_path):
    if os.environ.get("MTJSIM_TEST_INSTALLED") == "1":  # the wheel as installed: its own record
        dist = importlib.metadata.distribution("mtjsim")
        names = [str(f) for f in dist.files or ()]
        tops = {n.split("/")[0] for n in names if ".dist-info" not in n and not n.startswith("..")}
        top_level = set((dist.read_text("top_level.txt") or "").split())
    else:  # built from the checkout's committed files (as ci/wheel-stage.sh builds it from a clean tree)
        src = tmp_path / "src"
        src.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", "HEAD"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(src)], input=archive.stdout, check=True)
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp_path), str(src)],
                       check=True, capture_output=True, timeout=600)
        with zipfile.ZipFile(next(tmp_path.glob("mtjsim-*.whl"))) as z:
            names = z.namelist()
            top_level = set(z.read(next(n for n in names if n.endswith("top_level.txt"))).decode().split())
        tops = {n.split("/")[0] for n in names if ".dist-info/" not in n}
    assert tops == TOP_LEVEL and top_level == TOP_LEVEL, (tops, top_level)
    assert {"mtjsim/scenarios/example1.toml", "mtjsim/scenarios/README.md", "mtjsim/scenarios/sweeps/mc_laws.toml",
            "mtjsim/engine/node.py", "plant_fmu/c/mujoco_fmu.c"} <= set(names)


@pytest.mark.parametrize("pair", [("plant_fmu", "controller"), ("controller", "plant_fmu")])
def test_the_two_sides_never_import_each_other(pair):
    side, other = pair
    modules = _modules()
    for module, path in modules.items():
        if module.split(".")[0] == side:
            assert not any(t.split(".")[0] == other for t in _imports(path, module)), module
