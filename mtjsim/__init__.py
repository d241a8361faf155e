"""mtjsim: co-simulation and hardware-in-the-loop toolkit for Jacobian-transpose style robot control.

The ``mtjsim`` command (:mod:`mtjsim.cli`) is a thin layer over the engine (:mod:`mtjsim.engine`) and the
studies built on it (:mod:`mtjsim.studies`); see docs/architecture.md.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mtjsim")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0+unknown"
