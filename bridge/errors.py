"""The one root of mtjsim's errors and the two kinds a command fails by.

Every error mtjsim raises on purpose is an :class:`MtjsimError`; its class says how a command ends
(``exit_status``): :class:`BadInput` (2: the user's input is wrong, the message names the file, key and
reason) or :class:`RunFailed` (1: the run itself failed, the message says why). The CLI and the nodes map
an error to an exit status by :func:`exit_status` alone. It lives here, in the package every other one
imports, so that the plant, the controller and the engine raise kinds of the same root.
"""

from __future__ import annotations


class MtjsimError(Exception):
    """An error mtjsim raises on purpose (never a bug): the message says what is wrong."""

    exit_status = 1


class BadInput(MtjsimError):
    """Bad input from the user (exit status 2); the message names what is wrong."""

    exit_status = 2


class RunFailed(MtjsimError):
    """The run itself failed (exit status 1); the message says why and what was written."""

    exit_status = 1


def exit_status(exc: BaseException) -> int:
    """The exit status a command ends with after `exc`: 2 bad input, 1 a failed run (or a bug), 130 an
    interrupt."""
    if isinstance(exc, KeyboardInterrupt):
        return 130
    if isinstance(exc, MtjsimError):
        return exc.exit_status
    return 1
