"""mtjsim: co-simulation and hardware-in-the-loop toolkit for Jacobian-transpose style robot control.

The Python API (:mod:`mtjsim.api`, docs/python-api.md): :func:`run`, :func:`analyze`, :func:`sweep`,
:func:`paper`, :func:`replay` return results as objects; bad input raises :class:`ScenarioError` (a :class:`BadInput`),
every error mtjsim raises on purpose is an :class:`MtjsimError`. The ``mtjsim`` command (:mod:`mtjsim.cli`)
is a thin layer over the engine (:mod:`mtjsim.engine`) and the studies built on it (:mod:`mtjsim.studies`);
see docs/architecture.md.
"""

import os
from importlib.metadata import PackageNotFoundError, version
from typing import Any

# mtjsim never renders: without this, importing MuJoCo loads GLFW (≈ 65 ms in every process: the runner, the
# API's caller and every node, spawned or forked). Set before anything imports MuJoCo; a user's own setting wins.
os.environ.setdefault("MUJOCO_GL", "disable")

from bridge.errors import BadInput, MtjsimError, RunFailed
from mtjsim.api import StudyResult, analyze, load, paper, replay, run, sweep

try:
    __version__ = version("mtjsim")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0+unknown"

__all__ = ["BadInput", "MtjsimError", "ReplayLogError", "ReplayResult", "RunFailed", "RunResult", "ScenarioError",
           "StudyResult", "analyze", "load", "paper", "replay", "run", "sweep"]


def __getattr__(name: str) -> Any:  # these live with the engine, whose imports are heavy
    if name == "ScenarioError":
        from mtjsim.engine.scenario import ScenarioError

        return ScenarioError
    if name == "RunResult":
        from mtjsim.engine.results import RunResult

        return RunResult
    if name in ("ReplayResult", "ReplayLogError"):
        from mtjsim.engine import replay

        return getattr(replay, name)
    raise AttributeError(f"module 'mtjsim' has no attribute {name!r}")
