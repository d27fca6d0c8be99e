"""The thread governor (`coghp train --threads 0`): it follows a simulated machine's load, and the
training loop really hands it every update."""
import csv

import torch

from coghp_core import train as train_module
from coghp_core.threads import ThreadGovernor, candidate_counts
from coghp_core.train import TrainSpec, train

# Seconds per update by thread count, measured shapes of this project's 2-core VM: two threads win
# on a free machine and lose badly when another process holds a core.
QUIET = {2: 0.10, 1: 0.18}
BUSY = {2: 0.60, 1: 0.19}


class Machine:
    """Runs simulated updates through a governor and records the thread count of each."""

    def __init__(self):
        self.threads = None
        self.history: list[int] = []
        self.governor = ThreadGovernor(2, set_threads=self._set)

    def _set(self, n: int) -> None:
        self.threads = n

    def run(self, updates: int, load) -> list[int]:
        """`load`: seconds by thread count, or a function (threads, call index) -> seconds."""
        used = []
        for i in range(updates):
            used.append(self.threads)
            self.governor.observe(load(self.threads, i) if callable(load) else load[self.threads])
        self.history += used
        return used


def test_candidates_are_all_cores_half_and_one():
    assert candidate_counts(1) == [1]
    assert candidate_counts(2) == [2, 1]
    assert candidate_counts(16) == [16, 8, 1]


def test_governor_picks_two_threads_on_a_free_machine():
    m = Machine()
    m.run(200, QUIET)
    assert m.governor.threads == 2
    assert m.history[-100:] == [2] * 100


def test_governor_leaves_two_threads_soon_after_contention_starts_and_stays_off_them():
    m = Machine()
    m.run(200, QUIET)
    busy = m.run(3000, BUSY)
    first_one = busy.index(1)
    assert first_one <= 2 * 20 + 2  # at most two windows of the slowed count (one may straddle the change)
    # Afterwards the periodic re-probes try two threads for only a few updates each time.
    assert busy[first_one:].count(2) <= 0.01 * len(busy[first_one:])
    seconds = sum(BUSY[t] for t in busy)
    assert seconds < 1.05 * 3000 * BUSY[1]  # within 5 % of always using the faster count


def test_on_a_machine_busy_from_the_start_the_first_probe_spends_only_a_few_updates_on_two_threads():
    m = Machine()
    used = m.run(200, BUSY)
    g = m.governor
    assert used[0] == 1 and g.threads == 1
    assert used.count(2) <= g.warmup + g.early_drop  # dropped early against one thread's window
    assert sum(BUSY[t] for t in used) < 1.06 * 200 * BUSY[1]  # a short evaluation pays almost nothing


def test_contended_two_threads_with_fast_typical_calls_but_stalls_lose_to_one():
    # Measured shape of a busy 2-core VM in evaluation: most two-thread calls as fast as one thread's, every
    # fourth stalled at the barrier; the median prefers two threads, the time spent does not.
    def stalls(threads: int, i: int) -> float:
        return 0.010 if threads == 1 else (0.100 if i % 4 == 0 else 0.009)

    m = Machine()
    used = m.run(500, stalls)
    assert m.governor.threads == 1
    assert used[100:].count(2) == 0


def test_governor_returns_to_two_threads_when_the_machine_frees_up():
    m = Machine()
    m.run(200, BUSY)
    assert m.governor.threads == 1
    quiet = m.run(1200, QUIET)
    assert quiet[-100:] == [2] * 100  # the periodic probe (every 1000 updates) finds the free core


def test_fixed_thread_count_is_never_changed(tiny_pointmaze, tmp_path, monkeypatch):
    made = []
    monkeypatch.setattr(train_module, "ThreadGovernor", lambda *a, **k: made.append(a))
    train(TrainSpec(env_name="pointmaze-medium-navigate-v0", steps=3, dataset_dir=str(tiny_pointmaze),
                    out=str(tmp_path / "r"), overrides={"hidden_dims": [32, 32], "batch_size": 32},
                    log_every=1, ckpt_every=10, threads=1), show_progress=False)
    assert made == [] and torch.get_num_threads() == 1


def test_training_loop_feeds_the_governor_and_logs_its_choice(tiny_pointmaze, tmp_path, monkeypatch):
    monkeypatch.setattr(train_module, "available_cpus", lambda: 2)
    old = torch.get_num_threads()
    try:
        run = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", steps=40, dataset_dir=str(tiny_pointmaze),
                              out=str(tmp_path / "r"), overrides={"hidden_dims": [32, 32], "batch_size": 32},
                              log_every=1, ckpt_every=100, threads=0), show_progress=False)
    finally:
        torch.set_num_threads(old)
    threads = [int(r["threads"]) for r in csv.DictReader((run / "metrics.csv").open())]
    # The probe measures one thread (warm-up + window = 22 updates), then all cores (each row: the count set
    # after its update was timed).
    assert threads[:21] == [1] * 21 and threads[21] == 2


def test_one_thread_policy_a_fixed_count_or_a_governor(monkeypatch):
    import pytest

    from coghp_core import threads
    from coghp_core.errors import ConfigError

    old = torch.get_num_threads()
    try:
        assert threads.governor_for(1) is None and torch.get_num_threads() == 1
        monkeypatch.setattr(threads, "available_cpus", lambda: 4)
        governor = threads.governor_for(0)
        assert governor.candidates == [4, 2, 1] and torch.get_num_threads() == 1  # probing starts on one thread
    finally:
        torch.set_num_threads(old)
    for bad in (-1, True, 1.5):
        with pytest.raises(ConfigError, match=r"--threads must be 0 \(follow the machine's load\) or a positive"):
            threads.check_threads(bad)


def _threads_per_call(monkeypatch, threads: int) -> list[int]:
    """torch's thread count at each policy call of a one-episode evaluation (1000 steps)."""
    import numpy as np

    from coghp_core import threads as threads_module
    from coghp_core.evaluate import evaluate

    monkeypatch.setattr(threads_module, "available_cpus", lambda: 2)
    seen: list[int] = []

    def act(obs, goals):
        seen.append(torch.get_num_threads())
        return {"actions": np.zeros((len(obs), 2), np.float32), "subgoals": np.zeros((len(obs), 1, 2), np.float32)}

    old = torch.get_num_threads()
    try:
        evaluate(act, "pointmaze-medium-navigate-v0", tasks=[1], episodes=1, threads=threads, show_progress=False)
    finally:
        torch.set_num_threads(old)
    return seen


def test_evaluate_times_every_policy_call_into_the_governor(monkeypatch):
    seen = _threads_per_call(monkeypatch, threads=0)
    assert len(seen) == 1000
    assert seen[:22] == [1] * 22 and seen[22] == 2  # the probe: one thread (warm-up + window), then all cores


def test_evaluate_with_a_fixed_count_keeps_it(monkeypatch):
    assert set(_threads_per_call(monkeypatch, threads=1)) == {1}


def test_policy_with_threads_0_follows_the_load_on_act(tiny_policy_dir, monkeypatch):
    import numpy as np

    from coghp_core import threads as threads_module
    from coghp_core.runtime import Policy

    monkeypatch.setattr(threads_module, "available_cpus", lambda: 2)
    old = torch.get_num_threads()
    try:
        policy = Policy.load(tiny_policy_dir, num_threads=0)
        seen = []
        for _ in range(23):
            seen.append(torch.get_num_threads())
            policy.act(np.zeros(2, np.float32), np.ones(2, np.float32))
        assert seen[:22] == [1] * 22 and seen[22] == 2
        torch.set_num_threads(1)
        Policy.load(tiny_policy_dir, num_threads=None)  # None: the caller's setting stays
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(old)
