"""Shared fixtures: one FMU built from scratch for the session (so the builder is exercised too)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from plant_fmu.build import build_fmu

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def two_link_fmu(tmp_path_factory) -> Path:
    return build_fmu("two_link", tmp_path_factory.mktemp("fmu"))


def run_python(code: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Runs `code` in a fresh interpreter (a crash there fails the test, not the test run)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout,
                          env=env, check=False)
