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

    def run(self, updates: int, load: dict[int, float]) -> list[int]:
        used = []
        for _ in range(updates):
            used.append(self.threads)
            self.governor.observe(load[self.threads])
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
    # The probe measures all cores (window + warm-up = 22 updates), then one thread.
    assert threads[:21] == [2] * 21 and threads[21] == 1
