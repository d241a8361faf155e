"""The bus-timing study's cases: one per law, and the bus layouts each is measured on.

A shipped example gets the paper's cases (the laws at the gains the paper gives them): on Example 1 TJ at the gains
of Figs. 2–3 (Kp = 60, Kd = 120), MTJ at Fig. 4's (30, 60) and CT as Fig. 4's MB case 2 (30, 60, every mass and
inertia +10 %); on Example 2 Table III's TJ, MB and MTJ (``mtjsim paper example2``'s cases). Any other scenario: each
law at the scenario's own gains. ``--set`` lines apply after a case's (so ``--set controller.kp=…`` changes every
case's gains) and ``--laws`` picks among them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mtjsim import scenarios

LAWS = ("tj", "mtj", "ct")
LABELS = {"tj": "TJ", "mtj": "MTJ", "ct": "CT"}


@dataclass(frozen=True)
class Layout:
    """One bus layout: its name, nominal bitrate and (CAN FD) data bitrate."""

    name: str
    bitrate: int
    data_bitrate: int | None = None

    @property
    def fd(self) -> bool:
        return self.data_bitrate is not None

    @property
    def sets(self) -> tuple[str, ...]:
        if self.fd:
            return ("bus.fd=true", f"bus.bitrate={self.bitrate}", f"bus.data_bitrate={self.data_bitrate}")
        return ("bus.fd=false", f"bus.bitrate={self.bitrate}")

    @property
    def x(self) -> float:
        """Where the layout sits on a bitrate axis: its bitrate (CAN FD: its data bitrate, drawn apart)."""
        return float(self.data_bitrate or self.bitrate)


LAYOUTS = (Layout("CAN 125 kbit/s", 125_000), Layout("CAN 250 kbit/s", 250_000), Layout("CAN 500 kbit/s", 500_000),
           Layout("CAN 1 Mbit/s", 1_000_000), Layout("CAN FD 1/2 Mbit/s", 1_000_000, 2_000_000),
           Layout("CAN FD 1/5 Mbit/s", 1_000_000, 5_000_000))


def _shipped(scenario: str, name: str) -> bool:
    try:
        return Path(scenarios.path(name)).resolve() == Path(scenario).resolve() or scenario == name
    except Exception:  # (no such shipped scenario)
        return False


def cases(scenario: str) -> tuple[str, dict[str, tuple[str, ...]]]:
    """(where the cases come from, law → its --set lines) for `scenario` (a shipped name or a path)."""
    if _shipped(scenario, "example1"):
        from mtjsim.studies.paper_example1.cases import CASES, MTJ, TJ2

        return ("the paper's Example 1 cases: TJ of Figs. 2–3 (Kp = 60, Kd = 120), MTJ of Fig. 4 (30, 60), CT as "
                "Fig. 4's MB case 2 (30, 60, +10 % mass)",
                {"tj": TJ2, "mtj": MTJ, "ct": CASES["fig4"]["mb2"][1:]})
    if _shipped(scenario, "example2"):
        from mtjsim.studies.paper_example2.cases import CASES as CASES2

        return ("the paper's Example 2 cases (Table III): TJ, MB (CT, 5 % mass error), MTJ",
                {"tj": CASES2["tj"], "mtj": CASES2["mtj"], "ct": CASES2["mb"]})
    return "each law at the scenario's gains", {law: (f"controller.law={law}",) for law in LAWS}
