"""The controller's health as a diagnostic: one level, one message, and key/value details.

Plain Python; the node turns a `Report` into a diagnostic_msgs/DiagnosticStatus once a second.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import IntEnum

import numpy as np


class Level(IntEnum):
    """Same numbers as diagnostic_msgs/DiagnosticStatus OK, WARN, ERROR."""

    OK = 0
    WARN = 1
    ERROR = 2


WAITING_FOR_GOAL = "waiting for goal"
WAITING_FOR_OBSERVATION = "waiting for observation"
NO_ACTION_YET = "no action published yet"


class InferenceStats:
    """Policy inference times over the last `window` calls, summarised as p50 / p99 / max."""

    def __init__(self, window: int = 1000) -> None:
        self._seconds: deque[float] = deque(maxlen=window)

    def record(self, seconds: float) -> None:
        self._seconds.append(seconds)

    def clear(self) -> None:
        self._seconds.clear()

    def summary_ms(self) -> dict[str, float]:
        """{'p50', 'p99', 'max'} in milliseconds; empty before the first inference."""
        if not self._seconds:
            return {}
        ms = np.asarray(self._seconds) * 1e3
        p50, p99 = np.percentile(ms, [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(ms.max())}


@dataclass(frozen=True)
class Snapshot:
    """What the status depends on, taken at report time."""

    active: bool
    enabled: bool
    has_goal: bool
    observation_age: float | None  # seconds since the last valid observation; None before any
    stale_after: float | None  # command_timeout: age beyond which it stops acting; None = never
    rejected_since_report: int
    last_rejection: str | None  # one line naming the problem and the expected length
    invalid_observation: str | None = None  # why the newest observation was refused (it stops); None if valid
    invalid_goal: str | None = None  # why the newest goal was refused (the previous one stays); None if valid
    last_action_failure: str | None = None  # why the newest action was refused; None once one passes
    stopped: tuple[Level, str] | None = None  # why it stopped acting; None while acting
    subgoal_failure: str | None = None  # why the newest decoded subgoal chain was refused (not published)
    incompatible: str | None = None  # a publisher whose QoS cannot match (its messages never arrive)
    busy_fraction: float = 0.0  # share of the report period spent answering observations
    period: float = 0.0  # seconds (steady) the report covers
    actions_published: int = 0


@dataclass(frozen=True)
class Report:
    level: Level
    message: str
    values: list[tuple[str, str]]


# Answering observations this share of the time or more: it cannot keep up, and the small observation
# queue (interfaces.OBSERVATION_DEPTH) drops the surplus unseen.
OVERLOAD_BUSY_FRACTION = 0.9
# A busy share over a shorter period (reports asked for back to back) says nothing about load.
OVERLOAD_MIN_PERIOD = 0.5  # seconds


def assess(s: Snapshot) -> tuple[Level, str]:
    """The single most important condition, errors first, then why no action is being produced.

    ERROR covers the whole report period, not just the last message: rejections interleaved with
    good input would otherwise be invisible at 1 Hz. A refused action or observation keeps it ERROR
    until a good one (the node is stopped meanwhile); a refused goal leaves the previous goal in
    force, which the message says. A node that has not published an action yet is never OK.
    """
    if s.rejected_since_report:
        now = ("stopped" if s.invalid_observation or s.last_action_failure or s.stopped
               else "acting on the previous goal" if s.invalid_goal and s.has_goal else "")
        return Level.ERROR, (f"{s.last_rejection} ({s.rejected_since_report} message(s) rejected since last report"
                             + (f"; {now})" if now else ")"))
    if s.last_action_failure:
        return Level.ERROR, f"{s.last_action_failure} (newest action rejected; stopped, none published since)"
    if s.invalid_observation:
        return Level.ERROR, f"{s.invalid_observation} (newest observation rejected; stopped until a valid one)"
    if s.stopped is not None and s.stopped[0] == Level.ERROR:
        return Level.ERROR, f"stopped: {s.stopped[1]}"
    if s.invalid_goal and not s.has_goal:
        return Level.ERROR, f"{s.invalid_goal} (newest goal rejected; waiting for a valid one)"
    if not s.active:
        return Level.WARN, "inactive (lifecycle): not acting"
    if not s.enabled:
        return Level.WARN, "disabled via set_enabled: not publishing actions"
    if s.incompatible:
        return Level.WARN, s.incompatible
    if not s.has_goal:
        return Level.WARN, WAITING_FOR_GOAL
    if s.observation_age is None:
        return Level.WARN, WAITING_FOR_OBSERVATION
    if s.stale_after is not None and s.observation_age > s.stale_after:
        return Level.WARN, f"observation stale: {s.observation_age:.2f} s old, timeout {s.stale_after:g} s"
    if s.busy_fraction >= OVERLOAD_BUSY_FRACTION and s.period >= OVERLOAD_MIN_PERIOD:
        return Level.WARN, (f"overloaded: answering observations {s.busy_fraction:.0%} of the time; the surplus "
                            "is dropped unanswered (publish observations slower)")
    if s.subgoal_failure:
        return Level.WARN, f"{s.subgoal_failure} (acting)"
    if s.invalid_goal:
        return Level.WARN, f"{s.invalid_goal} (newest goal rejected; acting on the previous goal)"
    if not s.actions_published:
        return Level.WARN, NO_ACTION_YET
    return Level.OK, "acting"
