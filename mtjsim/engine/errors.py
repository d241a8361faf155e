"""The two ways a command fails (:mod:`bridge.errors`: one root, :class:`MtjsimError`), here for the engine
and the studies."""

from bridge.errors import BadInput, MtjsimError, RunFailed, exit_status

__all__ = ["BadInput", "MtjsimError", "RunFailed", "exit_status"]
