"""Worker set-up for the LocalCluster a sweep starts (a dask preload module).

The worker processes are in the terminal's process group, so Ctrl-C reaches them too; they ignore it
and the client, which gets it as well, stops them in order (cancel, close the cluster: the nanny
terminates each worker process, whose co-simulation nodes follow through PR_SET_PDEATHSIG). Workers of
an existing cluster are not touched.
"""

from __future__ import annotations

import signal
import threading


def dask_setup(worker) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
