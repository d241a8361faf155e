"""Declaring configuration keys: what a valid value is, its default and its meaning.

A component that is configured from a scenario (a control law, a trajectory, a frame protection)
declares its keys as a frozen dataclass whose fields are made with :func:`param`. The scenario schema
(``mtjsim.engine.scenario``) is derived from these declarations, so a new component brings its keys with it:
the scenario loader validates them, ``mtjsim run --help`` and the keys table list them.

The metadata is plain data (kind, choices, bounds, size rule, unit, doc), readable without importing
anything of the loader.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

KINDS = ("float", "int", "str", "bool", "floats", "ints", "table", "strs")
SIZES = ("", "nq", "nv", "ntask")


def param(default: Any, kind: str, *, choices: Sequence[str] | Mapping = (), size: str = "", low: float | None = None,
          low_open: bool = False, high: float | None = None, unit: str = "", doc: str = "", inf: bool = False) -> Any:
    """A configuration key. `kind` is one of :data:`KINDS`; `size` (vectors) is ``nq``, ``nv`` or
    ``ntask``: the vector has one value per coordinate, velocity or task axis (or one for all).
    `choices` may be a registry (a mapping by name): then its names are the choices, as registered now.
    A number is finite unless `inf` says that +inf is a value of the key (its doc says what it means: no
    limit); NaN never is."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; valid: {', '.join(KINDS)}")
    if size not in SIZES:
        raise ValueError(f"unknown size rule {size!r}; valid: {', '.join(SIZES[1:])}")
    live = choices if isinstance(choices, Mapping) else tuple(choices)
    meta = {"kind": kind, "choices": live, "size": size, "low": low, "low_open": low_open, "high": high,
            "unit": unit, "doc": doc, "inf": inf}
    if isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def params_of(options: type) -> list[dataclasses.Field]:
    """The declared keys of an options dataclass (those made with :func:`param`)."""
    return [f for f in dataclasses.fields(options) if "kind" in f.metadata]


@dataclasses.dataclass(frozen=True)
class NoOptions:
    """A component without keys of its own."""
