"""Claims and the claims matrix: what a study says, measured, and how it prints.

A :class:`Claim` is one of the paper's (or a target's) statements against one reading's runs: the
criterion, the cases it needs, the measured figure and a verdict — ``holds``, ``does not hold`` or
``not measurable``. :func:`judge` is the one place a verdict is given: a claim whose needed cases did not
all complete is not measurable whatever its figure (a failed run never drops silently out of a "for every
law" claim), and so is one whose figure the study could not take (``None``: a ratio over a zero, a figure
the study itself found at an encoding ceiling or a saturation every law shares).

A :class:`ClaimsMatrix` holds a study's claims × readings (the readings: the columns, e.g. the sampled
10 ms controller and the continuous reading, or dt = 10 ms and 1 ms, or the laws of a fault matrix), one
way round for every study; :func:`matrix_lines` is its one printer (the report's table and the CLI's).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from mtjsim.engine.report import fmt_value, md_row

HOLDS, FAILS, UNMEASURABLE = "holds", "does not hold", "not measurable"
VERDICTS = (HOLDS, FAILS, UNMEASURABLE)


@dataclass
class Claim:
    id: str
    statement: str
    criterion: str
    unit: str = ""
    cases: tuple[str, ...] = ()  # the cases (runs) the figure is taken from
    measured: Any = None
    verdict: str = UNMEASURABLE
    why: str = ""  # the figures behind the verdict (set by the study where it can say more)
    incomplete: str = ""  # the needed cases that did not complete, and why
    extra: dict = field(default_factory=dict)  # more figures for the JSON (e.g. per-law peaks)

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"claim {self.id}: verdict {self.verdict!r} is not one of {', '.join(VERDICTS)}")

    @property
    def holds(self) -> bool | None:
        """True, False, or None (not measurable)."""
        return None if self.verdict == UNMEASURABLE else self.verdict == HOLDS

    @property
    def measurable(self) -> bool:
        return self.verdict != UNMEASURABLE

    def as_dict(self) -> dict:
        """The claim as the studies' JSON has it: id, statement, measured, unit, holds (None: not
        measurable), criterion, verdict, cases; why and incomplete where there is one."""
        out = {"id": self.id, "statement": self.statement, "measured": self.measured, "unit": self.unit,
               "holds": self.holds, "criterion": self.criterion, "verdict": self.verdict, "cases": list(self.cases)}
        if self.why:
            out["why"] = self.why
        if self.incomplete:
            out["incomplete"] = self.incomplete
        return {**out, **self.extra}


def judge(cid: str, statement: str, *, criterion: str, measured: Any, holds: bool | None, unit: str = "",
          cases: Iterable[str] = (), incomplete: Mapping[str, str] | None = None, **extra: Any) -> Claim:
    """The verdict on a claim. `holds`: the criterion on `measured` (None: the study could not take the
    figure). `incomplete`: case → why it did not complete, for every case of the reading that did not;
    if any of the claim's `cases` is among them, the claim is not measurable and its figure dropped."""
    cases = tuple(cases)
    missing = [incomplete[c] for c in cases if incomplete and c in incomplete]
    if missing:
        return Claim(cid, statement, criterion, unit, cases, None, UNMEASURABLE, incomplete="; ".join(missing),
                     extra=extra)
    if measured is None or holds is None:
        return Claim(cid, statement, criterion, unit, cases, measured, UNMEASURABLE, extra=extra)
    return Claim(cid, statement, criterion, unit, cases, measured, HOLDS if holds else FAILS, extra=extra)


@dataclass
class ClaimsMatrix:
    """Claims × readings. `readings`: name → column label, in order; `labels`: how a case or law key
    reads in a cell (a figure per law: ``{"tj": 3.1}`` → ``TJ 3.1``)."""

    readings: dict[str, str] = field(default_factory=dict)
    labels: Mapping[str, str] = field(default_factory=dict)
    _rows: dict[str, dict[str, Claim]] = field(default_factory=dict)

    def add(self, reading: str, claims: Iterable[Claim], label: str | None = None) -> None:
        """One reading's claims (a column); a claim id the matrix has not seen starts a row."""
        self.readings.setdefault(reading, label or reading)
        for c in claims:
            self._rows.setdefault(c.id, {})[reading] = c

    def ids(self) -> list[str]:
        return list(self._rows)

    def row(self, cid: str) -> dict[str, Claim]:
        """The claim `cid` in each reading that has it (reading → Claim)."""
        return self._rows.get(cid, {})

    def cell(self, cid: str, reading: str) -> Claim | None:
        return self._rows.get(cid, {}).get(reading)

    def column(self, reading: str) -> list[Claim]:
        return [cells[reading] for cells in self._rows.values() if reading in cells]

    def claims(self) -> list[Claim]:
        """Every cell, row by row."""
        return [c for cells in self._rows.values() for c in cells.values()]

    def any_measured(self) -> bool:
        return any(c.measurable for c in self.claims())

    def as_dict(self) -> dict:
        """{"readings": {name: label}, "claims": [{id, statement, unit, criterion, "readings": {name: claim}}]}."""
        rows = []
        for cid, cells in self._rows.items():
            first = next(iter(cells.values()))
            rows.append({"id": cid, "statement": first.statement, "unit": first.unit, "criterion": first.criterion,
                         "readings": {name: c.as_dict() for name, c in cells.items()}})
        return {"readings": dict(self.readings), "claims": rows}


def figure_text(v: Any, labels: Mapping[str, str] | None = None) -> str:
    """A measured figure for a table cell: fmt_value, with a per-case figure's keys read by `labels`."""
    if isinstance(v, dict) and labels:
        v = {labels.get(k, k): x for k, x in v.items()}
    return fmt_value(v)


def verdict_text(c: Claim | None, labels: Mapping[str, str] | None = None) -> str:
    """One cell of the matrix: the figure and the verdict, or why it is not measurable."""
    if c is None:
        return "not run"
    if c.verdict == UNMEASURABLE:
        if c.incomplete:
            return f"{UNMEASURABLE} ({c.incomplete})"
        return UNMEASURABLE if c.measured is None else f"{figure_text(c.measured, labels)} ({UNMEASURABLE})"
    verdict = HOLDS if c.verdict == HOLDS else f"**{FAILS}**"
    return f"{figure_text(c.measured, labels)} ({verdict})"


def matrix_lines(m: ClaimsMatrix) -> list[str]:
    """The claims matrix as a Markdown table: a row per claim, a column per reading (cells escaped)."""
    names = list(m.readings)
    lines = [md_row(["paper", "measure (criterion)", *(m.readings[n] for n in names)]),
             md_row(["---"] * (2 + len(names))).replace(" ", "")]
    for cid in m.ids():
        cells = m.row(cid)
        first = next(iter(cells.values()))
        measure = f"{first.unit} ({first.criterion})" if first.unit else first.criterion
        lines.append(md_row([first.statement, measure, *(verdict_text(cells.get(n), m.labels) for n in names)]))
    return lines
