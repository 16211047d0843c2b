"""Child processes that end with the command that started them, even when it is killed with
SIGKILL (Linux: PR_SET_PDEATHSIG, as aa_viz.control.pool.exit_with_parent does for the training
workers)."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from collections.abc import Callable

PR_SET_PDEATHSIG = 1


def die_with_parent() -> Callable[[], None] | None:
    """A `preexec_fn` for subprocess: the kernel sends the child SIGKILL when this process dies;
    a child whose parent is already gone exits at once. None off Linux."""
    if not sys.platform.startswith("linux"):
        return None
    parent = os.getpid()
    libc = ctypes.CDLL(None, use_errno=True)  # loaded here: nothing to load after fork

    def preexec() -> None:
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os._exit(1)

    return preexec


def call_tied(command: list[str]) -> int:
    """subprocess.call(command) with a child that dies with this process: on an exception here
    (Ctrl+C, SIGTERM, SIGHUP) subprocess.call kills it, on SIGKILL of this process the kernel."""
    return subprocess.call(command, preexec_fn=die_with_parent())
