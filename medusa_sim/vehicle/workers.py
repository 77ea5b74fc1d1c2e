"""What a worker process of a pool sets up before its runs (kept light: the parent that builds
the pool imports this module, not MuJoCo)."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

#: prctl's option that has the kernel signal this process when its parent dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Have the kernel kill this process (SIGKILL) when its parent dies, however the parent
    dies (SIGKILL, the OOM killer): a pool's workers and a video's drawing processes would
    otherwise live on, each holding hundreds of MB, waiting for work that never comes. If the
    parent is already gone (it died before this call), exit now.

    Linux only (``prctl(PR_SET_PDEATHSIG)``); elsewhere only the second check is made. The kernel
    sends the signal when the *thread* that started this process ends: the pools here are
    started and used by one thread, the caller's, which outlives them.

    Args:
        parent_pid: the process that started this one (``os.getpid()`` there).
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent_pid:
        os._exit(1)


def pool_worker(parent_pid: int) -> None:
    """A campaign's or sweep's pool worker: dies with its parent (:func:`die_with_parent`). The
    pool's ``initializer``, with ``initargs=(os.getpid(),)``; its runs are given
    :class:`medusa_sim.vehicle.execution.InThread` (one core per run) by their tasks."""
    die_with_parent(parent_pid)
