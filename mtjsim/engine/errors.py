"""The ways a command fails (:mod:`bridge.errors`: one root, :class:`MtjsimError`), here for the engine and
the studies, and :func:`report`: how the CLI and the nodes alike say an error and end with its status."""

from __future__ import annotations

import os
import sys
import traceback

from bridge.errors import BadInput, MtjsimError, RunFailed, exit_status

__all__ = ["BadInput", "MtjsimError", "RunFailed", "exit_status", "report"]


def report(exc: BaseException, prog: str = "mtjsim") -> int:
    """Says `exc` on stderr as the command `prog` ends by it, and returns its exit status: an MtjsimError
    by its kind (2 bad input, 1 failed), an interrupt 130, anything else (a bug) 1 as an internal error
    (its traceback with MTJSIM_DEBUG=1)."""
    status = exit_status(exc)
    if isinstance(exc, SystemExit):  # argparse's way, or a caller's sys.exit
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if isinstance(exc, KeyboardInterrupt):
        detail = f": {exc}" if str(exc) else ""
        print(f"{prog}: interrupted{detail}", file=sys.stderr)
    elif isinstance(exc, MtjsimError):
        print(f"{prog}: {'error' if status == 2 else 'failed'}: {exc}", file=sys.stderr)
    else:
        if os.environ.get("MTJSIM_DEBUG"):
            traceback.print_exception(exc)
        print(f"{prog}: failed: internal error: {type(exc).__name__}: {exc} (MTJSIM_DEBUG=1 for the traceback)",
              file=sys.stderr)
    return status
