"""Generate an OGBench dataset locally, with OGBench's own published procedure and oracles, so that no
download is needed. Writes DIR/ENV.npz (train) and DIR/ENV-val.npz (validation, a tenth as many
episodes) in OGBench's file format; `ogbench.make_env_and_datasets(ENV, dataset_dir=DIR)` then loads
them offline. Point-mass mazes follow the BFS oracle with N(0, 0.5) action noise; manipulation
datasets use OGBench's scripted oracles (PlanOracle for play, MarkovOracle for noisy). Output is
deterministic for a given seed. antmaze datasets are collected by a locomotion expert (`--expert`,
e.g. the shipped experts/ant) walking toward the BFS oracle's subgoal, with N(0, 0.2) action noise
(explore: random directions every 10 steps, noise 1.0). Manipulation is slow (about 780 env steps/s
for cube on one core): use --workers to collect on several cores, --episodes for a quick, smaller
dataset.
"""
from __future__ import annotations

import argparse
import collections
import json
import multiprocessing
import os
import queue
import secrets
import shlex
import signal
import time
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import gymnasium
import numpy as np
import ogbench  # noqa: F401  (registers the OGBench environments with gymnasium)
from tqdm import tqdm

from coghp_core.data.procedures import Procedure, procedure
from coghp_core.env_names import parse_env_name
from coghp_core.errors import ConfigError

EXPLORE_DIRECTION_STEPS = 10  # explore datasets draw a new random direction this often
STITCH_GOAL_DISTANCE = 4  # BFS cells between a stitch episode's start and goal
PLAN_NOISE, PLAN_NOISE_SMOOTHING = 0.1, 0.5
MARKOV_MIN_NORM, MARKOV_NOISE = 0.4, 0.1
# Noisy datasets take a uniformly random action this often; puzzles more often (OGBench's commands).
P_RANDOM_ACTION = {"cube": 0.1, "scene": 0.1, "puzzle": 0.2}

_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed member timestamps: same seed -> same bytes


def generate(
    env_name: str,
    out_dir: str | Path,
    episodes: int | None = None,
    seed: int = 0,
    show_progress: bool = True,
    *,
    max_episode_steps: int | None = None,
    expert: str | Path | None = None,
    stats: dict[str, float] | None = None,
    workers: int = 1,
) -> tuple[Path, Path]:
    """Generate `out_dir/<env_name>.npz` and `out_dir/<env_name>-val.npz`; returns (train, val) paths.

    `episodes` is the number of train episodes (default: OGBench's count); validation gets a tenth,
    at least one. `max_episode_steps` overrides OGBench's episode length, for smoke tests only.
    `expert` is the locomotion expert directory antmaze datasets need. `stats`, if given, receives
    collection statistics (maze datasets: goals reached). `workers` > 1 splits the episodes into
    that many shards collected by as many processes, each with a seed drawn from (seed, shard):
    the same seed and workers give the same files, another workers count another sample of the
    same procedure; workers = 1 is the single stream of `seed`.
    """
    proc = procedure(env_name)
    n_train = proc.episodes if episodes is None else int(episodes)
    steps = proc.episode_steps if max_episode_steps is None else int(max_episode_steps)
    if n_train < 1:
        raise ConfigError(f"--episodes must be at least 1, got {n_train}")
    if steps < 2:
        raise ConfigError(f"episode length must be at least 2 steps, got {steps}")
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    n_val = max(1, n_train // 10)
    n_total = n_train + n_val
    workers = min(workers, n_total)

    out = Path(out_dir).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    train_path, val_path = out / f"{env_name}.npz", out / f"{env_name}-val.npz"

    if workers == 1:
        shards = [Shard(env_name, n_total, seed, steps, expert)]
    else:
        sizes = [n_total // workers + (i < n_total % workers) for i in range(workers)]
        shards = [Shard(env_name, size, shard_seed(seed, i), steps, expert) for i, size in enumerate(sizes)]
    progress = tqdm(total=n_total, unit="ep", desc=env_name, disable=not show_progress)
    with progress:
        results = _collect_shards(shards, progress)
    episodes_data = [episode for shard_episodes, _ in results for episode in shard_episodes]
    if stats is not None:
        stats.update(_merge_stats([shard_stats for _, shard_stats in results]))

    train = _concatenate(episodes_data[:n_train])
    val = _concatenate(episodes_data[n_train:])
    _write_npz_atomically([(val_path, val), (train_path, train)])
    return train_path, val_path


def shard_seed(seed: int, shard: int) -> int:
    """The seed of shard `shard` when several processes collect one dataset."""
    return int(np.random.SeedSequence([seed, shard]).generate_state(1)[0])


@dataclass(frozen=True)
class Shard:
    """A run of consecutive episodes that one process collects from one seeded stream."""

    env_name: str
    episodes: int
    seed: int
    episode_steps: int
    expert: str | Path | None


Progress = Callable[[int], None]  # called after each episode with the goals reached so far in the shard
ShardResult = tuple[list[dict[str, np.ndarray]], dict[str, float]]


def collect_shard(shard: Shard, on_episode: Progress) -> ShardResult:
    """Collect one shard in this process: its episodes and its collection statistics."""
    proc = procedure(shard.env_name)
    walker = _load_walker(proc, shard.expert)
    stats: dict[str, float] = {}
    # The oracles and the maze reset draw from NumPy's global RNG; seed it and put the caller's back.
    with _global_numpy_seed(shard.seed):
        env = gymnasium.make(proc.env_id, **_env_kwargs(proc), max_episode_steps=shard.episode_steps)
        try:
            env.action_space.seed(shard.seed)  # the maze reset takes a few random steps from it
            if proc.kind in ("navigate", "stitch", "explore"):
                episodes = _collect_maze(env, proc, shard.episodes, shard.seed, on_episode, walker, stats)
            else:
                episodes = _collect_manipulation(env, proc, shard.episodes, shard.seed, on_episode)
        finally:
            env.close()
    return episodes, stats


def _collect_shards(shards: list[Shard], progress: tqdm) -> list[ShardResult]:
    """Collect every shard: in this process when there is one, else one worker process per shard."""
    goals = [0] * len(shards)
    episodes_done = 0

    def on_episode(shard: int, shard_goals: int) -> None:
        nonlocal episodes_done
        goals[shard] = shard_goals
        episodes_done += 1
        progress.update()
        if any(goals):  # navigate datasets count the goals reached; the others report none
            progress.set_postfix(goals_per_episode=f"{sum(goals) / episodes_done:.2f}")

    if len(shards) == 1:
        return [collect_shard(shards[0], lambda shard_goals: on_episode(0, shard_goals))]
    # spawn, not fork: MuJoCo's and torch's threads do not survive a fork of this process.
    context = multiprocessing.get_context("spawn")
    messages = context.Queue()
    workers = [context.Process(target=_shard_worker, args=(i, shard, messages), daemon=True)
               for i, shard in enumerate(shards)]
    results: dict[int, ShardResult] = {}
    try:
        for worker in workers:
            worker.start()
        while len(results) < len(shards):
            try:
                kind, shard, payload = messages.get(timeout=1.0)
            except queue.Empty:
                crashed = [w for w in workers if w.exitcode not in (None, 0)]
                if crashed:
                    raise RuntimeError(f"a datagen worker process died (exit code {crashed[0].exitcode}); "
                                       "nothing was written: run again, with fewer --workers if memory ran out")
                continue
            if kind == "episode":
                on_episode(shard, payload)
            elif kind == "error":
                raise payload
            else:
                results[shard] = payload
    finally:
        for worker in workers:
            if worker.is_alive():
                worker.terminate()
            worker.join()
    return [results[i] for i in range(len(shards))]


def _shard_worker(index: int, shard: Shard, messages: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
    try:
        result = collect_shard(shard, lambda goals: messages.put(("episode", index, goals)))
    except Exception as exc:  # noqa: BLE001 - any failure goes to the parent, which raises it
        messages.put(("error", index, exc))
    else:
        messages.put(("result", index, result))


def _merge_stats(per_shard: list[dict[str, float]]) -> dict[str, float]:
    if not per_shard or not per_shard[0]:
        return {}
    episodes = sum(s["episodes"] for s in per_shard)
    goals = sum(s["goals_reached"] for s in per_shard)
    at_goal = sum(s["episodes_reaching_goal"] * s["episodes"] for s in per_shard)
    return dict(episodes=episodes, goals_reached=goals, goals_per_episode=goals / episodes,
                episodes_reaching_goal=at_goal / episodes)


Walker = Callable[[Any, np.ndarray], np.ndarray]  # (maze env, unit direction) -> expert action


def _point_walker(maze: Any, direction: np.ndarray) -> np.ndarray:
    return direction  # a point mass's expert action is the unit direction itself


def _load_walker(proc: Procedure, expert: str | Path | None) -> Walker:
    """The low-level expert that walks in a direction: identity for the point mass, the SAC ant for
    antmaze (it sees the ant's state without x, y, then the unit direction, as in OGBench)."""
    if not proc.needs_expert:
        if expert is not None:
            raise ConfigError(f"{proc.env_id} datasets need no expert: drop --expert")
        return _point_walker
    if expert is None:
        raise ConfigError(f"{proc.env_id} datasets are walked by a locomotion expert: pass --expert experts/ant "
                          "(shipped) or one trained with `coghp expert train`")
    import torch

    from coghp_core.expert.policy import ExpertPolicy

    # Batch-1 forwards: a second thread only adds synchronisation (7 ms per GELU on a busy 2-core box).
    torch.set_num_threads(1)
    policy = ExpertPolicy.load(expert)
    if policy.meta.get("robot") != "ant":
        raise ConfigError(f"{expert} is an expert for {policy.meta.get('robot')!r}; antmaze needs an ant expert")

    def ant_walker(maze: Any, direction: np.ndarray) -> np.ndarray:
        state = maze.get_ob(ob_type="states")
        return policy.act(np.concatenate([state[2:], direction]))

    return ant_walker


def _env_kwargs(proc: Procedure) -> dict[str, Any]:
    # Data collection never ends an episode at the goal: the goal is resampled and the robot keeps going.
    kwargs: dict[str, Any] = {"terminate_at_goal": False}
    if proc.kind in ("play", "noisy"):
        kwargs["mode"] = "data_collection"  # manipulation envs then expose set_new_target()
    return kwargs


@contextmanager
def _global_numpy_seed(seed: int) -> Iterator[None]:
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


class _EpisodeBuffer:
    """Fixed-capacity per-episode arrays, allocated on the first step once the shapes are known."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.length = 0
        self.arrays: dict[str, np.ndarray] = {}

    def add(self, **values: Any) -> None:
        if self.length >= self.capacity:
            raise RuntimeError("episode ran past its step limit; the TimeLimit wrapper did not end it")
        for key, value in values.items():
            value = np.asarray(value)
            if key not in self.arrays:
                dtype = _DTYPES.get(key, np.float32)
                self.arrays[key] = np.zeros((self.capacity, *value.shape), dtype=dtype)
            self.arrays[key][self.length] = value
        self.length += 1

    def finish(self) -> dict[str, np.ndarray]:
        return {key: array[: self.length] for key, array in self.arrays.items()}


# OGBench's own files: bool terminals, integer button states, float32 everything else.
_DTYPES = {"terminals": np.bool_, "button_states": np.int64}


def _concatenate(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.concatenate([ep[key] for ep in episodes]) for key in episodes[0]}


# --- point-mass mazes (OGBench's generate_locomaze procedure) ---------------------------------------


def _maze_cells(maze_map: np.ndarray) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """All free cells, and the 'vertex' cells: free cells that are not the middle of a straight hallway."""
    free, vertices = [], []
    rows, cols = maze_map.shape
    for i in range(1, rows - 1):  # the outer ring is always wall
        for j in range(1, cols - 1):
            if maze_map[i, j] != 0:
                continue
            free.append((i, j))
            up_down_open = maze_map[i - 1, j] == 0 and maze_map[i + 1, j] == 0
            left_right_open = maze_map[i, j - 1] == 0 and maze_map[i, j + 1] == 0
            vertical_hallway = up_down_open and maze_map[i, j - 1] == 1 and maze_map[i, j + 1] == 1
            horizontal_hallway = left_right_open and maze_map[i - 1, j] == 1 and maze_map[i + 1, j] == 1
            if not (vertical_hallway or horizontal_hallway):
                vertices.append((i, j))
    return free, vertices


def cells_at_distance(maze_map: np.ndarray, start: tuple[int, int], distance: int) -> list[tuple[int, int]]:
    """Free cells exactly `distance` 4-connected moves from `start` (BFS), in discovery order."""
    dist = {start: 0}
    queue = collections.deque([start])
    found = []
    while queue:
        i, j = queue.popleft()
        if dist[(i, j)] == distance:
            continue  # nothing beyond the ring we want
        for di, dj in ((-1, 0), (0, -1), (1, 0), (0, 1)):
            cell = (i + di, j + dj)
            inside = 0 <= cell[0] < maze_map.shape[0] and 0 <= cell[1] < maze_map.shape[1]
            if inside and maze_map[cell] == 0 and cell not in dist:
                dist[cell] = dist[(i, j)] + 1
                queue.append(cell)
                if dist[cell] == distance:
                    found.append(cell)
    return found


def _collect_maze(env: gymnasium.Env, proc: Procedure, n_episodes: int, seed: int, on_episode: Progress,
                  walker: Walker, stats: dict[str, float]) -> list[dict[str, np.ndarray]]:
    maze = env.unwrapped
    free, vertices = _maze_cells(maze.maze_map)
    # The oracle's next cell depends only on (current cell, goal cell): memoise its BFS, which is
    # otherwise recomputed every step and dominates the run time.
    subgoal_cache: dict[tuple[tuple[int, int], tuple[int, int]], np.ndarray] = {}

    def oracle_subgoal(xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        key = (maze.xy_to_ij(xy), maze.xy_to_ij(goal_xy))
        if key not in subgoal_cache:
            subgoal_cache[key] = maze.get_oracle_subgoal(xy, goal_xy)[0]
        return subgoal_cache[key]

    episodes, goals_reached, episodes_at_goal = [], 0, 0
    for ep in range(n_episodes):
        init_ij = free[np.random.randint(len(free))]
        if proc.kind == "stitch":
            nearby = cells_at_distance(maze.maze_map, init_ij, STITCH_GOAL_DISTANCE)
            goal_ij = nearby[np.random.randint(len(nearby))] if nearby else init_ij
        else:
            goal_ij = vertices[np.random.randint(len(vertices))]
        ob, _ = env.reset(seed=seed if ep == 0 else None,
                          options={"task_info": {"init_ij": init_ij, "goal_ij": goal_ij}})
        buf = _EpisodeBuffer(env.spec.max_episode_steps)
        done, step, ever_at_goal = False, 0, False
        while not done:
            if proc.kind == "explore":
                if step % EXPLORE_DIRECTION_STEPS == 0:
                    direction = np.random.randn(2)
                    direction = direction / (np.linalg.norm(direction) + 1e-6)
            else:
                xy = maze.get_xy()
                direction = oracle_subgoal(xy, maze.cur_goal_xy) - xy
                direction = direction / (np.linalg.norm(direction) + 1e-6)
            action = walker(maze, direction)
            action = np.clip(action + np.random.normal(0.0, proc.noise, action.shape), -1.0, 1.0)
            next_ob, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            if info["success"]:
                ever_at_goal = True
                if proc.kind == "navigate":
                    goals_reached += 1
                    maze.set_goal(goal_ij=vertices[np.random.randint(len(vertices))])
            buf.add(observations=ob, actions=action, terminals=done,
                    qpos=info["prev_qpos"], qvel=info["prev_qvel"])
            ob = next_ob
            step += 1
        episodes_at_goal += int(ever_at_goal)
        episodes.append(buf.finish())
        on_episode(goals_reached)
    stats.update(episodes=n_episodes, goals_reached=goals_reached, goals_per_episode=goals_reached / n_episodes,
                 episodes_reaching_goal=episodes_at_goal / n_episodes)
    return episodes


# --- manipulation (OGBench's generate_manipspace procedure) ----------------------------------------


def _make_oracles(env: gymnasium.Env, proc: Procedure) -> dict[str, Any]:
    # The oracle packages' __init__ files are empty: import the modules themselves.
    from ogbench.manipspace.oracles.markov.button_markov import ButtonMarkovOracle
    from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle
    from ogbench.manipspace.oracles.markov.drawer_markov import DrawerMarkovOracle
    from ogbench.manipspace.oracles.markov.window_markov import WindowMarkovOracle
    from ogbench.manipspace.oracles.plan.button_plan import ButtonPlanOracle
    from ogbench.manipspace.oracles.plan.cube_plan import CubePlanOracle
    from ogbench.manipspace.oracles.plan.drawer_plan import DrawerPlanOracle
    from ogbench.manipspace.oracles.plan.window_plan import WindowPlanOracle

    family = parse_env_name(proc.env_id).domain
    if proc.kind == "noisy":
        markov = {"env": env, "min_norm": MARKOV_MIN_NORM}
        if family == "cube":
            return {"cube": CubeMarkovOracle(**markov)}
        if family == "scene":
            return {"cube": CubeMarkovOracle(max_step=100, **markov), "button": ButtonMarkovOracle(**markov),
                    "drawer": DrawerMarkovOracle(**markov), "window": WindowMarkovOracle(**markov)}
        return {"button": ButtonMarkovOracle(gripper_always_closed=True, **markov)}
    plan = {"env": env, "noise": PLAN_NOISE, "noise_smoothing": PLAN_NOISE_SMOOTHING}
    if family == "cube":
        return {"cube": CubePlanOracle(**plan)}
    if family == "scene":
        return {"cube": CubePlanOracle(**plan), "button": ButtonPlanOracle(**plan),
                "drawer": DrawerPlanOracle(**plan), "window": WindowPlanOracle(**plan)}
    return {"button": ButtonPlanOracle(gripper_always_closed=True, **plan)}


def _stack_probability(env_id: str) -> float:
    """Per-episode chance that a new cube target is on top of another cube (OGBench's values)."""
    if "single" in env_id:
        return 0.0
    if "double" in env_id:
        return np.random.uniform(0.0, 0.25)
    if "triple" in env_id:
        return np.random.uniform(0.05, 0.35)
    if "quadruple" in env_id:
        return np.random.uniform(0.1, 0.5)
    return 0.5


def _scene_episode_healthy(qpos: np.ndarray) -> bool:
    """OGBench rejects scene episodes where the cube leaves the camera's view (unless in the drawer)."""
    block = qpos[:, 14:17]
    too_far_right = (block[:, 1] >= 0.29).any()
    too_far_left = ((block[:, 1] <= -0.3) & ((block[:, 2] < 0.06) | (block[:, 2] > 0.08))).any()
    return not (too_far_right or too_far_left)


def _collect_manipulation(env: gymnasium.Env, proc: Procedure, n_episodes: int, seed: int,
                          on_episode: Progress) -> list[dict[str, np.ndarray]]:
    oracles = _make_oracles(env, proc)
    family = parse_env_name(proc.env_id).domain
    p_random = P_RANDOM_ACTION[family] if proc.kind == "noisy" else 0.0
    has_buttons = hasattr(env.unwrapped, "_cur_button_states")
    episodes: list[dict[str, np.ndarray]] = []
    first_reset = True
    while len(episodes) < n_episodes:
        ob, info = env.reset(seed=seed if first_reset else None)
        first_reset = False
        p_stack = _stack_probability(proc.env_id)
        xi = np.random.uniform(0.0, MARKOV_NOISE) if proc.kind == "noisy" else 0.0
        oracle = oracles[info["privileged/target_task"]]
        oracle.reset(ob, info)
        buf = _EpisodeBuffer(env.spec.max_episode_steps)
        done = False
        while not done:
            if p_random > 0 and np.random.rand() < p_random:
                # Same distribution as env.action_space.sample(), but seeded: these envs build a fresh,
                # unseeded Box on every action_space access.
                action = np.random.uniform(-1.0, 1.0, size=env.action_space.shape)
            else:
                action = np.asarray(oracle.select_action(ob, info), dtype=np.float64)
                if proc.kind == "noisy":
                    # Per-episode noise scale, larger on yaw and gripper as in OGBench.
                    action = action + np.random.normal(0.0, [xi, xi, xi, xi * 3, xi * 10])
            action = np.clip(action, -1.0, 1.0)
            next_ob, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            if oracle.done:
                target_ob, target_info = env.unwrapped.set_new_target(p_stack=p_stack)
                oracle = oracles[target_info["privileged/target_task"]]
                oracle.reset(target_ob, target_info)
            extra = {"button_states": info["prev_button_states"]} if has_buttons else {}
            buf.add(observations=ob, actions=action, terminals=done,
                    qpos=info["prev_qpos"], qvel=info["prev_qvel"], **extra)
            ob = next_ob
        episode = buf.finish()
        if family == "scene" and not _scene_episode_healthy(episode["qpos"]):
            continue  # OGBench discards and redoes such an episode
        episodes.append(episode)
        on_episode(0)
    return episodes


# --- writing ---------------------------------------------------------------------------------------


def _write_npz(file: Any, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed's layout, with fixed timestamps so the bytes depend only on the data."""
    with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for key, array in arrays.items():
            member = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_TIME)
            member.compress_type = zipfile.ZIP_DEFLATED
            member.external_attr = 0o644 << 16
            with archive.open(member, "w", force_zip64=True) as stream:
                np.lib.format.write_array(stream, np.ascontiguousarray(array), allow_pickle=False)


def _write_npz_atomically(files: list[tuple[Path, dict[str, np.ndarray]]]) -> None:
    """Write every file under a temporary name beside it, then rename: no half-written `.npz` ever."""
    temps: list[Path] = []
    try:
        for path, arrays in files:
            # The temporary name does not end in .npz, so nothing mistakes it for a dataset.
            tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
            temps.append(tmp)
            with open(tmp, "xb") as f:
                _write_npz(f, arrays)
                f.flush()
                os.fsync(f.fileno())
        for tmp, (path, _) in zip(temps, files):
            os.replace(tmp, path)
    finally:
        for tmp in temps:
            tmp.unlink(missing_ok=True)


# --- CLI -------------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # SUPPRESS keeps argparse from printing "(default: None)" after these.
    parser.add_argument("--env", required=True, metavar="ENV", default=argparse.SUPPRESS,
                        help="dataset name, e.g. pointmaze-medium-navigate-v0 (supported names below)")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", default=argparse.SUPPRESS,
                        help="directory for ENV.npz and ENV-val.npz, created if missing; load from it later")
    parser.add_argument("--episodes", type=int, metavar="N", default=argparse.SUPPRESS,
                        help="train episodes (validation gets N/10, at least 1) (default: OGBench's count)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="random seed; same seed, same files")
    parser.add_argument("--expert", type=Path, metavar="DIR", default=argparse.SUPPRESS,
                        help="locomotion expert for antmaze datasets (the shipped one: experts/ant)")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="processes collecting episodes side by side (at most one per core); N > 1 draws "
                             "each process's seed from (S, its index), so the files are another sample than "
                             "N = 1 gives: same S and N, same files")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace ENV.npz and ENV-val.npz already in DIR (without it they are never touched: "
                             "a training run depends on its dataset, and its resume checks the file)")
    parser.epilog = (
        "Supported: pointmaze-{medium,large,giant}-{navigate,stitch}-v0, "
        "cube-{single,double,triple,quadruple}-{play,noisy}-v0, scene-{play,noisy}-v0, "
        "puzzle-{3x3,4x4,4x5,4x6}-{play,noisy}-v0, antmaze-{medium,large,giant}-{navigate,stitch}-v0, "
        "antmaze-{medium,large}-explore-v0 (with --expert). OGBench's sizes: navigate 1000 episodes of 1001 "
        "steps (giant 500 of 2001), stitch 5000 of 201, explore 10000 of 501, manipulation 1000 of 1001 "
        "(triple and 4x5 3000, quadruple and 4x6 5000). Examples: coghp datagen --env "
        "pointmaze-medium-navigate-v0 --out data --episodes 20; coghp datagen --env "
        "antmaze-medium-navigate-v0 --out data --expert experts/ant"
    )


def datagen_record_path(out_dir: str | Path, env_name: str) -> Path:
    """DIR/ENV.datagen.json: the command that wrote DIR/ENV.npz and that file's SHA-256."""
    return Path(out_dir).expanduser() / f"{env_name}.datagen.json"


def read_datagen_record(out_dir: str | Path, env_name: str) -> dict[str, Any]:
    """The datagen record of a dataset, or {} where there is none (made elsewhere, or before records)."""
    try:
        record = json.loads(datagen_record_path(out_dir, env_name).read_text())
    except (OSError, ValueError, RecursionError):
        return {}
    return record if isinstance(record, dict) else {}


def cli_command(args: argparse.Namespace) -> str:
    """The `coghp datagen` command line these arguments are (what a policy card shows)."""
    words = ["coghp", "datagen", "--env", args.env, "--out", str(args.out), "--seed", str(args.seed)]
    for name in ("episodes", "expert"):
        if getattr(args, name, None) is not None:
            words += [f"--{name}", str(getattr(args, name))]
    if args.workers != 1:
        words += ["--workers", str(args.workers)]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    existing = [p for p in (args.out / f"{args.env}.npz", args.out / f"{args.env}-val.npz") if p.exists()]
    if existing and not args.overwrite:
        raise ConfigError(f"{existing[0]} already exists (runs trained on it check it on resume): pass --overwrite "
                          "to replace it, or another --out")
    start = time.perf_counter()
    stats: dict[str, float] = {}
    paths = generate(args.env, args.out, episodes=getattr(args, "episodes", None), seed=args.seed,
                     expert=getattr(args, "expert", None), stats=stats, workers=args.workers)
    elapsed = time.perf_counter() - start
    for path in paths:
        with np.load(path) as data:
            steps = len(data["terminals"])
            episodes = int(np.count_nonzero(data["terminals"]))
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {episodes} episodes, {steps} steps)")
    from coghp_core.checkpoint import file_sha256, write_json  # torch: the collection itself needs none

    write_json(datagen_record_path(args.out, args.env), {"command": cli_command(args),
                                                        "train_sha256": file_sha256(paths[0])})
    if "goals_reached" in stats:
        print(f"collection: {stats['goals_reached']} goals reached in {stats['episodes']} episodes "
              f"({stats['goals_per_episode']:.2f} per episode), {stats['episodes_reaching_goal']:.0%} of episodes "
              "reached at least one goal")
    print(f"done in {elapsed:.1f} s")
    return 0
