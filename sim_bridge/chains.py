"""Matching the policy's subgoal chains to the states they were decoded from; plain Python, no ROS.

A policy publishes each chain right after the action it computed with it, both stamped with the
same clock. A chain therefore belongs to the newest action published at or before its stamp; it
waits while a later action may still be on its way (the order two topics deliver in is not fixed).
"""
from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np


class Match(NamedTuple):
    chain: np.ndarray  # (H, obs_dim), far to near
    state: np.ndarray  # the observation the answering action was computed from
    step: int  # the run's step count when that observation was current


class ChainMatcher:
    def __init__(self, history: int = 256) -> None:
        self._acted: deque[tuple[int, np.ndarray, int]] = deque(maxlen=history)  # (stamp, state, step)
        self._chains: deque[tuple[int, np.ndarray]] = deque()  # (stamp, chain) not yet matched

    def action(self, stamp: int, state: np.ndarray, step: int) -> list[Match]:
        """An action stamped `stamp` answered `state`; returns the chains this settles."""
        self._acted.append((stamp, state, step))
        return self._match(final=False)

    def chain(self, stamp: int, chain: np.ndarray) -> list[Match]:
        self._chains.append((stamp, chain))
        return self._match(final=False)

    def end_episode(self) -> list[Match]:
        """No more actions of this episode will come: settle every waiting chain, forget the actions.
        Chains older than the episode's first action belong to the previous one and are dropped."""
        out = self._match(final=True)
        self._acted.clear()
        return out

    def _match(self, final: bool) -> list[Match]:
        out = []
        while self._chains:
            stamp, chain = self._chains[0]
            if not final and not (self._acted and self._acted[-1][0] > stamp):
                break
            earlier = [a for a in self._acted if a[0] <= stamp]
            if earlier:
                _, state, step = earlier[-1]
                out.append(Match(chain, state, step))
            self._chains.popleft()
        return out
