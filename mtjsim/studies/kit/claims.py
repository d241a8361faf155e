"""Claims and the claims matrix: what a study says, measured, and how it prints.

A :class:`Claim` is one of the paper's (or a target's) statements against one reading's runs: the
criterion, the cases it needs, the measured figure and a verdict — ``holds``, ``does not hold`` or
``not measurable``. :func:`judge` is the one place a verdict is given: a claim whose needed cases did not
all complete is not measurable whatever its figure (a failed run never drops silently out of a "for every
law" claim), and so is one whose figure the study could not take (``None``: a ratio over a zero, a figure
the study itself found at an encoding ceiling or a saturation every law shares).

The other rules a verdict follows, all here: a claim whose needed cases did not converge in their step
(``unconverged``: a continuous run's ladder that ended with its figure still moving) is not measurable (not
converged); so is one the study finds cannot be measured (``not_measurable``: every law at the same limit, a
figure at the frames' encoding ceiling, a plant whose geometry cannot show it), the reason said. A verdict that
changes within the plausible range of a measurement choice (the RMS window, a threshold's tolerance) carries
both: the choice it rests on, and each :class:`Alternative` with its figure and verdict (:attr:`Claim.sensitive`).

A :class:`ClaimsMatrix` holds a study's claims × readings (the readings: the columns, e.g. the sampled
10 ms controller and the continuous reading, or dt = 10 ms and 1 ms, or the laws of a fault matrix), one
way round for every study; :func:`matrix_lines` is its one printer (the report's table and the CLI's).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from mtjsim.engine.report import fmt_value, md_row

HOLDS, FAILS, UNMEASURABLE = "holds", "does not hold", "not measurable"
VERDICTS = (HOLDS, FAILS, UNMEASURABLE)


@dataclass(frozen=True)
class Alternative:
    """The same claim's figure under another plausible measurement choice (e.g. ``RMS over t ≥ 2 s``):
    `holds` is the criterion on `measured` (None: not measurable)."""

    choice: str
    measured: Any
    holds: bool | None

    @property
    def verdict(self) -> str:
        return UNMEASURABLE if self.measured is None or self.holds is None else HOLDS if self.holds else FAILS

    def as_dict(self) -> dict:
        return {"choice": self.choice, "measured": self.measured, "verdict": self.verdict}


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
    reason: str = ""  # why it is not measurable, other than an incomplete case (not converged, a shared limit, …)
    rests_on: str = ""  # the measurement choice `measured` is taken under (e.g. "RMS over t ≥ 5 s")
    alternatives: tuple[Alternative, ...] = ()  # the figure under other plausible choices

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

    @property
    def sensitive(self) -> list[Alternative]:
        """The alternatives whose verdict differs from this one (both measurable): the verdict rests on the choice."""
        if not self.measurable:
            return []
        return [a for a in self.alternatives if a.verdict != UNMEASURABLE and a.verdict != self.verdict]

    def as_dict(self) -> dict:
        """The claim as the studies' JSON has it: id, statement, measured, unit, holds (None: not
        measurable), criterion, verdict, cases; why and incomplete where there is one."""
        out = {"id": self.id, "statement": self.statement, "measured": self.measured, "unit": self.unit,
               "holds": self.holds, "criterion": self.criterion, "verdict": self.verdict, "cases": list(self.cases)}
        if self.why:
            out["why"] = self.why
        if self.incomplete:
            out["incomplete"] = self.incomplete
        if self.reason:
            out["not_measurable_because"] = self.reason
        if self.rests_on:
            out["rests_on"] = self.rests_on
        if self.alternatives:
            out["alternatives"] = [a.as_dict() for a in self.alternatives]
            out["verdict_rests_on_choice"] = bool(self.sensitive)
        return {**out, **self.extra}


def judge(cid: str, statement: str, *, criterion: str, measured: Any, holds: bool | None, unit: str = "",
          cases: Iterable[str] = (), incomplete: Mapping[str, str] | None = None,
          unconverged: Mapping[str, str] | None = None, not_measurable: str = "", rests_on: str = "",
          alternatives: Iterable[Alternative] = (), **extra: Any) -> Claim:
    """The verdict on a claim. `holds`: the criterion on `measured` (None: the study could not take the
    figure). `incomplete`: case → why it did not complete, for every case of the reading that did not;
    if any of the claim's `cases` is among them, the claim is not measurable and its figure dropped.
    `unconverged`: case → why its figure for this claim did not converge; any of the claim's cases among
    them makes it not measurable (not converged), its figure kept for the record. `not_measurable`: the
    study's reason the figure is not evidence (every law at one limit, an encoding ceiling, …). `rests_on`
    and `alternatives`: the measurement choice `measured` is taken under, and the figure under the others."""
    cases = tuple(cases)
    alternatives = tuple(alternatives)
    keep = {"extra": extra, "rests_on": rests_on, "alternatives": alternatives}
    missing = [incomplete[c] for c in cases if incomplete and c in incomplete]
    if missing:
        return Claim(cid, statement, criterion, unit, cases, None, UNMEASURABLE, incomplete="; ".join(missing),
                     **keep)
    moving = [unconverged[c] for c in cases if unconverged and c in unconverged]
    if moving:
        return Claim(cid, statement, criterion, unit, cases, measured, UNMEASURABLE,
                     reason="not converged: " + "; ".join(moving), **keep)
    if not_measurable:
        return Claim(cid, statement, criterion, unit, cases, measured, UNMEASURABLE, reason=not_measurable, **keep)
    if measured is None or holds is None:
        return Claim(cid, statement, criterion, unit, cases, measured, UNMEASURABLE, **keep)
    return Claim(cid, statement, criterion, unit, cases, measured, HOLDS if holds else FAILS, **keep)


def at_one_limit(peaks: Mapping[str, float], limit: float, rel: float = 1e-3) -> bool:
    """Whether every case's figure sits at `limit` (within `rel`): a comparison of such figures measures the
    limit, not the cases (a saturation every law shares, a command pinned at its frames' encoding ceiling)."""
    return bool(peaks) and math.isfinite(limit) and all(abs(v - limit) <= rel * abs(limit) for v in peaks.values())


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
        what = f"{UNMEASURABLE}: {c.reason}" if c.reason else UNMEASURABLE
        return what if c.measured is None else f"{figure_text(c.measured, labels)} ({what})"
    verdict = HOLDS if c.verdict == HOLDS else f"**{FAILS}**"
    text = f"{figure_text(c.measured, labels)} ({verdict})"
    if c.sensitive:
        text += f"; rests on {c.rests_on or 'this choice'}: " + "; ".join(
            f"{a.choice} gives {figure_text(a.measured, labels)} ({a.verdict})" for a in c.sensitive)
    return text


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
