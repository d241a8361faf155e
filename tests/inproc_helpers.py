"""Running scenarios in-process from tests."""

from __future__ import annotations

from pathlib import Path

from cosim.assembly import load_scenario
from cosim.results import read_ticks
from cosim.run import run

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE1 = ROOT / "scenarios" / "example1.toml"


def run_case(out: Path, *overrides: str, scenario: Path = EXAMPLE1) -> tuple[dict, dict]:
    """Runs a scenario in the in-process loop; returns (summary, ticks columns)."""
    s = load_scenario(scenario, ["bus.interface=inproc", *overrides])
    summary = run(s, out)
    return summary, read_ticks(out / "ticks.csv")
