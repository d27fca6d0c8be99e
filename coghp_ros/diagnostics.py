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
    stale_after: float | None  # timer mode with a timeout: age beyond which it stops acting
    rejected_since_report: int
    latest_input_invalid: bool  # the newest observation or goal was refused
    last_rejection: str | None  # one line naming the problem and the expected length
    latest_action_invalid: bool = False  # the newest action the policy produced was refused
    last_action_failure: str | None = None
    actions_published: int = 0


@dataclass(frozen=True)
class Report:
    level: Level
    message: str
    values: list[tuple[str, str]]


def assess(s: Snapshot) -> tuple[Level, str]:
    """The single most important condition, errors first, then why no action is being produced.

    ERROR covers the whole report period, not just the last message: rejections interleaved with
    good input would otherwise be invisible at 1 Hz. A refused action keeps it ERROR until the policy
    produces a good one, and a node that has not published an action yet is never OK.
    """
    if s.rejected_since_report:
        return Level.ERROR, f"{s.last_rejection} ({s.rejected_since_report} message(s) rejected since last report)"
    if s.latest_action_invalid:
        return Level.ERROR, f"{s.last_action_failure} (newest action rejected; none published since)"
    if s.latest_input_invalid:
        return Level.ERROR, f"{s.last_rejection} (newest input rejected; waiting for a valid one)"
    if not s.active:
        return Level.WARN, "inactive (lifecycle): not acting"
    if not s.enabled:
        return Level.WARN, "disabled via set_enabled: not publishing actions"
    if not s.has_goal:
        return Level.WARN, WAITING_FOR_GOAL
    if s.observation_age is None:
        return Level.WARN, WAITING_FOR_OBSERVATION
    if s.stale_after is not None and s.observation_age > s.stale_after:
        return Level.WARN, f"observation stale: {s.observation_age:.2f} s old, timeout {s.stale_after:g} s"
    if not s.actions_published:
        return Level.WARN, NO_ACTION_YET
    return Level.OK, "acting"
