"""Sweep files: a base scenario and axes over any scenario key, expanded into points.

A sweep file is TOML::

    description = "one line"
    scenario = "example1"              # a shipped scenario's name, or a path relative to this file
    set = ["engine=inproc"]            # overrides of every point (--set syntax)

    [[block]]                          # any number of blocks; their points follow one another
    name = "k_ratio"
    set = ["controller.k_mode=const"]  # the block's own overrides
    n = 1                              # random draws (with [block.random]); seed = their seed
    [block.cases]                      # named sets of overrides: one axis, called "case"
    tj = ["controller.law=tj"]
    [block.grid]                       # the product of these axes, in this order (the last varies fastest)
    "controller.k_const" = [0.0, 0.5, 0.9]            # a list of values
    "controller.kp" = { geomspace = [0.6, 1800, 9] }  # or linspace = [a, b, n], range = [start, stop(, step)]
    [block.random]                     # drawn n times, seeded: uniform, loguniform = [lo, hi],
    "noise.seed" = { integers = [0, 1000000] }       # normal = [mean, sd], integers = [lo, hi), choice = [...]

A file without ``[[block]]`` is one block whose ``cases``, ``grid``, ``random``, ``n`` and ``seed`` are
top-level tables and keys. The points of a block are: for each draw (outermost), each case, each grid
combination. Every point is the list of ``key=value`` overrides that reproduces it with ``mtjsim run``
on the base scenario: the sweep's ``set``, the block's, the case's, the axes' values, then the
command line's ``--set`` (which may not set a key an axis or a case varies). Values made by
``linspace``/``geomspace`` are rounded to 12 significant digits; random draws are kept exact (their
``repr``, which TOML reads back to the same float).

Everything is checked before anything runs: unknown keys, wrong types, empty axes, and every point
loaded and planned as ``mtjsim run`` would (:class:`SweepError`, exit status 2, naming the file, the
block, the axis and the value).

Plot options of a block (all optional): ``heatmap = { x = COL, y = COL, values = [COL, ...], logx =
bool, logy = bool, overlay = "k_ratio" | "kp_kd" }`` (the overlay: the linear analysis' stability
boundary drawn over it, for x = Δt·Kp/Kd and y = a constant k, or x = Kd and y = Kp), ``scatter = { x =
COL, y = COL, color = COL, logx = bool, logy = bool, overlay = … }`` (a numeric colour gets a colour
bar, another one a colour per value), ``distributions = { values = [COL, ...], group = COL }`` and
``compare_analysis = true`` (each point's stability from simulation against the linear analysis,
disagreements listed). COL is a column of the results table (see :mod:`mtjsim.studies.sweep_table`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtjsim import scenarios
from mtjsim.engine.errors import BadInput
from mtjsim.engine.scenario import Scenario, ScenarioError, parse_override, schema, toml_literal

GRID_SPECS = ("linspace", "geomspace", "range")
RANDOM_SPECS = ("uniform", "loguniform", "normal", "integers", "choice")
BLOCK_KEYS = ("name", "description", "set", "cases", "grid", "random", "n", "seed", "compare_analysis", "heatmap",
              "scatter", "distributions")
TOP_KEYS = ("description", "scenario", "set", "block")
OVERLAYS = ("k_ratio", "kp_kd")
GRID_DIGITS = 12


class SweepError(BadInput):
    """A sweep file (or its --set) is wrong: the message names the file, the block, the axis and why."""


def scenario_hash(resolved: dict) -> str:
    """What identifies a point's run: its resolved scenario (a re-run skips a finished point whose
    resolved scenario is unchanged)."""
    return hashlib.sha256(json.dumps(resolved, sort_keys=True, default=str).encode()).hexdigest()


@dataclass
class Block:
    name: str
    description: str = ""
    sets: tuple[str, ...] = ()
    cases: dict[str, tuple[str, ...]] = field(default_factory=dict)
    grid: list[tuple[str, list]] = field(default_factory=list)
    random: list[tuple[str, str, list]] = field(default_factory=list)  # (key, distribution, parameters)
    n: int = 1
    seed: int = 0
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return self.n * max(len(self.cases), 1) * math.prod(len(v) for _, v in self.grid)

    @property
    def swept_keys(self) -> list[str]:
        return [k for k, _ in self.grid] + [k for k, _, _ in self.random]


@dataclass
class Point:
    """One run of the sweep: the overrides that reproduce it on the base scenario, and what they give."""

    index: int
    block: str
    case: str
    draw: int
    values: dict[str, Any]  # the swept keys' values (grid and random axes)
    sets: list[str]
    origins: list[str]  # where each of `sets` comes from (for error messages)
    scenario: Scenario | None = None
    resolved: dict | None = None
    hash: str = ""

    @property
    def folder(self) -> str:
        return f"points/{self.index:04d}"


@dataclass
class Sweep:
    path: Path
    name: str
    description: str
    scenario: Path  # the base scenario
    sets: tuple[str, ...]
    cli_sets: tuple[str, ...]
    blocks: list[Block]
    points: list[Point] = field(default_factory=list)

    def block(self, name: str) -> Block:
        return next(b for b in self.blocks if b.name == name)


# -- reading -------------------------------------------------------------------------------------------


def resolve(name_or_path: str | Path) -> Path:
    """A sweep file: the path if it exists, else the shipped sweep of that name (mtjsim/scenarios/sweeps/)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    return scenarios.shipped_sweeps().get(str(name_or_path), path)


def load_sweep(name_or_path: str | Path, cli_sets: Sequence[str] = (), *, validate: bool = True) -> Sweep:
    """Reads, expands and (`validate`) checks a sweep file; every point loaded and planned."""
    path = resolve(name_or_path)
    src = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        shipped = ", ".join(scenarios.shipped_sweeps()) or "none"
        raise SweepError(f"{src}: no such file, and no shipped sweep of that name (shipped: {shipped})") from None
    except IsADirectoryError:
        raise SweepError(f"{src}: is a directory, not a sweep file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{src}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"{src}: cannot read: {exc}") from None
    blocks_raw = raw.get("block")
    inline = {k: raw[k] for k in BLOCK_KEYS if k in raw and k not in ("description", "set")}
    unknown = [k for k in raw if k not in TOP_KEYS and k not in BLOCK_KEYS]
    if unknown:
        raise SweepError(f"{src}: unknown key {unknown[0]!r}; valid: {', '.join(TOP_KEYS + BLOCK_KEYS[2:])}")
    if blocks_raw is not None and inline:
        raise SweepError(f"{src}: {next(iter(inline))!r} at the top level and [[block]] tables: put the axes in "
                         "the blocks, or use no [[block]]")
    if blocks_raw is None:
        blocks_raw = [{"name": "main", **inline}]
    if not isinstance(blocks_raw, list) or not blocks_raw or not all(isinstance(b, dict) for b in blocks_raw):
        raise SweepError(f"{src}: block: expected [[block]] tables")
    if "scenario" not in raw:
        raise SweepError(f"{src}: scenario: missing (the base scenario: a shipped name or a path)")
    base = raw["scenario"]
    if not isinstance(base, str) or not base:
        raise SweepError(f"{src}: scenario: expected a scenario name or path, got {base!r}")
    base_path = Path(base)
    if not base_path.is_absolute() and (path.parent / base_path).exists():
        base_path = (path.parent / base_path).resolve()
    else:
        base_path = scenarios.resolve(base)
        if not base_path.exists():
            raise SweepError(f"{src}: scenario: {base!r} is no file (relative to the sweep file) and no shipped "
                             f"scenario (shipped: {', '.join(scenarios.shipped())})")
        base_path = base_path.resolve()
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"{src}: description: expected a string, got {description!r}")
    sets = _sets(src, "set", raw.get("set", []))
    cli = tuple(cli_sets)
    for text in cli:
        _check_set(f"--set {text}", text)
    blocks = [_block(src, i, b) for i, b in enumerate(blocks_raw)]
    names = [b.name for b in blocks]
    if len(set(names)) != len(names):
        raise SweepError(f"{src}: block names must differ, got {names}")
    sweep = Sweep(path.resolve(), path.stem, description, base_path, sets, cli, blocks)
    _clashes(sweep)
    sweep.points = expand(sweep)
    if validate:
        check_points(sweep)
    return sweep


def _sets(src: str, where: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SweepError(f"{src}: {where}: expected a list of \"key=value\" strings, got {value!r}")
    for text in value:
        _check_set(f"{src}: {where}", text)
    return tuple(value)


def _known_keys() -> set[str]:
    return {r["key"] for r in schema()}


def _check_key(where: str, key: str) -> None:
    if key not in _known_keys():
        section = key.partition(".")[0]
        hint = f" in [{section}]" if any(k.startswith(section + ".") for k in _known_keys()) else ""
        raise SweepError(f"{where}: unknown scenario key {key!r}{hint} (mtjsim run --help lists the keys)")


def _check_set(where: str, text: str) -> None:
    try:
        key, _ = parse_override(text)
    except ScenarioError as exc:
        raise SweepError(f"{where}: {text!r}: {exc.reason}") from None
    _check_key(f"{where}: {text!r}", key)


def _block(src: str, i: int, raw: dict) -> Block:
    name = raw.get("name", f"block{i + 1}")
    if not isinstance(name, str) or not name or "/" in name:
        raise SweepError(f"{src}: block {i + 1}: name: expected a non-empty string without '/', got {name!r}")
    where = f"{src}: block {name!r}"
    unknown = [k for k in raw if k not in BLOCK_KEYS]
    if unknown:
        raise SweepError(f"{where}: unknown key {unknown[0]!r}; valid: {', '.join(BLOCK_KEYS)}")
    block = Block(name, str(raw.get("description", "")), _sets(where, "set", raw.get("set", [])))
    cases = raw.get("cases", {})
    if not isinstance(cases, dict):
        raise SweepError(f"{where}: cases: expected a table of name = [\"key=value\", ...]")
    if "cases" in raw and not cases:
        raise SweepError(f"{where}: cases: empty (give at least one case, or leave the table out)")
    block.cases = {str(k): _sets(where, f"case {k!r}", v) for k, v in cases.items()}
    grid = raw.get("grid", {})
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: grid: expected a table of \"key\" = values")
    for key, spec in grid.items():
        _check_key(f"{where}: grid", key)
        block.grid.append((key, _grid_values(f"{where}: grid {key!r}", spec)))
    rnd = raw.get("random", {})
    if not isinstance(rnd, dict):
        raise SweepError(f"{where}: random: expected a table of \"key\" = {{ distribution = [...] }}")
    for key, spec in rnd.items():
        _check_key(f"{where}: random", key)
        block.random.append((key, *_distribution(f"{where}: random {key!r}", spec)))
    for opt in ("n", "seed"):
        if opt in raw:
            v = raw[opt]
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if opt == "n" else 0):
                raise SweepError(f"{where}: {opt}: expected an integer ≥ {1 if opt == 'n' else 0}, got {v!r}")
            setattr(block, opt, v)
    if "n" in raw and not block.random:
        raise SweepError(f"{where}: n: draws without [random] axes would repeat the same points")
    if not block.grid and not block.random and not block.cases:
        raise SweepError(f"{where}: no axes: give [grid], [random] or [cases]")
    keys = block.swept_keys
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup:
        raise SweepError(f"{where}: {dup!r} is swept twice")
    block.options = _options(where, raw)
    return block


def _number_list(where: str, spec: Any, kind: str, size: int | None) -> list:
    if not isinstance(spec, list) or (size is not None and len(spec) != size) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in spec):
        shape = f"[{', '.join(['number'] * size)}]" if size else "[numbers]"
        raise SweepError(f"{where}: {kind} expects {shape}, got {spec!r}")
    return spec


def _grid_values(where: str, spec: Any) -> list:
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{where}: empty axis (give at least one value)")
        return list(spec)
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in GRID_SPECS:
        raise SweepError(f"{where}: expected a list of values or one of {{ {' | '.join(GRID_SPECS)} = [...] }}, "
                         f"got {spec!r}")
    kind, args = next(iter(spec.items()))
    if kind == "range":
        if not isinstance(args, list) or len(args) not in (2, 3) or not all(
                isinstance(v, int) and not isinstance(v, bool) for v in args):
            raise SweepError(f"{where}: range expects [start, stop] or [start, stop, step] (integers), got {args!r}")
        if len(args) == 3 and args[2] == 0:
            raise SweepError(f"{where}: range: step 0")
        values = list(range(*args))
    else:
        a, b, n = _number_list(where, args, kind, 3)
        if isinstance(n, float) or n < 1:
            raise SweepError(f"{where}: {kind}: the count must be an integer ≥ 1, got {n!r}")
        if kind == "geomspace" and (a <= 0 or b <= 0):
            raise SweepError(f"{where}: geomspace: both ends must be > 0, got {a!r}, {b!r}")
        raw = np.linspace(a, b, n) if kind == "linspace" else np.geomspace(a, b, n)
        values = [float(f"{v:.{GRID_DIGITS}g}") for v in raw]
    if not values:
        raise SweepError(f"{where}: {kind} gives no values: {args!r}")
    return values


def _distribution(where: str, spec: Any) -> tuple[str, list]:
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in RANDOM_SPECS:
        raise SweepError(f"{where}: expected one of {{ {' | '.join(RANDOM_SPECS)} = [...] }}, got {spec!r}")
    kind, args = next(iter(spec.items()))
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise SweepError(f"{where}: choice expects a non-empty list of values, got {args!r}")
        return kind, list(args)
    lo, hi = _number_list(where, args, kind, 2)
    if kind == "integers" and not (isinstance(lo, int) and isinstance(hi, int) and lo < hi):
        raise SweepError(f"{where}: integers expects [low, high) with integers low < high, got {args!r}")
    if kind in ("uniform", "loguniform") and not lo < hi:
        raise SweepError(f"{where}: {kind} expects [low, high] with low < high, got {args!r}")
    if kind == "loguniform" and lo <= 0:
        raise SweepError(f"{where}: loguniform: low must be > 0, got {lo!r}")
    if kind == "normal" and hi < 0:
        raise SweepError(f"{where}: normal expects [mean, standard deviation ≥ 0], got {args!r}")
    return kind, [lo, hi]


def _options(where: str, raw: dict) -> dict:
    opts: dict[str, Any] = {}
    if "compare_analysis" in raw:
        if not isinstance(raw["compare_analysis"], bool):
            raise SweepError(f"{where}: compare_analysis: expected true or false")
        opts["compare_analysis"] = raw["compare_analysis"]
    shapes = {"heatmap": {"x": str, "y": str, "values": list, "logx": bool, "logy": bool, "overlay": str},
              "scatter": {"x": str, "y": str, "color": str, "logx": bool, "logy": bool, "overlay": str},
              "distributions": {"values": list, "group": str}}
    for name, keys in shapes.items():
        if name not in raw:
            continue
        value = raw[name]
        if not isinstance(value, dict):
            raise SweepError(f"{where}: {name}: expected a table ({', '.join(keys)})")
        for k, v in value.items():
            if k not in keys:
                raise SweepError(f"{where}: {name}.{k}: unknown; valid: {', '.join(keys)}")
            if not isinstance(v, keys[k]) or (keys[k] is list and not all(isinstance(c, str) for c in v)):
                raise SweepError(f"{where}: {name}.{k}: expected {keys[k].__name__}, got {v!r}")
        if value.get("overlay", OVERLAYS[0]) not in OVERLAYS:
            raise SweepError(f"{where}: {name}.overlay: {value['overlay']!r} is not one of {', '.join(OVERLAYS)}")
        for need in {"heatmap": ("x", "y"), "scatter": ("x", "y"), "distributions": ("values",)}[name]:
            if need not in value:
                raise SweepError(f"{where}: {name}: missing {need!r}")
        opts[name] = dict(value)
    return opts


def _clashes(sweep: Sweep) -> None:
    """A --set of the command line may not set what an axis or a case varies (it would flatten it)."""
    for text in sweep.cli_sets:
        key = parse_override(text)[0]
        for b in sweep.blocks:
            if key in b.swept_keys:
                raise SweepError(f"--set {text}: {key} is an axis of block {b.name!r} in {sweep.path}; a --set "
                                 "would give every point the same value")
            for case, sets in b.cases.items():
                if any(parse_override(s)[0] == key for s in sets):
                    raise SweepError(f"--set {text}: {key} is set by case {case!r} of block {b.name!r} in "
                                     f"{sweep.path}; a --set would override the cases")


# -- expansion -------------------------------------------------------------------------------------------


def _draw(rng: np.random.Generator, kind: str, args: list) -> Any:
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
    if kind == "normal":
        return float(rng.normal(args[0], args[1]))
    if kind == "integers":
        return int(rng.integers(args[0], args[1]))
    return args[int(rng.integers(0, len(args)))]  # choice


def expand(sweep: Sweep) -> list[Point]:
    """The points, in order: block after block; in a block, draw, case, then the grid (last axis fastest)."""
    points: list[Point] = []
    where = str(sweep.path)
    for b in sweep.blocks:
        rng = np.random.default_rng(b.seed)
        cases = list(b.cases.items()) or [("", ())]
        grid_keys = [k for k, _ in b.grid]
        combos = list(itertools.product(*[v for _, v in b.grid]))
        for draw in range(b.n):
            drawn = {key: _draw(rng, kind, args) for key, kind, args in b.random}
            for case, case_sets in cases:
                for combo in combos:
                    values = {**dict(zip(grid_keys, combo, strict=True)), **drawn}
                    sets = [*sweep.sets, *b.sets, *case_sets, *(f"{k}={toml_literal(v)}" for k, v in values.items()),
                            *sweep.cli_sets]
                    origins = ([f"{where}: set"] * len(sweep.sets) + [f"{where}: block {b.name!r}: set"] * len(b.sets)
                               + [f"{where}: block {b.name!r}: case {case!r}"] * len(case_sets)
                               + [f"{where}: block {b.name!r}: {'grid' if k in grid_keys else 'random'} axis {k!r}"
                                  for k in values]
                               + ["--set"] * len(sweep.cli_sets))
                    points.append(Point(len(points), b.name, case, draw, values, sets, origins))
    return points


def check_points(sweep: Sweep) -> None:
    """Loads and plans every point as ``mtjsim run`` would (without building the FMU): bad values show
    here, attributed to the axis, case or set they come from."""
    from mtjsim.engine.plan import load_scenario, make_plan

    cache: dict[tuple[str, ...], tuple[Scenario, dict]] = {}
    for p in sweep.points:
        key = tuple(p.sets)
        if key not in cache:
            try:
                s = load_scenario(sweep.scenario, p.sets)
                make_plan(s, build=False)
            except ScenarioError as exc:
                raise SweepError(_attribute(exc, p)) from None
            cache[key] = (s, s.to_dict())
        p.scenario, p.resolved = cache[key]
        p.hash = scenario_hash(p.resolved)


def _attribute(exc: ScenarioError, p: Point) -> str:
    """The error of a point's scenario, named by where its bad value comes from."""
    value = f" (point {p.index}" + (f", case {p.case!r}" if p.case else "") + ")"
    if exc.source.startswith("--set "):
        text = exc.source[len("--set "):]
        for s, origin in zip(reversed(p.sets), reversed(p.origins), strict=True):
            if s == text:
                shown = f"--set {text}" if origin == "--set" else f"{origin}: {text!r}"
                return f"{shown}: {exc.key}: {exc.reason}{value}" if exc.key else f"{shown}: {exc.reason}{value}"
    return f"{exc}{value}"
