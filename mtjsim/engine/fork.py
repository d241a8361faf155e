"""Starting a node as a child process without paying for its imports: a fork of the runner.

A node spawned as ``python -m mtjsim.engine.node plant nodes/scenario.json …`` spends about half a second
importing NumPy, MuJoCo, FMPy, cantools and python-can before it does anything; the runner has all of them
loaded already. :func:`fork_call` forks the runner and runs a function in the child (the engine gives it the
node's entry point, :func:`mtjsim.engine.node.node_main`, on the same resolved scenario file the spawned node
would read), its output going to the node's log, and never returns into the runner's code: the child ends
with ``os._exit`` and the function's exit status. :class:`Forked` is the parent's handle on it, shaped like
``subprocess.Popen`` for what the engine uses.

Forking is safe only from a process with one thread (another thread may hold a lock the child would
wait for forever): :func:`can_fork` says so, and the engine spawns the node instead otherwise (a run
inside a Dask worker, a test's thread).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable


def can_fork() -> bool:
    return hasattr(os, "fork") and threading.active_count() == 1


class Forked:
    """The parent's handle on a forked child (``poll``, ``wait``, ``send_signal``, ``kill``, ``returncode``
    as ``subprocess.Popen`` has them: a negative return code is the signal that ended it)."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        start = time.monotonic()
        while (code := self.poll()) is None:
            if timeout is not None and time.monotonic() - start > timeout:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
            time.sleep(0.005)
        return code

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def fork_call(main: Callable[[], int], log_fd: int, setup: Callable[[], None]) -> Forked:
    """Forks; the child runs ``main()`` with stdout and stderr on `log_fd` and stdin on /dev/null, after
    `setup()` (process group, parent-death signal), and exits with the status it returns."""
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid:
        return Forked(pid)
    code = 1
    try:  # the child: whatever happens, it never returns into the caller
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        # the host's sys.stdout/stderr may not be fds 1 and 2 at all (pytest's capture, a notebook's stream)
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 (for the child's life)
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        setup()
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        code = main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    except BaseException:  # reported in the node's log, then the child ends
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)
