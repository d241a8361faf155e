"""Builds a self-contained FMI 2.0 Co-Simulation FMU from an MJCF model in ``plant_fmu/models``.

The FMU holds ``binaries/linux64/NAME.so`` with MuJoCo's ``libmujoco`` beside it (found through an
``$ORIGIN`` rpath, so no ``mujoco`` package is needed where it runs), ``sources/`` (the C source, the
FMI headers, the generated configuration and how to compile them), the model in ``resources/`` and
MuJoCo's licence in ``documentation/``. Only the ``mujoco`` wheel (headers + library) and the system
C compiler are needed to build it.

:func:`fmu_path` is how other code gets an FMU: it builds once per content hash (C source, headers,
model, this builder, MuJoCo version, compiler) into a cache directory and returns the cached file.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import math
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import mujoco

from bridge.errors import BadInput, RunFailed
from plant_fmu import model_description, unpacked

PACKAGE_DIR = Path(__file__).resolve().parent
C_DIR = PACKAGE_DIR / "c"
MODELS_DIR = PACKAGE_DIR / "models"
C_SOURCES = ("mujoco_fmu.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
PLATFORM = "linux64"


class BuildError(RunFailed):
    """The FMU could not be built (no compiler, compile error, broken mujoco package)."""


class UnknownModelError(BuildError, BadInput):
    """The name given is not one of the models in plant_fmu/models (bad input)."""

    exit_status = 2


def available_models() -> list[str]:
    return sorted(p.stem for p in MODELS_DIR.glob("*.xml"))


def model_xml(name: str) -> Path:
    path = MODELS_DIR / f"{name}.xml"
    if not path.is_file():
        raise UnknownModelError(f"unknown model {name!r}; available: {', '.join(available_models())}")
    return path


@dataclass(frozen=True)
class MujocoDist:
    include_dir: Path
    library: Path  # libmujoco.so.X.Y.Z, linked by its exact file name
    license_files: tuple[Path, ...]

    @staticmethod
    def find() -> MujocoDist:
        pkg = Path(mujoco.__file__).resolve().parent
        libs = sorted(pkg.glob("libmujoco.so.*"))
        if not (pkg / "include" / "mujoco" / "mujoco.h").is_file() or not libs:
            raise BuildError(f"the mujoco package at {pkg} has no include/mujoco/mujoco.h or libmujoco.so.*")
        licenses: list[Path] = []
        for dist in ("mujoco-core", "mujoco"):
            try:
                files = importlib.metadata.distribution(dist).files or []
            except importlib.metadata.PackageNotFoundError:
                continue
            licenses += [Path(f.locate()) for f in files if "/licenses/" in str(f) and Path(f.locate()).is_file()]
            if licenses:
                break
        return MujocoDist(pkg / "include", libs[-1], tuple(licenses))


def _compiler() -> str:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler: {cc!r} is not on PATH (install gcc, or set CC)")
    return cc


def _compiler_version(cc: str) -> str:
    out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    return out.stdout.splitlines()[0] if out.stdout else cc


def _model_file(name: str, xml: Path | None) -> Path:
    """The MJCF an FMU of `name` is built from: `xml` (a variant, e.g. plant_fmu.edits'), else the shipped one."""
    if xml is None:
        return model_xml(name)
    if not xml.is_file():
        raise BuildError(f"no such MJCF file {str(xml)!r} for model {name!r}")
    return xml


def content_hash(name: str, xml: Path | None = None) -> str:
    """Hash of everything that determines the FMU's bytes (the model: `xml` if given, else the shipped one)."""
    h = hashlib.sha256()
    for path in [*(C_DIR / f for f in C_SOURCES), _model_file(name, xml), Path(__file__),
                 Path(model_description.__file__)]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    cc = _compiler()
    h.update(mujoco.__version__.encode())
    h.update(_compiler_version(cc).encode())
    return h.hexdigest()


def _compile_command(cc: str, src: Path, out: Path, dist: MujocoDist) -> list[str]:
    return [
        cc, "-std=c11", "-O2", "-fPIC", "-shared", "-pthread", "-fvisibility=hidden", "-Wall", "-Wextra",
        "-Werror", "-Wno-format-security", f"-I{src}", f"-I{dist.include_dir}", str(src / "mujoco_fmu.c"),
        "-o", str(out), f"-L{dist.library.parent}", f"-l:{dist.library.name}", "-Wl,-rpath,$ORIGIN",
        # every symbol resolved at link time: a libmujoco without one the source uses fails the build
        "-Wl,-z,defs", "-lm",
    ]


def _c_double(value: float) -> str:
    """A C literal of exactly this double (Python's repr is the shortest text that reads back as it)."""
    if not math.isfinite(value):
        raise BuildError(f"{value!r} has no C literal")
    return repr(float(value))


def config_header(name: str, guid: str, iface: model_description.ModelInterface) -> str:
    """The text of the generated ``mtj_config.h``: what the C source is built for."""
    vr = iface.value_references
    if not all(re.fullmatch(r"[a-z][a-z0-9_]*", group) for group in vr):
        raise BuildError(f"value reference groups {list(vr)} are not all C identifiers")
    if not model_description.DEFAULT_H > 0:
        raise BuildError(f"model_description.DEFAULT_H = {model_description.DEFAULT_H!r} must be > 0")
    return (
        "/* Generated by plant_fmu/build.py from the model and plant_fmu/model_description.py; see BUILD.md. */\n"
        f"#define MODEL_IDENTIFIER {name}\n"
        f'#define MTJ_GUID "{guid}"\n'
        f"#define MTJ_NQ {iface.nq}\n"
        f"#define MTJ_NV {iface.nv}\n"
        f"#define MTJ_DEFAULT_H {_c_double(model_description.DEFAULT_H)} /* s */\n"
        "/* first value reference of each variable group (ModelInterface.value_references) */\n"
        + "".join(f"#define MTJ_VR_{group.upper()} {int(offset)}\n" for group, offset in vr.items())
    )


def build_fmu(name: str, out_dir: Path, xml: Path | None = None) -> Path:
    """Compiles and packs ``out_dir/NAME.fmu`` from model `xml` (default: the shipped ``NAME.xml``); returns its
    path. The model goes into the FMU as ``resources/NAME.xml`` whatever its file is called."""
    xml = _model_file(name, xml)
    try:
        iface = model_description.read_interface(name, xml)
    except ValueError as exc:
        raise BuildError(str(exc)) from exc
    digest = content_hash(name, xml)
    guid = "{" + str(uuid.UUID(digest[:32])) + "}"
    dist = MujocoDist.find()
    cc = _compiler()
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"mtjsim-build-{name}-") as tmp:
        root = Path(tmp)
        src = root / "sources"
        binaries = root / "binaries" / PLATFORM
        src.mkdir()
        binaries.mkdir(parents=True)
        for f in C_SOURCES:
            shutil.copy2(C_DIR / f, src / f)
        (src / "mtj_config.h").write_text(config_header(name, guid, iface))
        cmd = _compile_command(cc, src, binaries / f"{name}.so", dist)
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise BuildError(f"compiling {name}.so failed ({shlex.join(cmd)}):\n{proc.stderr}")
        shutil.copy2(dist.library, binaries / dist.library.name)
        portable = _compile_command("cc", Path("sources"), Path(f"binaries/{PLATFORM}/{name}.so"),
                                    MujocoDist(Path("<mujoco>/include"), Path(f"<mujoco>/{dist.library.name}"), ()))
        (src / "BUILD.md").write_text(
            f"# Building {name}.so\n\n"
            f"Needs MuJoCo {mujoco.__version__}'s headers and `{dist.library.name}` (the `mujoco` wheel ships\n"
            "both) and a C11 compiler. From the FMU's root, with `<mujoco>` the wheel's package directory:\n\n"
            f"    {shlex.join(portable)}\n\n"
            f"then copy `<mujoco>/{dist.library.name}` into `binaries/{PLATFORM}/`.\n"
            "`mtj_config.h` holds the model identifier, the GUID, the model's nq/nv (the binary checks\n"
            f"them against `resources/{name}.xml` when instantiated), the default of the parameter h and\n"
            "the value references of the variable groups (the source checks them against its layout).\n"
        )
        (root / "resources").mkdir()
        shutil.copy2(xml, root / "resources" / f"{name}.xml")
        shutil.copy2(MODELS_DIR / "README.md", root / "resources" / "README.md")
        doc = root / "documentation"
        doc.mkdir()
        for lic in dist.license_files:
            shutil.copy2(lic, doc / f"mujoco-{lic.name}")
        (doc / "index.html").write_text(
            f"<html><body><h1>{name}</h1><p>MuJoCo {mujoco.__version__} model {name} "
            f"(nq={iface.nq}, nv={iface.nv}) as an FMI 2.0 Co-Simulation FMU, built by mtjsim. "
            "MuJoCo is licensed under the Apache License 2.0 (mujoco-LICENSE).</p></body></html>\n"
        )
        tool = f"mtjsim {_own_version()} (MuJoCo {mujoco.__version__})"
        (root / "modelDescription.xml").write_text(model_description.render(iface, guid, tool))
        target = out_dir / f"{name}.fmu"
        partial = out_dir / f".{name}.fmu.{os.getpid()}.part"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    info = zipfile.ZipInfo(path.relative_to(root).as_posix(), date_time=(2020, 1, 1, 0, 0, 0))
                    info.compress_type = zipfile.ZIP_DEFLATED
                    info.external_attr = (path.stat().st_mode & 0o777) << 16
                    zf.writestr(info, path.read_bytes())
        os.replace(partial, target)  # atomic: a reader never sees half an FMU
    return target


def _own_version() -> str:
    try:
        return importlib.metadata.version("mtjsim")
    except importlib.metadata.PackageNotFoundError:
        return "dev"


def cache_dir() -> Path:
    base = os.environ.get("MTJSIM_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME", "~/.cache"), "mtjsim")
    return Path(base).expanduser() / "fmu"


def fmu_path(name: str, xml: Path | None = None) -> Path:
    """The FMU for model `name` (built from `xml` if given: a variant of it), built on first use and cached by
    content hash."""
    folder = cache_dir() / content_hash(name, xml)[:20]
    target = folder / f"{name}.fmu"
    if not target.is_file():
        build_fmu(name, folder, xml)
    unpacked.unpack_beside(target)  # once: every instance then shares it (plant_fmu.unpacked)
    return target
