"""Which episodes a sim_node run plays, and how it reports them; plain Python, no ROS.

A run plays `episodes` episodes of one task, or of every evaluation task in turn (`task_id` -1),
task by task as `coghp eval` evaluates; `episodes` 0 runs until stopped.
"""
from __future__ import annotations

from dataclasses import dataclass

from coghp_core.errors import ConfigError
from coghp_core.envs import episode_seed

ALL_TASKS = -1


@dataclass(frozen=True)
class EpisodeResult:
    episode: int
    task_id: int
    success: bool
    steps: int


@dataclass(frozen=True)
class Episode:
    task_id: int
    index: int  # this episode's number within its task, from 0
    seed: int


class EpisodeSchedule:
    def __init__(self, task_id: int, episodes: int, num_tasks: int, seed: int = 0) -> None:
        if not (task_id == ALL_TASKS or 0 <= task_id <= num_tasks) or episodes < 0:
            raise ConfigError(f"task_id {task_id} / episodes {episodes} out of range: task_id 1..{num_tasks}, "
                              "0 (random) or -1 (all), episodes 0 (until stopped) or more")
        self.task_id, self.episodes, self.num_tasks, self.seed = task_id, episodes, num_tasks, seed
        self.total = episodes * (num_tasks if task_id == ALL_TASKS else 1)  # 0 = unbounded

    def episode(self, n: int) -> Episode:
        """The run's `n`-th episode (from 0): its task, its number within the task, its seed."""
        if self.task_id != ALL_TASKS:
            task, k = self.task_id, n
        elif self.episodes:  # task by task, as coghp eval runs them
            task, k = 1 + n // self.episodes, n % self.episodes
        else:  # unbounded: cycle through the tasks one episode at a time
            task, k = 1 + n % self.num_tasks, n // self.num_tasks
        return Episode(task, k, episode_seed(self.seed, task, k))

    def finished(self, completed: int) -> bool:
        return bool(self.total) and completed >= self.total


def summary_line(results: list[EpisodeResult]) -> str:
    if not results:
        return "summary: no episode finished"
    wins = sum(r.success for r in results)
    per_task: dict[int, tuple[int, int]] = {}
    for r in results:
        s, n = per_task.get(r.task_id, (0, 0))
        per_task[r.task_id] = (s + r.success, n + 1)
    tasks = ", ".join(f"task {t}: {s}/{n}" for t, (s, n) in sorted(per_task.items()))
    return f"summary: {wins}/{len(results)} episodes succeeded ({100.0 * wins / len(results):.1f}%); {tasks}"
