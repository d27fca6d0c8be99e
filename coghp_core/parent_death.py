"""A child process that must not outlive the process that started it (a `coghp bench` cell's
`coghp train` and `coghp eval`): it gets SIGTERM when that parent dies, even by kill -9.

The parent names itself in the child's environment (`child_env`); the child's `coghp` entry point
calls `stop_with_parent` first. On Linux that sets PR_SET_PDEATHSIG, so `coghp train` stops at its
next update with a checkpoint as on any SIGTERM; on every platform a parent already gone by then
(it died before the child got this far) ends the child at once.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

PARENT_PID_ENV = "COGHP_PARENT_PID"
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def child_env(env: dict[str, str]) -> dict[str, str]:
    """`env` for a child that should stop when this process dies."""
    return {**env, PARENT_PID_ENV: str(os.getpid())}


def stop_with_parent() -> None:
    """In a child started with `child_env`: ask for SIGTERM at the parent's death, and send it now if
    the parent is already gone. Without the variable (a command typed by hand) this does nothing."""
    parent = os.environ.pop(PARENT_PID_ENV, None)  # popped: this process's own children have another parent
    if parent is None:
        return
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    # Checked after prctl: a parent that dies from here on signals us, one that died before is seen here.
    if os.getppid() != int(parent):
        os.kill(os.getpid(), signal.SIGTERM)
