"""Node processes in tests: whatever a test does, the process is stopped (SIGINT, then kill) when it ends."""
from __future__ import annotations

import signal
import subprocess
from contextlib import contextmanager
from typing import Iterator


@contextmanager
def stopped_at_exit(proc: subprocess.Popen, grace: float) -> Iterator[subprocess.Popen]:
    """Yield `proc`; afterwards send it SIGINT if it still runs and kill it after `grace` seconds."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(grace)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
