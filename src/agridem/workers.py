"""Worker processes that do not outlive the run that started them.

A run killed outright (``kill``, a cluster's time limit) gets no chance to stop
its pool, and spawned workers would go on computing, alone, for as long as their
share of the run lasts. :func:`die_with_parent`, given as a pool's initializer,
ties each worker to its parent: on Linux the kernel sends the worker SIGTERM when
the parent dies (``prctl(PR_SET_PDEATHSIG)``); where that is not available the
worker at least refuses to start for a parent that is already gone.
"""
from __future__ import annotations

import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent_pid: int) -> None:
    """Pool initializer: end this process with SIGTERM when ``parent_pid`` exits."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
        except (OSError, AttributeError):
            pass
    # The parent may have died before the request took effect.
    if os.getppid() != parent_pid:
        os._exit(1)
