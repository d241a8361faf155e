"""Shared fixtures: one FMU built from scratch for the session (so the builder is exercised too)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from plant_fmu.build import build_fmu

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
# The helpers beside the tests import by name under --import-mode=importlib too; the package itself comes
# from wherever it is installed (the checkout is never put on the path: the wheel stage tests the wheel).
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))
if os.environ.get("MTJSIM_TEST_INSTALLED") == "1":
    import mtjsim.engine

    assert not Path(mtjsim.__file__).resolve().is_relative_to(ROOT), (
        f"the installed package was to be tested, but mtjsim comes from the checkout: {mtjsim.__file__}")


@pytest.fixture
def vcan0() -> str:
    from inproc_helpers import require_interface

    require_interface("vcan0")
    return "vcan0"


@pytest.fixture(scope="session")
def unattacked_ticks(tmp_path_factory) -> Callable[[float], bytes]:
    """ticks(duration): ticks.csv of Example 1's in-process run of `duration` s, made once a session for each
    duration (no plots: under the VM's emulation they cost more than the run), the reference that runs over a
    bus, attacked or not, are compared with byte for byte (the test files share it: in the VM stage each run is
    tens of seconds)."""
    made: dict[float, bytes] = {}

    def ticks(duration: float) -> bytes:
        if duration not in made:
            from inproc_helpers import EXAMPLE1, run

            from mtjsim.engine.plan import load_scenario

            out = tmp_path_factory.mktemp("unattacked")
            run(load_scenario(EXAMPLE1, ["engine=inproc", f"timing.duration={duration}"]), out, plots=False)
            made[duration] = (out / "ticks.csv").read_bytes()
        return made[duration]

    return ticks


@pytest.fixture(scope="session")
def two_link_fmu(tmp_path_factory) -> Path:
    return build_fmu("two_link", tmp_path_factory.mktemp("fmu"))


def run_python(code: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Runs `code` in a fresh interpreter (a crash there fails the test, not the test run)."""
    env = dict(os.environ, PYTHONPATH=str(TESTS))  # the helpers only; the package as installed
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout,
                          env=env, check=False)
