"""The policy controller without ROS: inputs in, checked actions out, health on demand.

`PolicyNode` owns one of these and forwards each callback to one method, so every behaviour the
issue asks of the node (rejection, waiting for a goal, enable/disable, staleness, reset) is driven
and tested here directly.
"""
from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped

from coghp_core.errors import CoGHPError
from coghp_ros.diagnostics import InferenceStats, Level, Report, Snapshot, assess
from coghp_ros.messages import MAX_ABS_VALUE, InvalidMessage, goal_from_pose, vector_from_data
from coghp_ros.reach import Feedback, Outcome, ReachTracker, Result, success_rule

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


def action_limits(meta: PolicyMeta, low: Sequence[float] | None,
                  high: Sequence[float] | None) -> tuple[np.ndarray, np.ndarray]:
    """The published action's limits: the export's bounds, tightened per channel by `low` / `high`
    (None or empty: the export's). Wider limits are refused: the bounds are what the policy was
    trained and checked within, so a parameter may only narrow them."""
    bounds = np.asarray(meta.action_low, np.float32), np.asarray(meta.action_high, np.float32)
    span = f"{bounds[0].tolist()}..{bounds[1].tolist()}"
    limits = []
    for name, given, bound, inward in (("action_low", low, bounds[0], 1.0), ("action_high", high, bounds[1], -1.0)):
        if not given:
            limits.append(bound)
            continue
        value = np.asarray(given, np.float32)
        if value.shape != bound.shape:
            raise ConfigurationError(f"{name} has {value.size} values, expected {bound.size} (one per action "
                                     f"channel) or none for the policy's bounds {span}")
        if not (inward * (value - bound) >= 0).all():  # also refuses NaN
            raise ConfigurationError(f"{name} {list(given)} is wider than the policy's action bounds {span}: "
                                     f"limits may only tighten them; give values within the bounds or leave "
                                     f"{name} empty")
        limits.append(value)
    if (limits[0] > limits[1]).any():
        raise ConfigurationError(f"action_low {limits[0].tolist()} is above action_high {limits[1].tolist()} "
                                 "in some channel: give action_low <= action_high")
    return limits[0], limits[1]


class Controller:
    """Holds the policy, the goal, the latest observation, the enabled flag and the stop state.

    `event_mode`: `observe` acts on every valid observation. Otherwise (timer mode) `observe` only
    stores it and `tick` acts on the newest. In both modes `tick` (called at the node's rate) stops
    the robot once the newest observation is older than `command_timeout` seconds (0: never).
    Times are seconds on whatever clock the caller uses.

    The fail-safe: every reason to stop acting goes through `halt`, which makes the stop action
    due once if an action went out since the last stop; the node publishes what `take_stop` returns
    after each callback. With `repeat_stop`, `tick` makes it due again at every call while stopped.

    Every action that passes the checks goes out multiplied by `action_scale` and clipped into
    `action_limits(meta, action_low, action_high)`; the stop action lies within those limits too.

    reach_goal (`start_reach`): a goal with an end, judged by the env's success rule on every observation
    it would act on. Reached or timed out, the goal is dropped and the robot stopped through `halt`;
    `cancel_reach` does the same; any other `halt` (a fault, a stop asked for) ends it as failed, and a
    goal from the goal topics ends it as preempted. Its feedback and results wait in `take_reach_events`.
    """

    def __init__(self, policy: Policy, *, event_mode: bool, temperature: float = 0.0,
                 command_timeout: float = 0.0, send_stop: bool = True, repeat_stop: bool = False,
                 action_scale: float = 1.0, action_low: Sequence[float] | None = None,
                 action_high: Sequence[float] | None = None) -> None:
        check_xy_indices(policy.meta)
        self.limit_low, self.limit_high = action_limits(policy.meta, action_low, action_high)
        self.policy = policy
        self.meta = policy.meta
        self.event_mode = event_mode
        self.temperature = temperature
        self.command_timeout = command_timeout
        self.send_stop = send_stop
        self.repeat_stop = repeat_stop
        self.action_scale = action_scale
        self.enabled = True
        self.goal: np.ndarray | None = None
        self.observation: np.ndarray | None = None
        self.observation_time: float | None = None
        self.last_output: PolicyOutput | None = None
        self.stats = InferenceStats()
        self.observations = 0
        self.actions = 0
        self.stops = 0
        self.rejected_total = 0
        self._rng = np.random.default_rng()
        self._low = np.asarray(self.meta.action_low, dtype=np.float32)
        self._high = np.asarray(self.meta.action_high, dtype=np.float32)
        self._rejected_since_report = 0
        self._last_rejection: str | None = None
        self._invalid: dict[str, str | None] = {"observation": None, "goal": None}  # why the newest was refused
        self._goal_stamp: int | None = None  # ns, of the goal_pose in force; None: unstamped or none
        self._incompatible: dict[str, str] = {}  # kind -> a publisher whose QoS cannot match, until one arrives
        self._action_failure: str | None = None  # why the newest action was refused; None once one passes
        self._subgoal_failure: str | None = None  # why the newest decoded chain was refused
        self.subgoals_refused = 0
        self._moving = False  # an action went out since the last stop action
        self._stop_due = False
        self.stopped = False  # a stop action went out and no action since (what repeat_stop repeats)
        self._halt: tuple[Level, str] | None = None  # why it is not acting; None while acting
        self._busy = 0.0  # seconds spent in observe since the last report
        self._period_start = time.perf_counter()
        rule = success_rule(self.meta.env_name, self.meta.xy_indices)
        self.reach = ReachTracker(rule) if rule is not None else None
        self._reach_events: list[Feedback | Result] = []

    # --- inputs -----------------------------------------------------------------------------
    def observe(self, data: Sequence[float], now: float, decode: bool = True) -> PolicyOutput | None:
        """Store a checked observation; in event mode return the action for it (or None).

        `decode`: also decode the subgoal chain (skip it when nobody looks at it). Raises
        InvalidMessage for a refused observation and RejectedAction for a refused action; both stop."""
        start = time.perf_counter()
        try:
            obs = self._checked("observation", lambda: vector_from_data(data, self.meta.obs_dim, "observation"))
            self.observation, self.observation_time = obs, now
            self.observations += 1
            return self._act(obs, decode, now) if self.event_mode else None
        finally:
            self._busy += time.perf_counter() - start

    def set_goal(self, data: Sequence[float]) -> None:
        """A full goal state (it carries no stamp). A refused goal leaves the previous one in force."""
        self.goal = self._checked("goal", lambda: vector_from_data(data, self.meta.goal_dim, "goal"))
        self._goal_stamp = None
        self._end_reach(Outcome.FAILED, "preempted by a goal on coghp/goal")

    def set_goal_pose(self, msg: PoseStamped, frame_id: str) -> None:
        """A target position completed into a full goal from the policy's goal template. A stamped pose
        older than the stamped pose in force is refused (two latched publishers, a late delivery); an
        unstamped one (stamp 0, `ros2 topic pub`'s default) always counts as the newest."""
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

        def parse() -> np.ndarray:
            if stamp and self._goal_stamp is not None and stamp < self._goal_stamp:
                raise InvalidMessage(f"goal_pose stamped {stamp * 1e-9:.3f} s is older than the goal in force "
                                     f"(stamped {self._goal_stamp * 1e-9:.3f} s): ignored; stamp goals with the "
                                     "time they were given")
            return goal_from_pose(msg, self.policy, frame_id, self.meta.goal_dim)

        self.goal = self._checked("goal", parse)
        self._goal_stamp = stamp or self._goal_stamp
        self._end_reach(Outcome.FAILED, "preempted by a goal on coghp/goal_pose")

    # --- reach_goal -------------------------------------------------------------------------
    @property
    def reach_active(self) -> bool:
        return self.reach is not None and self.reach.active

    def start_reach(self, goal_id: bytes, msg: PoseStamped, frame_id: str, now: float, timeout: float) -> None:
        """Act on `msg`'s pose (completed as goal_pose completes it) until it is reached, `timeout` seconds
        (0: never) have passed, or it is canceled or stopped. A running request ends as preempted. Raises
        InvalidMessage (nothing changes) for a pose it refuses, an env without a success rule, or while
        disabled."""
        if self.reach is None:
            raise InvalidMessage(f"reach_goal needs a maze or cube policy (a success rule); {self.meta.env_name} "
                                 "has none: publish its goal on coghp/goal instead")
        if not self.enabled:
            raise InvalidMessage("actions are disabled (~/set_enabled false): enable them, then send the goal")
        self.goal = self._checked("goal", lambda: goal_from_pose(msg, self.policy, frame_id, self.meta.goal_dim))
        self._goal_stamp = None
        self._emit(self.reach.start(goal_id, self.goal, now, timeout))

    def cancel_reach(self, goal_id: bytes) -> bool:
        """Cancel the running request `goal_id`: the robot stops and the goal is dropped. False if it is not
        the one running (already ended)."""
        if not self.reach_active or self.reach.goal_id != goal_id:
            return False
        self._close_reach(self.reach.end(Outcome.CANCELED, "canceled"))
        return True

    def take_reach_events(self) -> list[Feedback | Result]:
        """reach_goal feedback and results since the last call, in order."""
        events, self._reach_events = self._reach_events, []
        return events

    def _emit(self, event: Feedback | Result | None) -> None:
        if event is not None:
            self._reach_events.append(event)

    def _end_reach(self, outcome: Outcome, message: str) -> None:
        if self.reach is not None:
            self._emit(self.reach.end(outcome, message))

    def _close_reach(self, result: Result) -> None:
        """A request ended by its own rule or a cancel: forget its goal and stop, as NavigateToPose does."""
        self._emit(result)
        self.goal = self._goal_stamp = None
        self.halt(f"reach_goal {result.outcome.name.lower()}: {result.message}")

    def note_incompatible(self, kind: str, note: str) -> None:
        """A publisher of an input ("observation" or "goal") that its QoS keeps from matching: reported
        until a valid message of that kind arrives."""
        self._incompatible[kind] = note

    def tick(self, now: float, decode: bool = True) -> PolicyOutput | None:
        """The periodic step of both modes: stop on stale input; in timer mode the action for the newest
        valid observation; with `repeat_stop`, the stop action again while stopped."""
        out = None
        ended = self.reach.check_time(now) if self.reach is not None else None
        if ended is not None:
            self._close_reach(ended)
        if self._stale(now):
            self.halt(f"observation stale: {now - self.observation_time:.2f} s old, "
                      f"command_timeout {self.command_timeout:g} s", Level.WARN)
        elif not self.event_mode and self.observation is not None and self._invalid["observation"] is None:
            out = self._act(self.observation, decode, now)
        if out is None and self.stopped and self.repeat_stop and self.send_stop:
            self._stop_due = True
        return out

    def stop_action(self) -> np.ndarray:
        """The safe stop: the zero action (moved into the limits where zero lies outside them)."""
        return np.clip(np.zeros_like(self._low), self.limit_low, self.limit_high)

    def halt(self, reason: str, level: Level = Level.WARN) -> None:
        """The one stop path: stop acting because of `reason`. If an action went out since the last stop,
        the stop action becomes due and `reason` is kept (until the next action) for the report; an
        ERROR `level` keeps the report ERROR until then. A running reach_goal request fails with `reason`."""
        self._end_reach(Outcome.FAILED, reason)
        if self._moving:
            self._halt = (level, reason)
            self._stop_due = self.send_stop
            self._moving = False

    @property
    def stop_reason(self) -> str | None:
        """Why it is not acting (the first reason since the last action); None while acting."""
        return None if self._halt is None else self._halt[1]

    def take_stop(self) -> np.ndarray | None:
        """The stop action to publish now, once per `halt` (and per repeating `tick`); else None."""
        if not self._stop_due:
            return None
        self._stop_due, self.stopped = False, True
        self.stops += 1
        return self.stop_action()

    def record_failure(self, reason: str, stop: bool = True) -> None:
        """A callback failed outside the controller: count it as a refused message for the report and,
        where it was on the control path (`stop`), stop."""
        self._reject(reason)
        if stop:
            self.halt(reason, Level.ERROR)

    # --- services ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the goal, the observation and the last output; counters and timings stay."""
        self._end_reach(Outcome.FAILED, "goal forgotten (reset)")
        self.goal = self.observation = self.observation_time = self.last_output = self._goal_stamp = None
        self._invalid = dict.fromkeys(self._invalid)

    # --- health -----------------------------------------------------------------------------
    def report(self, now: float, active: bool = True) -> Report:
        """Status for the period since the previous report (which this call closes)."""
        clock = time.perf_counter()
        snap = Snapshot(
            active=active, enabled=self.enabled, has_goal=self.goal is not None,
            observation_age=None if self.observation_time is None else now - self.observation_time,
            stale_after=self.command_timeout if self.command_timeout > 0 else None,
            rejected_since_report=self._rejected_since_report,
            last_rejection=self._last_rejection,
            invalid_observation=self._invalid["observation"], invalid_goal=self._invalid["goal"],
            last_action_failure=self._action_failure, subgoal_failure=self._subgoal_failure,
            stopped=self._halt,
            incompatible=next(iter(self._incompatible.values()), None),
            busy_fraction=self._busy / max(clock - self._period_start, 1e-9), period=clock - self._period_start,
            actions_published=self.actions,
        )
        self._rejected_since_report, self._busy, self._period_start = 0, 0.0, clock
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
            ("stop actions published", str(self.stops)),
            ("subgoal chains refused", str(self.subgoals_refused)),
            ("stopped because", "" if self._halt is None else self._halt[1]),
            ("messages rejected", str(self.rejected_total)),
            ("messages rejected since last report", str(snap.rejected_since_report)),
            ("last rejection", self._last_rejection or ""),
            ("incompatible publisher", "; ".join(self._incompatible.values())),
            ("busy answering observations", f"{snap.busy_fraction:.0%}"),
        ]
        values += [(f"inference {k} ms", f"{v:.3f}") for k, v in self.stats.summary_ms().items()]
        return Report(level=level, message=message, values=values)

    # --- internals --------------------------------------------------------------------------
    def _checked(self, kind: str, parse: Callable[[], np.ndarray]) -> np.ndarray:
        try:
            value = parse()
        except InvalidMessage as exc:
            self._reject(str(exc))
            self._invalid[kind] = str(exc)
            if kind == "observation":  # a broken sensor stream: stop rather than act on an older reading
                self.halt(str(exc))  # reported as ERROR while it is the newest
            raise
        self._invalid[kind] = None
        self._incompatible.pop(kind, None)
        return value

    def _reject(self, reason: str) -> None:
        self.rejected_total += 1
        self._rejected_since_report += 1
        self._last_rejection = reason

    def _stale(self, now: float) -> bool:
        return (self.command_timeout > 0 and self.observation_time is not None
                and now - self.observation_time > self.command_timeout)

    def _act(self, obs: np.ndarray, decode: bool, now: float) -> PolicyOutput | None:
        if not self.enabled or self.goal is None:
            return None
        judged = self.reach.observe(obs, now) if self.reach is not None else None
        if isinstance(judged, Result):  # reached or out of time: no action for this state
            self._close_reach(judged)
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
        out = replace(out, action=np.clip(action * np.float32(self.action_scale), self.limit_low, self.limit_high))
        self._action_failure = None
        if out.subgoals is not None:  # what people see (topic, markers, recording) must not be garbage either
            bad = ~np.isfinite(out.subgoals) | (np.abs(out.subgoals) > MAX_ABS_VALUE)
            self._subgoal_failure = None if not bad.any() else (
                f"policy decoded a subgoal value {out.subgoals[bad][0]:.3g} (expected finite values within "
                f"|x| <= {MAX_ABS_VALUE:.0e}); subgoals and markers not published")
            if self._subgoal_failure:
                out = replace(out, subgoals=None)
                self.subgoals_refused += 1
        self._moving, self.stopped, self._halt, self._stop_due = True, False, None, False
        self.actions += 1
        self.last_output = out
        if judged is not None:
            self._emit(replace(judged, subgoals=out.subgoals))
        return out

    def _refuse_action(self, reason: str) -> None:
        self._reject(reason)
        self._action_failure = reason
        self.halt(reason)  # reported as ERROR until an action passes
        raise RejectedAction(reason)
