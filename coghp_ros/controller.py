"""The policy controller without ROS: inputs in, checked actions out, health on demand.

`PolicyNode` owns one of these and forwards each callback to one method, so every behaviour the
issue asks of the node (rejection, waiting for a goal, enable/disable, staleness, reset) is driven
and tested here directly.
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped

from coghp_core.errors import CoGHPError
from coghp_ros.diagnostics import InferenceStats, Report, Snapshot, assess
from coghp_ros.messages import InvalidMessage, goal_from_pose, vector_from_data

if TYPE_CHECKING:
    from coghp_core.runtime import Policy, PolicyMeta, PolicyOutput


class ConfigurationError(CoGHPError):
    """A parameter or policy the controller cannot start with."""


class RejectedAction(InvalidMessage):
    """The policy failed or produced an action that must not reach an actuator; nothing is published."""


def check_xy_indices(meta: PolicyMeta) -> None:
    """goal_pose writes x, y at `xy_indices` of the goal: two distinct non-negative integer indices into
    it, or None (a negative index would silently address the wrong end of the goal)."""
    xy = meta.xy_indices
    if xy is None:
        return
    ok = (len(xy) == 2 and all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < meta.goal_dim for i in xy)
          and xy[0] != xy[1])
    if not ok:
        raise ConfigurationError(f"policy xy_indices {list(xy)} are not two distinct integers in "
                                 f"0..{meta.goal_dim - 1} "
                                 "(the goal's x and y); re-export the policy with: coghp export RUN --out DIR")


class Controller:
    """Holds the policy, the goal, the latest observation and the enabled flag.

    `event_mode`: `observe` acts on every valid observation. Otherwise (timer mode) `observe` only
    stores it and `act_on_latest` acts, refusing observations older than `observation_timeout`
    seconds (0 disables the check). Times are seconds on whatever clock the caller uses.
    """

    def __init__(self, policy: Policy, *, event_mode: bool, temperature: float = 0.0,
                 observation_timeout: float = 0.0) -> None:
        check_xy_indices(policy.meta)
        self.policy = policy
        self.meta = policy.meta
        self.event_mode = event_mode
        self.temperature = temperature
        self.observation_timeout = observation_timeout
        self.enabled = True
        self.goal: np.ndarray | None = None
        self.observation: np.ndarray | None = None
        self.observation_time: float | None = None
        self.last_output: PolicyOutput | None = None
        self.stats = InferenceStats()
        self.observations = 0
        self.actions = 0
        self.rejected_total = 0
        self._rng = np.random.default_rng()
        self._low = np.asarray(self.meta.action_low, dtype=np.float32)
        self._high = np.asarray(self.meta.action_high, dtype=np.float32)
        self._rejected_since_report = 0
        self._last_rejection: str | None = None
        self._invalid: dict[str, bool] = {"observation": False, "goal": False}
        self._action_failure: str | None = None  # why the newest action was refused; None once one passes

    # --- inputs -----------------------------------------------------------------------------
    def observe(self, data: Sequence[float], now: float, decode: bool = True) -> PolicyOutput | None:
        """Store a checked observation; in event mode return the action for it (or None).

        `decode`: also decode the subgoal chain (skip it when nobody looks at it). Raises
        InvalidMessage for a refused observation and RejectedAction for a refused action."""
        obs = self._checked("observation", lambda: vector_from_data(data, self.meta.obs_dim, "observation"))
        self.observation, self.observation_time = obs, now
        self.observations += 1
        return self._act(obs, decode) if self.event_mode else None

    def set_goal(self, data: Sequence[float]) -> None:
        """A full goal state. A refused goal leaves the previous one in force."""
        self.goal = self._checked("goal", lambda: vector_from_data(data, self.meta.goal_dim, "goal"))

    def set_goal_pose(self, msg: PoseStamped, frame_id: str) -> None:
        """A target position written into the policy's goal template (navigation policies)."""
        self.goal = self._checked("goal", lambda: goal_from_pose(msg, self.policy, frame_id, self.meta.goal_dim))

    def act_on_latest(self, now: float, decode: bool = True) -> PolicyOutput | None:
        """Timer mode: the action for the newest observation, unless there is none or it is stale."""
        if self.observation is None or self._stale(now):
            return None
        return self._act(self.observation, decode)

    def stop_action(self) -> np.ndarray:
        """The safe stop: the zero action (moved into the bounds where zero lies outside them)."""
        return np.clip(np.zeros_like(self._low), self._low, self._high)

    def record_failure(self, reason: str) -> None:
        """A callback failed outside the controller: count it as a refused message for the report."""
        self._reject(reason)

    # --- services ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the goal, the observation and the last output; counters and timings stay."""
        self.goal = self.observation = self.observation_time = self.last_output = None
        self._invalid = dict.fromkeys(self._invalid, False)

    # --- health -----------------------------------------------------------------------------
    def report(self, now: float, active: bool = True) -> Report:
        """Status for the period since the previous report (which this call closes)."""
        snap = Snapshot(
            active=active, enabled=self.enabled, has_goal=self.goal is not None,
            observation_age=None if self.observation_time is None else now - self.observation_time,
            stale_after=self._stale_after(),
            rejected_since_report=self._rejected_since_report,
            latest_input_invalid=any(self._invalid.values()),
            last_rejection=self._last_rejection,
            latest_action_invalid=self._action_failure is not None,
            last_action_failure=self._action_failure,
            actions_published=self.actions,
        )
        self._rejected_since_report = 0
        level, message = assess(snap)
        m = self.meta
        values = [
            ("env", m.env_name),
            ("expected observation length", str(m.obs_dim)),
            ("expected goal length", str(m.goal_dim)),
            ("action length", str(m.action_dim)),
            ("subgoals", str(m.num_subgoals)),
            ("control mode", "event" if self.event_mode else "timer"),
            ("enabled", str(self.enabled).lower()),
            ("goal set", str(self.goal is not None).lower()),
            ("observations received", str(self.observations)),
            ("actions published", str(self.actions)),
            ("messages rejected", str(self.rejected_total)),
            ("messages rejected since last report", str(snap.rejected_since_report)),
            ("last rejection", self._last_rejection or ""),
        ]
        values += [(f"inference {k} ms", f"{v:.3f}") for k, v in self.stats.summary_ms().items()]
        return Report(level=level, message=message, values=values)

    # --- internals --------------------------------------------------------------------------
    def _checked(self, kind: str, parse: Callable[[], np.ndarray]) -> np.ndarray:
        try:
            value = parse()
        except InvalidMessage as exc:
            self._reject(str(exc))
            self._invalid[kind] = True
            raise
        self._invalid[kind] = False
        return value

    def _reject(self, reason: str) -> None:
        self.rejected_total += 1
        self._rejected_since_report += 1
        self._last_rejection = reason

    def _stale_after(self) -> float | None:
        return None if self.event_mode or self.observation_timeout <= 0 else self.observation_timeout

    def _stale(self, now: float) -> bool:
        limit = self._stale_after()
        return limit is not None and self.observation_time is not None and now - self.observation_time > limit

    def _act(self, obs: np.ndarray, decode: bool) -> PolicyOutput | None:
        if not self.enabled or self.goal is None:
            return None
        start = time.perf_counter()
        try:
            out = self.policy.act(obs, self.goal, temperature=self.temperature, rng=self._rng,
                                  decode_subgoals=decode)
        except Exception as exc:  # noqa: BLE001 - a broken policy must cost one action, not the controller
            self._refuse_action(f"policy failed ({type(exc).__name__}: {exc}); expected an action of "
                                f"{self._low.size} values; not published")
        self.stats.record(time.perf_counter() - start)
        action = np.asarray(out.action)
        # Policy.act clips already; this is the last line before an actuator, so check anyway.
        if (action.shape != self._low.shape or not np.isfinite(action).all()
                or (action < self._low).any() or (action > self._high).any()):
            self._refuse_action(f"policy produced an invalid action {action.tolist()} "
                                f"(expected {self._low.size} finite values within bounds); not published")
        self._action_failure = None
        self.actions += 1
        self.last_output = out
        return out

    def _refuse_action(self, reason: str) -> None:
        self._reject(reason)
        self._action_failure = reason
        raise RejectedAction(reason)
