"""The one torch thread policy of every command that runs the model (`coghp train`, `eval`, `plot`,
`quickstart`, the Python `evaluate()` and `Policy`): `--threads N` fixes torch at N threads;
`--threads 0`, the default everywhere but `Policy` (whose default 1 keeps a controller's latency
predictable), lets a `ThreadGovernor` follow the machine's load by timing the work it repeats (an
update in training, a batched policy call in evaluation and plots, `Policy.act`). `governor_for`
applies the policy; `THREADS_HELP` is the option's one help text.

Torch's intra-op threads meet at a barrier after every operator. On a free machine two threads
beat one; when another process holds a core, the thread that waits for it stalls every operator of
the update, and two threads run several times slower than one. Which count is faster therefore
depends on what else runs, and that changes during a long training (a second run starts, a test
suite runs). The governor measures instead of guessing: it times every update, tries each
candidate count for a short window, keeps the fastest, and tries again every `probe_every` updates
or as soon as the current count runs `slowdown` times slower than it did when chosen. A probe
measures the current count first and drops a candidate after a few updates once it is clearly
slower, so probing costs a few percent of the updates even when one count is several times slower.
It compares means, not medians: under contention all cores run most calls as fast as one thread
and a few many times slower (a stall at the barrier), so the median hides exactly the cost. It
starts on one thread, the count that never collapses: the first probe then spends a full window
on the cheap count and only a few calls on all cores when they are contended (measured in
benchmarks/results/train_throughput.md, "Evaluation threads on a busy machine").

Changing the thread count changes the floating-point summation order of some kernels (updates
differ at the 1e-6 level), so a run under the governor is not bit-for-bit repeatable; a fixed
`--threads N` is.
"""
from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import TypeVar

import torch

from coghp_core.errors import ConfigError

THREADS_HELP = ("torch CPU threads: N fixes the count; 0 (the default) measures and follows the machine's load, "
                "switching between all cores and one as other work comes and goes (not bit-for-bit repeatable: "
                "give N for that)")
F = TypeVar("F", bound=Callable)


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def candidate_counts(max_threads: int) -> list[int]:
    """All cores, half of them and one: the counts worth comparing on a shared machine."""
    return sorted({max_threads, max(1, max_threads // 2), 1}, reverse=True)


class ThreadGovernor:
    """Chooses torch's thread count from measured update times; call `observe` after every update."""

    def __init__(self, max_threads: int, window: int = 20, warmup: int = 2, probe_every: int = 1000,
                 slowdown: float = 1.5, early_drop: int = 3, set_threads=torch.set_num_threads):
        self.candidates = candidate_counts(max_threads)
        self.window, self.warmup, self.probe_every, self.slowdown = window, warmup, probe_every, slowdown
        self.early_drop = early_drop
        self._set_threads = set_threads
        self.chosen_seconds = float("inf")  # mean update time of the chosen count when it was chosen
        self._threads = self.candidates[-1]  # one thread: see the module docstring
        self._start_probe()

    @property
    def threads(self) -> int:
        return self._threads

    def _use(self, threads: int) -> None:
        self._threads = threads
        self._set_threads(threads)
        self._times: list[float] = []

    def _start_probe(self) -> None:
        # The current count first: the others are then compared with it and dropped early.
        self._probing = [self._threads] + [c for c in self.candidates if c != self._threads]
        self._results: dict[int, float] | None = {}
        self._use(self._probing.pop(0))

    def observe(self, seconds: float) -> None:
        """One update took `seconds` at the current thread count."""
        self._times.append(seconds)
        measured = len(self._times) - self.warmup
        if self._results and measured == self.early_drop:
            mean = statistics.fmean(self._times[self.warmup:])
            if mean > self.slowdown * min(self._results.values()):
                self._next_candidate(mean)
            return
        if measured < self.window:
            return
        mean = statistics.fmean(self._times[self.warmup:])
        if self._results is not None:
            self._next_candidate(mean)
            return
        self._since_probe += measured
        if mean > self.slowdown * self.chosen_seconds:
            self._start_probe()
            self._next_candidate(mean)  # this window already measured the current count
        elif self._since_probe >= self.probe_every:
            self._start_probe()
        else:
            self._times = self._times[:self.warmup]  # the next window, without a new warm-up

    def _next_candidate(self, mean: float) -> None:
        """Record the count being probed; go on to the next one, or choose the fastest."""
        self._results[self._threads] = mean
        if self._probing:
            self._use(self._probing.pop(0))
            return
        best = min(self._results, key=self._results.get)
        self.chosen_seconds = self._results[best]
        self._results = None
        self._since_probe = 0
        self._use(best)


def check_threads(threads: int) -> int:
    """`threads` if it is a valid thread setting (0 or a positive count), else a one-line ConfigError."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ConfigError(f"--threads must be 0 (follow the machine's load) or a positive count, got {threads!r}")
    return threads


def governor_for(threads: int) -> ThreadGovernor | None:
    """Apply the thread policy: N > 0 sets torch to N threads (no governor); 0 returns a governor over
    this process's CPUs, to be fed the time of each repeated call (see `governed`)."""
    if check_threads(threads):
        torch.set_num_threads(threads)
        return None
    return ThreadGovernor(available_cpus())


def governed(fn: F, governor: ThreadGovernor | None) -> F:
    """`fn`, each call timed into `governor` (`fn` itself when there is none)."""
    if governor is None:
        return fn

    def timed(*args, **kwargs):
        start = time.perf_counter()
        out = fn(*args, **kwargs)
        governor.observe(time.perf_counter() - start)
        return out

    return timed  # type: ignore[return-value]
