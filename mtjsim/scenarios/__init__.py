"""The scenarios shipped with mtjsim (TOML files beside this module), found by name from anywhere:
``mtjsim run example1`` is this folder's ``example1.toml``; a path still works."""

from __future__ import annotations

import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent


def shipped() -> dict[str, Path]:
    """Name → file of every shipped scenario."""
    return {p.stem: p for p in sorted(HERE.glob("*.toml"))}


def description(path: Path) -> str:
    """A scenario's one-line description: its ``description`` key, else its first comment line."""
    text = path.read_text()
    try:
        desc = tomllib.loads(text).get("description")
    except tomllib.TOMLDecodeError:
        desc = None
    if isinstance(desc, str):
        return desc
    for line in text.splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").strip()
    return ""


def resolve(name_or_path: str | Path) -> Path:
    """A scenario file: `name_or_path` if it exists, else the shipped scenario of that name; a missing
    file is returned as it is (the loader says "no such file", naming the shipped ones)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    found = shipped().get(str(name_or_path))
    return found if found is not None else path


def path(name: str) -> Path:
    """The shipped scenario `name` (KeyError naming the shipped ones if there is none)."""
    try:
        return shipped()[name]
    except KeyError:
        raise KeyError(f"no shipped scenario {name!r}; shipped: {', '.join(shipped())}") from None


def shipped_sweeps() -> dict[str, Path]:
    """Name → file of every shipped sweep (``mtjsim/scenarios/sweeps/*.toml``: ``mtjsim sweep NAME``)."""
    return {p.stem: p for p in sorted((HERE / "sweeps").glob("*.toml"))}
