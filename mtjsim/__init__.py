"""mtjsim: co-simulation and hardware-in-the-loop toolkit for Jacobian-transpose style robot control.

The Python API (:mod:`mtjsim.api`, docs/python-api.md): :func:`run`, :func:`analyze`, :func:`sweep`,
:func:`paper` return results as objects; bad input raises :class:`ScenarioError` (a :class:`BadInput`),
every error mtjsim raises on purpose is an :class:`MtjsimError`. The ``mtjsim`` command (:mod:`mtjsim.cli`)
is a thin layer over the engine (:mod:`mtjsim.engine`) and the studies built on it (:mod:`mtjsim.studies`);
see docs/architecture.md.
"""

from importlib.metadata import PackageNotFoundError, version
from typing import Any

from bridge.errors import BadInput, MtjsimError, RunFailed
from mtjsim.api import Run, StudyResult, analyze, load, paper, run, sweep

try:
    __version__ = version("mtjsim")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0+unknown"

__all__ = ["BadInput", "MtjsimError", "Run", "RunFailed", "ScenarioError", "StudyResult", "analyze", "load",
           "paper", "run", "sweep"]


def __getattr__(name: str) -> Any:  # ScenarioError lives with the schema, which imports the registries
    if name == "ScenarioError":
        from mtjsim.engine.scenario import ScenarioError

        return ScenarioError
    raise AttributeError(f"module 'mtjsim' has no attribute {name!r}")
