"""Rerun logging for policy_node: the agent's position, the goal and each decoded subgoal chain.

Built on the shared `RunRecorder` (coghp_ros/rerun_log.py), so a policy_node recording has the
same entities, colours and timelines as a sim_node one. Each new goal starts a new "episode"
segment (task 0: not an OGBench evaluation task); each action is one step.

Every Rerun call (importing rerun, opening the sink, logging, flushing, closing) runs on one
background thread: the control path only puts the arrays on a queue. A failing sink (no viewer, a
viewer that does not answer, a full disk) therefore never delays an action, the executor, a signal
or the exit: the first failure stops the logging and stays readable in `error` for the node's
diagnostics, and `close()` returns within its timeout whatever the sink is doing.
"""
from __future__ import annotations

import os
import queue
import shutil
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Callable
from urllib.parse import urlsplit

import numpy as np

from coghp_core.errors import CoGHPError
from coghp_ros.world import chain_points

MODES = ("off", "save", "spawn", "connect")
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"  # where `rerun` (the viewer) listens by default
CLOSE_TIMEOUT = 1.5  # s: policy_node must exit within 3 s of SIGINT/SIGTERM whatever the sink does, loaded CPU included
FLUSH_PERIOD = 1.0  # s: how often a write failure (e.g. a full disk) can surface while the node runs
FLUSH_TIMEOUT = 2.0  # s: a flush slower than this counts as a stalled sink
PROBE_TIMEOUT = 1.0  # s: the TCP check that a viewer listens before streaming to it
MAX_QUEUED = 1000  # records waiting for the writer; more means it stalled (~20 s at 50 Hz)
STALL_TIMEOUT = 5.0  # s: a Rerun call that has not returned by then is stuck (rerun's save hangs on a full disk)
_CLOSE = object()


class RecorderError(CoGHPError):
    """The Rerun recording is misconfigured (an unknown mode, a path whose folder cannot exist)."""


class NoViewer(ConnectionError):
    """rerun_mode connect: nothing listens at the viewer's address."""


class NodeRecorder:
    """`save`: write `path` (an .rrd). `spawn`: start a viewer and stream to it. `connect`: stream to
    a viewer already running at `url` (Rerun's default address). spawn/connect keep no file."""

    def __init__(self, mode: str, path: str, env_name: str, url: str = DEFAULT_URL) -> None:
        if mode not in MODES[1:]:
            raise RecorderError(f"rerun_mode '{mode}' is not one of: {', '.join(MODES[1:])}")
        self.mode, self.path, self.env_name, self.url = mode, Path(path), env_name, url
        if mode == "save":
            _check_folder(self.path)
        self.step = 0
        self.goals = 0
        self._goal: np.ndarray | None = None
        self._error: str | None = None
        self._busy: tuple[str, float] | None = None  # (what, since when) while the writer is inside Rerun
        self._closed = False
        self._imported = threading.Event()  # rerun is imported (slow, but it cannot hang)
        self._finished = threading.Event()  # the writer is done: the recording closed, or it failed
        self._queue: queue.Queue = queue.Queue()  # unbounded so that close() never blocks; log() bounds it
        self._worker = threading.Thread(target=self._run, name="rerun-log", daemon=True)
        self._worker.start()

    @property
    def error(self) -> str | None:
        """The recording's first failure, one line (None while it records); logging stopped then.

        A Rerun call stuck for over STALL_TIMEOUT counts as a failure: nothing else would report it."""
        busy = self._busy
        if self._error is None and busy is not None and time.monotonic() - busy[1] > STALL_TIMEOUT:
            self._fail(f"{busy[0]} has not returned for over {STALL_TIMEOUT:g} s" + self._hint())
        return self._error

    def log(self, observation: np.ndarray, goal: np.ndarray, action: np.ndarray, subgoals: np.ndarray) -> None:
        """Queue one action's record (the arrays are copied: the caller may reuse its buffers). Never blocks."""
        if self._closed or self.error is not None:  # the property: a stuck writer stops the queueing too
            return
        if self._queue.qsize() >= MAX_QUEUED:
            self._fail(f"the recording stalled ({MAX_QUEUED} records unwritten); logging stopped")
            return
        self._queue.put((self._log, (observation.copy(), goal.copy(), action.copy(), subgoals.copy())))

    def reset(self) -> None:
        if not self._closed and self._error is None:
            self._queue.put((self._reset, ()))

    def close(self, timeout: float = CLOSE_TIMEOUT) -> None:
        """Write what is queued and finish the recording, for at most `timeout` seconds. Never raises.
        Streaming modes count Rerun's import (1 s, over 5 s on a loaded CPU) in it; `save` waits for the
        import first (it cannot hang), so that a node stopped right after its start still leaves its file.

        A sink (or an import) that does not finish in time is abandoned (its thread is a daemon) and
        Rerun's own at-exit flush is switched off, since it would wait on the same sink and hold the process."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_CLOSE)
        if self.mode == "save":
            self._imported.wait()
        deadline = time.monotonic() + timeout
        if not (self._imported.wait(timeout) and self._finished.wait(max(deadline - time.monotonic(), 0.0))):
            self._fail(f"the recording did not finish within {timeout:g} s"
                       + (f"; {self.path} may be incomplete" if self.mode == "save" else ""))
        rerun = sys.modules.get("rerun") if self._imported.is_set() else None  # None: nothing registered yet
        if self._error is not None and rerun is not None:
            rerun.unregister_shutdown()

    # --- the writer thread ----------------------------------------------------------------------
    def _fail(self, reason: str) -> None:
        if self._error is None:
            self._error = f"rerun_mode {self.mode}: {reason}"

    def _inside(self, what: str, call: Callable[[], object]):
        """`call()` into Rerun, marked as busy for the stall check."""
        self._busy = (what, time.monotonic())
        try:
            return call()
        finally:
            self._busy = None

    def _run(self) -> None:
        recorder = None
        try:
            from coghp_ros.rerun_log import RunRecorder  # rerun takes 1 s (over 5 s on a loaded CPU) to import
        except ImportError as exc:
            self._fail(f"cannot import Rerun ({exc}): pip install -r requirements.txt, or rerun_mode:=off")
        self._imported.set()
        try:
            # A stream closed during the import has nothing to send; a file is still written.
            if self._error is None and (self.mode == "save" or not self._closed):
                recorder = self._inside("opening the recording", lambda: self._open(RunRecorder))
        except NoViewer as exc:
            self._fail(str(exc))
        except Exception as exc:  # noqa: BLE001 - rerun raises several types; the node needs one line
            self._fail(_one_line(exc, "cannot open the recording"))
        self.recorder = recorder
        last_flush, dirty = time.monotonic(), False
        while True:
            try:
                item = self._queue.get(timeout=FLUSH_PERIOD)
            except queue.Empty:
                item = None
            if item is _CLOSE:
                break
            if item is not None and recorder is not None and self._error is None:
                fn, args = item
                try:
                    self._inside("logging", lambda: fn(*args))
                    dirty = True
                except Exception as exc:  # noqa: BLE001 - keep the node alive; reported on /diagnostics
                    self._fail(_one_line(exc, "logging failed"))
            if dirty and self._error is None and time.monotonic() - last_flush >= FLUSH_PERIOD:
                self._flush(recorder)
                last_flush, dirty = time.monotonic(), False
        if recorder is not None and self._error is None:
            try:
                self._inside("closing the recording", lambda: recorder.close(timeout=FLUSH_TIMEOUT))
            except Exception as exc:  # noqa: BLE001 - reported, never raised into the node's shutdown
                self._fail(self._write_failure(exc))
        self._finished.set()
        if self._error is not None and recorder is not None:
            # Dropping a failed stream waits on its sink, for ever with a viewer that does not answer,
            # and at interpreter exit too: this daemon thread keeps it referenced until the process ends.
            threading.Event().wait()

    def _open(self, RunRecorder: type):  # noqa: N803 - the class, imported on this thread
        if self.mode == "connect":
            _probe(self.url)
        return RunRecorder(self.path if self.mode == "save" else None, env_name=self.env_name,
                           application_id="coghp_policy_node", spawn=self.mode == "spawn",
                           connect=self.url if self.mode == "connect" else None)

    def _flush(self, recorder) -> None:
        try:
            self._inside("flushing the recording", lambda: recorder.rec.flush(timeout_sec=FLUSH_TIMEOUT))
        except Exception as exc:  # noqa: BLE001 - e.g. "File-writer thread shut down prematurely"
            self._fail(self._write_failure(exc))

    def _write_failure(self, exc: Exception) -> str:
        where = f"writing {self.path}" if self.mode == "save" else f"streaming to the viewer at {self.url}"
        return _one_line(exc, f"{where} failed") + self._hint()

    def _hint(self) -> str:
        """What to do, with the free space for a file: Rerun's own error seldom names the cause."""
        if self.mode != "save":
            return "; logging stopped"
        try:
            free = f"{shutil.disk_usage(self.path.parent).free // 1024} KiB free in {self.path.parent}"
        except OSError:
            free = f"{self.path.parent} unreadable"
        return f"; {free}: free space or give another rerun_path; logging stopped"

    # --- the records (writer thread) -------------------------------------------------------------
    def _log(self, observation: np.ndarray, goal: np.ndarray, action: np.ndarray, subgoals: np.ndarray) -> None:
        """One action: a new goal segment if the goal changed, then the position and the chain."""
        if self._goal is None or not np.array_equal(goal, self._goal):
            self._goal = goal.copy()
            self.recorder.start_episode(self.goals, task_id=0, goal=goal)
            self.goals += 1
        self.step += 1  # the first action of a goal is its episode_step 1, as in a sim_node recording
        agent = chain_points(self.env_name, observation)[0]
        self.recorder.log_step(self.step, agent=agent, action=action, state=observation)
        self.recorder.log_subgoals(subgoals, observation)

    def _reset(self) -> None:
        self._goal = None
        self.recorder.log_event("reset: goal cleared", level="INFO")


def _one_line(exc: BaseException, what: str) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{what} ({type(exc).__name__}: {text})"


def _check_folder(path: Path) -> None:
    """The .rrd's folder exists (or can be made) and is writable: a wrong rerun_path fails at configure."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecorderError(f"rerun_path {path}: cannot create its folder ({exc.strerror or exc}): "
                            "give a writable rerun_path, or rerun_mode:=off") from None
    if not os.access(path.parent, os.W_OK):
        raise RecorderError(f"rerun_path {path}: its folder is not writable: "
                            "give a writable rerun_path, or rerun_mode:=off")


def _probe(url: str) -> None:
    """A viewer listens at `url`: a refused connection would otherwise retry in Rerun for ever."""
    parts = urlsplit(url)
    host, port = parts.hostname or "127.0.0.1", parts.port or 9876
    try:
        with socket.create_connection((host, port), timeout=PROBE_TIMEOUT):
            pass
    except OSError as exc:
        raise NoViewer(f"no Rerun viewer at {host}:{port} ({exc.strerror or exc}): start one with "
                              "`rerun`, or use rerun_mode:=save") from None


def make_recorder(mode: str, path: str, env_name: str, url: str = DEFAULT_URL) -> NodeRecorder | None:
    """The recorder for policy_node's `rerun_mode` (None for off); raises RecorderError on bad settings only."""
    if mode not in MODES:
        raise RecorderError(f"rerun_mode '{mode}' is not one of: {', '.join(MODES)}")
    return None if mode == "off" else NodeRecorder(mode, path, env_name, url=url)
