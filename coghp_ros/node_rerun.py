"""Rerun logging for policy_node: the agent's position, the goal and each decoded subgoal chain.

Built on the shared `RunRecorder` (coghp_ros/rerun_log.py), so a policy_node recording has the
same entities, colours and `step` timeline as a sim_node one. Each new goal starts a new
"episode" segment (task 0: not an OGBench evaluation task); each action is one step.

Logging runs on a background thread: the control path only puts the arrays on a queue, so encoding
and writing the recording never delays an action.
"""
from __future__ import annotations

import queue
import tempfile
import threading
from pathlib import Path

import numpy as np

from coghp_core.errors import CoGHPError

MODES = ("off", "save", "spawn", "connect")


class RecorderError(CoGHPError):
    """The Rerun sink cannot be opened."""


class NodeRecorder:
    """`save`: write `path` (an .rrd). `spawn`: start a viewer and stream to it. `connect`: stream to
    a viewer already running at Rerun's default address. spawn/connect keep no file."""

    def __init__(self, mode: str, path: str, env_name: str) -> None:
        from coghp_ros.rerun_log import RunRecorder, chain_points  # rerun takes ~1 s to import: only when used

        self._chain_points = chain_points
        self.env_name = env_name
        self.step = 0
        self.goals = 0
        self._goal: np.ndarray | None = None
        try:
            if mode == "save":
                self.recorder = RunRecorder(path, env_name=env_name, application_id="coghp_policy_node")
            else:
                # RunRecorder always opens a file sink; open it on a throwaway file, then switch the
                # stream to the viewer (what was logged up to here is layout only).
                with tempfile.TemporaryDirectory(prefix="coghp-rerun-") as tmp:
                    self.recorder = RunRecorder(Path(tmp) / "start.rrd", env_name=env_name,
                                                application_id="coghp_policy_node")
                    if mode == "spawn":
                        self.recorder.rec.spawn()
                    else:
                        self.recorder.rec.connect_grpc()
        except Exception as exc:  # noqa: BLE001 - rerun raises several types; the node needs one line
            raise RecorderError(f"rerun_mode {mode}: cannot open the recording ({type(exc).__name__}: {exc})") from None
        self.error: str | None = None  # the first failure of the background writer; it stops logging then
        self._queue: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._drain, name="rerun-log", daemon=True)
        self._worker.start()

    def log(self, observation: np.ndarray, goal: np.ndarray, action: np.ndarray, subgoals: np.ndarray) -> None:
        """Queue one action's record (the arrays are copied: the caller may reuse its buffers)."""
        self._queue.put((self._log, (observation.copy(), goal.copy(), action.copy(), subgoals.copy())))

    def reset(self) -> None:
        self._queue.put((self._reset, ()))

    def close(self) -> None:
        """Write what is queued, then finish the recording."""
        self._queue.put(None)
        self._worker.join()
        self.recorder.close()

    def _drain(self) -> None:
        while (item := self._queue.get()) is not None:
            if self.error is None:
                fn, args = item
                try:
                    fn(*args)
                except Exception as exc:  # noqa: BLE001 - keep the node alive; reported on /diagnostics
                    self.error = f"{type(exc).__name__}: {exc}"

    def _log(self, observation: np.ndarray, goal: np.ndarray, action: np.ndarray, subgoals: np.ndarray) -> None:
        """One action: a new goal segment if the goal changed, then the position and the chain."""
        if self._goal is None or not np.array_equal(goal, self._goal):
            self._goal = goal.copy()
            self.recorder.start_episode(self.goals, task_id=0, goal=goal)
            self.goals += 1
        agent = self._chain_points(self.env_name, observation)[0]
        self.recorder.log_step(self.step, agent=agent, action=action, state=observation)
        self.recorder.log_subgoals(subgoals, observation)
        self.step += 1

    def _reset(self) -> None:
        self._goal = None
        self.recorder.log_event("reset: goal cleared", level="INFO")


def make_recorder(mode: str, path: str, env_name: str) -> NodeRecorder | None:
    if mode not in MODES:
        raise RecorderError(f"rerun_mode '{mode}' is not one of: {', '.join(MODES)}")
    return None if mode == "off" else NodeRecorder(mode, path, env_name)
