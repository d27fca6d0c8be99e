"""Offline OGBench dataset generation: format, OGBench's procedure, determinism, atomic writes, CLI."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import ogbench
import pytest

from coghp_core import cli
from coghp_core.data import generate as gen
from coghp_core.data.procedures import PROCEDURES
from coghp_core.errors import ConfigError, DatasetError

NAV = "pointmaze-medium-navigate-v0"


def _files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_navigate_format_and_episode_structure(tiny_pointmaze: Path) -> None:
    train = np.load(tiny_pointmaze / f"{NAV}.npz")
    val = np.load(tiny_pointmaze / f"{NAV}-val.npz")
    assert set(train.files) == {"observations", "actions", "terminals", "qpos", "qvel"}
    for data, episodes in ((train, 6), (val, 1)):  # val is a tenth of train, at least one episode
        steps = episodes * 1001
        assert data["observations"].shape == (steps, 2) and data["observations"].dtype == np.float32
        assert data["actions"].shape == (steps, 2) and data["actions"].dtype == np.float32
        assert data["terminals"].dtype == np.bool_
        assert data["qpos"].shape == data["qvel"].shape == (steps, 2)
        # Terminals exactly at the last step of every 1001-step episode.
        assert np.array_equal(np.flatnonzero(data["terminals"]), np.arange(1000, steps, 1001))
        assert np.abs(data["actions"]).max() <= 1.0
        assert np.isfinite(data["observations"]).all()
        # A point mass's observation is its position, i.e. qpos before the step.
        assert np.array_equal(data["observations"], data["qpos"])
    # Clipped N(0, 0.5) noise: the bounds are hit, but not for most actions.
    saturated = np.mean(np.abs(train["actions"]) == 1.0)
    assert 0.05 < saturated < 0.6
    # Episodes start in different cells and the agent travels across the maze.
    starts = train["observations"][::1001]
    assert len(np.unique(np.round(starts), axis=0)) > 1
    assert np.ptp(train["observations"], axis=0).min() > 10.0


def test_actions_follow_oracle_direction(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Record position and goal before every step, then ask the BFS oracle where it would have gone."""
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    real_make = gen.gymnasium.make
    envs = []

    def make_recording(*args, **kwargs):
        env = real_make(*args, **kwargs)
        real_step = env.step

        def step(action):
            seen.append((env.unwrapped.get_xy().copy(), np.array(env.unwrapped.cur_goal_xy)))
            return real_step(action)

        env.step = step
        envs.append(env)
        return env

    monkeypatch.setattr(gen.gymnasium, "make", make_recording)
    train_path, _ = gen.generate(NAV, tmp_path, episodes=2, seed=1, show_progress=False)
    actions = np.load(train_path)["actions"]
    assert len(seen) == 3 * 1001  # 2 train episodes, then 1 val episode
    maze = envs[0].unwrapped
    oracle = np.array([maze.get_oracle_subgoal(xy, goal)[0] - xy for xy, goal in seen[: len(actions)]])
    cos = np.sum(actions * oracle, axis=1) / (
        np.linalg.norm(actions, axis=1) * np.linalg.norm(oracle, axis=1) + 1e-9)
    assert cos.mean() > 0.5
    assert (cos > 0).mean() > 0.75
    # Navigate resamples the goal on success: several goals per 1001-step episode.
    goals = np.unique(np.round([goal for _, goal in seen[:1001]], 3), axis=0)
    assert len(goals) >= 2


def test_deterministic_per_seed(tmp_path: Path, tiny_pointmaze: Path) -> None:
    again = gen.generate(NAV, tmp_path / "again", episodes=6, seed=0, show_progress=False)
    for path in again:
        assert path.read_bytes() == (tiny_pointmaze / path.name).read_bytes()
    other, _ = gen.generate(NAV, tmp_path / "other", episodes=6, seed=1, show_progress=False)
    base = np.load(tiny_pointmaze / f"{NAV}.npz")
    with np.load(other) as data:
        assert data["actions"].shape == base["actions"].shape
        assert not np.array_equal(data["actions"], base["actions"])
        assert not np.array_equal(data["observations"][0], base["observations"][0])


def test_generation_leaves_global_numpy_rng_alone(tmp_path: Path) -> None:
    np.random.seed(123)
    expected = np.random.rand()
    np.random.seed(123)
    gen.generate("pointmaze-medium-stitch-v0", tmp_path, episodes=1, seed=0, show_progress=False)
    assert np.random.rand() == expected


def test_stitch_episodes_are_short_and_local(tmp_path: Path) -> None:
    train_path, val_path = gen.generate("pointmaze-medium-stitch-v0", tmp_path, episodes=10, seed=0,
                                        show_progress=False)
    data = np.load(train_path)
    assert data["observations"].shape == (10 * 201, 2)
    assert np.array_equal(np.flatnonzero(data["terminals"]), np.arange(200, 10 * 201, 201))
    # Goals are 4 cells (16 m) away by BFS, so no 200-step episode crosses the whole maze.
    spans = [np.ptp(ep, axis=0).max() for ep in data["observations"].reshape(10, 201, 2)]
    assert max(spans) < 24.0
    assert len(np.load(val_path)["terminals"]) == 201


def test_bfs_cells_at_distance() -> None:
    maze = np.array([
        [1, 1, 1, 1, 1, 1],
        [1, 0, 0, 0, 0, 1],
        [1, 0, 1, 1, 0, 1],
        [1, 0, 0, 1, 1, 1],
        [1, 1, 1, 1, 1, 1],
    ])
    assert gen.cells_at_distance(maze, (1, 1), 0) == []
    assert sorted(gen.cells_at_distance(maze, (1, 1), 2)) == [(1, 3), (3, 1)]
    assert sorted(gen.cells_at_distance(maze, (1, 1), 4)) == [(2, 4)]
    assert gen.cells_at_distance(maze, (1, 1), 9) == []
    # Walls block: (3, 2) is 3 moves from (1, 1), not 1 + 1 through the wall at (2, 2).
    assert sorted(gen.cells_at_distance(maze, (1, 1), 3)) == [(1, 4), (3, 2)]


def test_vertex_cells_exclude_straight_hallways() -> None:
    maze = np.array([
        [1, 1, 1, 1, 1],
        [1, 0, 0, 0, 1],
        [1, 1, 1, 0, 1],
        [1, 1, 1, 0, 1],
        [1, 1, 1, 1, 1],
    ])
    free, vertices = gen._maze_cells(maze)
    assert sorted(free) == [(1, 1), (1, 2), (1, 3), (2, 3), (3, 3)]
    assert sorted(vertices) == [(1, 1), (1, 3), (3, 3)]  # (1, 2) and (2, 3) are hallway middles


def test_unknown_env_lists_supported_names(tmp_path: Path) -> None:
    with pytest.raises(DatasetError) as exc:
        gen.generate("humanoidmaze-medium-navigate-v0", tmp_path, episodes=1, show_progress=False)
    message = str(exc.value)
    assert "humanoidmaze-medium-navigate-v0" in message
    for name in ("pointmaze-medium-navigate-v0", "pointmaze-giant-stitch-v0", "cube-single-play-v0",
                 "cube-double-noisy-v0", "scene-play-v0", "antmaze-medium-navigate-v0", "antmaze-large-explore-v0"):
        assert name in message
    assert _files(tmp_path) == []


def test_write_is_atomic_when_writing_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    real_write = np.lib.format.write_array

    def failing_write(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 7:  # inside the second file, after the first is fully written
            raise OSError("disk full")
        return real_write(*args, **kwargs)

    monkeypatch.setattr(np.lib.format, "write_array", failing_write)
    with pytest.raises(OSError, match="disk full"):
        gen.generate(NAV, tmp_path, episodes=1, seed=0, show_progress=False)
    assert _files(tmp_path) == []  # neither final file, nor a leftover temporary


def test_no_file_when_generation_raises_midway(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real_make = gen.gymnasium.make

    def make_breaking(*args, **kwargs):
        env = real_make(*args, **kwargs)
        steps = {"n": 0}
        real_step = env.step

        def step(action):
            steps["n"] += 1
            if steps["n"] > 1500:  # in the second episode
                raise KeyboardInterrupt
            return real_step(action)

        env.step = step
        return env

    monkeypatch.setattr(gen.gymnasium, "make", make_breaking)
    with pytest.raises(KeyboardInterrupt):
        gen.generate(NAV, tmp_path, episodes=3, seed=0, show_progress=False)
    assert _files(tmp_path) == []


def test_existing_dataset_replaced_whole(tmp_path: Path) -> None:
    gen.generate(NAV, tmp_path, episodes=1, seed=0, show_progress=False)
    gen.generate(NAV, tmp_path, episodes=2, seed=0, show_progress=False)
    assert _files(tmp_path) == [f"{NAV}-val.npz", f"{NAV}.npz"]
    assert len(np.load(tmp_path / f"{NAV}.npz")["terminals"]) == 2 * 1001


@pytest.fixture
def datagen_cli(monkeypatch: pytest.MonkeyPatch):
    """The real `coghp` dispatcher with only `datagen` registered, so these tests do not depend on the
    other subcommands' modules (built elsewhere) importing cleanly."""
    monkeypatch.setattr(cli, "SUBCOMMANDS", {"datagen": cli.SUBCOMMANDS["datagen"]})
    return cli.main


def test_cli_datagen_then_ogbench_loads_it(tmp_path: Path, capsys: pytest.CaptureFixture, datagen_cli) -> None:
    out = tmp_path / "datasets"
    assert datagen_cli(["datagen", "--env", NAV, "--episodes", "3", "--out", str(out), "--seed", "2"]) == 0
    printed = capsys.readouterr().out
    assert str(out / f"{NAV}.npz") in printed and str(out / f"{NAV}-val.npz") in printed
    assert "MB" in printed
    env, train, val = ogbench.make_env_and_datasets(NAV, dataset_dir=str(out))
    # Regular (non-compact) datasets: one transition per non-final step of each episode.
    assert train["observations"].shape == train["next_observations"].shape == (3 * 1000, 2)
    assert val["observations"].shape == (1000, 2)
    assert train["terminals"].sum() == 3
    assert env.observation_space.shape == (2,)
    env.close()


def test_cli_unknown_env_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture, datagen_cli) -> None:
    assert datagen_cli(["datagen", "--env", "pointmaze-tiny-navigate-v0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coghp datagen: error:") and "\n" not in err
    assert "'pointmaze-tiny-navigate-v0' is not an OGBench environment" in err
    fixed = re.search(r"did you mean (\S+?)\? Run: coghp datagen --env (\S+) --out ", err)
    assert fixed and fixed[1] == fixed[2] and fixed[1].startswith("pointmaze-") and fixed[1].endswith("-navigate-v0")


def test_cli_help_lists_datasets(capsys: pytest.CaptureFixture, datagen_cli) -> None:
    with pytest.raises(SystemExit):
        datagen_cli(["datagen", "--help"])
    text = capsys.readouterr().out
    assert "--episodes" in text and "--seed" in text and "--out" in text
    assert "pointmaze-{medium,large,giant}-{navigate,stitch}-v0" in text and "OGBench" in text


@pytest.mark.parametrize("name, ob_dim, extra_keys", [
    ("cube-single-play-v0", 28, set()),
    ("cube-single-noisy-v0", 28, set()),
    ("scene-play-v0", 40, {"button_states"}),
])
def test_manipulation_short_episodes(tmp_path: Path, name: str, ob_dim: int, extra_keys: set[str]) -> None:
    train_path, val_path = gen.generate(name, tmp_path, episodes=1, seed=0, show_progress=False,
                                        max_episode_steps=80)
    assert PROCEDURES[name].episode_steps == 1001  # the override does not touch the defaults
    for path in (train_path, val_path):
        data = np.load(path)
        assert set(data.files) == {"observations", "actions", "terminals", "qpos", "qvel"} | extra_keys
        assert data["observations"].shape == (80, ob_dim)
        assert data["actions"].shape == (80, 5) and np.abs(data["actions"]).max() <= 1.0
        assert np.flatnonzero(data["terminals"]).tolist() == [79]
        assert np.isfinite(data["observations"]).all()
    actions = np.load(train_path)["actions"]
    assert np.ptp(actions, axis=0).max() > 0.1  # the oracle moves the arm
    if "button_states" in extra_keys:
        assert np.load(train_path)["button_states"].dtype == np.int64
    # Same seed, same bytes, for the oracle-driven envs too.
    again, _ = gen.generate(name, tmp_path / "again", episodes=1, seed=0, show_progress=False,
                            max_episode_steps=80)
    assert again.read_bytes() == train_path.read_bytes()


# --- antmaze: collected by a locomotion expert ----------------------------------------------------

ANT = "antmaze-medium-navigate-v0"


def test_antmaze_needs_an_expert(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--expert experts/ant"):
        gen.generate(ANT, tmp_path, episodes=1, show_progress=False)
    assert _files(tmp_path) == []


def test_pointmaze_refuses_an_expert(tmp_path: Path, random_ant_expert: Path) -> None:
    with pytest.raises(ConfigError, match="need no expert"):
        gen.generate(NAV, tmp_path, episodes=1, show_progress=False, expert=random_ant_expert)


def test_antmaze_expert_sees_state_without_xy_and_the_oracle_direction(
        tmp_path: Path, random_ant_expert: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from coghp_core.expert.policy import ExpertPolicy

    seen: list[np.ndarray] = []
    real_act = ExpertPolicy.act

    def recording_act(self, obs):
        seen.append(np.array(obs))
        return real_act(self, obs)

    monkeypatch.setattr(ExpertPolicy, "act", recording_act)
    stats: dict[str, float] = {}
    train, _ = gen.generate(ANT, tmp_path, episodes=1, show_progress=False, max_episode_steps=40,
                            expert=random_ant_expert, stats=stats)
    data = np.load(train)
    assert data["observations"].shape == (40, 29) and data["actions"].shape == (40, 8)
    assert data["qpos"].shape == (40, 15) and data["qvel"].shape == (40, 14)
    inputs = np.stack(seen[:40])  # the first episode is the train episode
    assert inputs.shape == (40, 29)
    # the ant's state without x, y, then a unit direction
    np.testing.assert_allclose(inputs[:, :27], data["observations"][:, 2:], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(inputs[:, 27:], axis=1), 1.0, atol=1e-4)
    # recorded actions = clip(expert action + N(0, 0.2)): noisy but centred on the expert's
    expert_actions = ExpertPolicy.load(random_ant_expert).act(inputs)
    noise = data["actions"] - expert_actions
    assert np.all(np.abs(data["actions"]) <= 1.0)
    assert 0.1 < noise.std() < 0.3
    assert stats["episodes"] == 2 and stats["goals_reached"] >= 0


def test_antmaze_deterministic_per_seed(tmp_path: Path, random_ant_expert: Path) -> None:
    kw = dict(episodes=1, show_progress=False, max_episode_steps=30, expert=random_ant_expert)
    a, _ = gen.generate(ANT, tmp_path / "a", **kw)
    b, _ = gen.generate(ANT, tmp_path / "b", **kw)
    assert a.read_bytes() == b.read_bytes()


def test_antmaze_explore_uses_random_directions(tmp_path: Path, random_ant_expert: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    from coghp_core.expert.policy import ExpertPolicy

    seen: list[np.ndarray] = []
    real_act = ExpertPolicy.act
    monkeypatch.setattr(ExpertPolicy, "act", lambda self, obs: (seen.append(np.array(obs)), real_act(self, obs))[1])
    gen.generate("antmaze-medium-explore-v0", tmp_path, episodes=1, show_progress=False, max_episode_steps=30,
                 expert=random_ant_expert)
    directions = np.stack(seen[:30])[:, 27:]
    # one direction per 10 steps
    for start in (0, 10, 20):
        assert np.allclose(directions[start:start + 10], directions[start])
    assert not np.allclose(directions[0], directions[10])


# --- several worker processes (--workers) ----------------------------------------------------------


def _episode_observations(path: Path) -> list[np.ndarray]:
    data = np.load(path)
    return np.split(data["observations"], np.flatnonzero(data["terminals"])[:-1] + 1)


def test_workers_collect_consecutive_shards_each_seeded_from_seed_and_index(tmp_path: Path) -> None:
    kw = dict(show_progress=False, max_episode_steps=150)
    stats: dict[str, float] = {}
    # 2 train + 1 validation episode in 2 shards: shard 0 collects episodes 0 and 1, shard 1 episode 2.
    train, val = gen.generate(NAV, tmp_path / "two", episodes=2, seed=5, workers=2, stats=stats, **kw)
    train_eps, val_eps = _episode_observations(train), _episode_observations(val)
    assert len(train_eps) == 2 and len(val_eps) == 1
    # Each shard is the single stream of its own seed: the same episodes as one process with that seed.
    shard0 = [_episode_observations(p)[0]
              for p in gen.generate(NAV, tmp_path / "s0", episodes=1, seed=gen.shard_seed(5, 0), **kw)]
    shard1, _ = gen.generate(NAV, tmp_path / "s1", episodes=1, seed=gen.shard_seed(5, 1), **kw)
    assert np.array_equal(train_eps[0], shard0[0]) and np.array_equal(train_eps[1], shard0[1])
    assert np.array_equal(val_eps[0], _episode_observations(shard1)[0])
    assert not np.array_equal(shard0[0], val_eps[0])  # the shards' streams differ
    assert stats["episodes"] == 3 and stats["goals_per_episode"] == stats["goals_reached"] / 3
    again, _ = gen.generate(NAV, tmp_path / "again", episodes=2, seed=5, workers=2, **kw)
    assert again.read_bytes() == train.read_bytes()  # same seed and workers, same bytes


def test_a_worker_error_reaches_the_caller_and_nothing_is_written(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--expert experts/ant"):  # raised in a worker process
        gen.generate(ANT, tmp_path, episodes=2, workers=2, show_progress=False, max_episode_steps=20)
    assert _files(tmp_path) == []


def test_cli_rejects_zero_workers_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture, datagen_cli) -> None:
    assert datagen_cli(["datagen", "--env", NAV, "--out", str(tmp_path), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--workers must be at least 1" in err and "\n" not in err


def test_cli_datagen_refuses_to_overwrite_a_dataset_without_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                      datagen_cli) -> None:
    for existing in (f"{NAV}.npz", f"{NAV}-val.npz"):
        out = tmp_path / existing.replace(".", "_")
        out.mkdir()
        (out / existing).write_bytes(b"a run trained on this")
        assert datagen_cli(["datagen", "--env", NAV, "--episodes", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"{out / existing} already exists" in err and "--overwrite" in err and err.count("\n") == 1
        assert (out / existing).read_bytes() == b"a run trained on this"
    assert datagen_cli(["datagen", "--env", NAV, "--episodes", "1", "--out", str(out), "--overwrite"]) == 0
    assert np.load(out / f"{NAV}-val.npz")["observations"].shape == (1001, 2)  # replaced by one real episode
    # ... and the command that made this very file is recorded beside it (runs and policy cards show it).
    from coghp_core.checkpoint import file_sha256

    record = json.loads(gen.datagen_record_path(out, NAV).read_text())
    assert record == {"command": f"coghp datagen --env {NAV} --out {out} --seed 0 --episodes 1",
                      "train_sha256": file_sha256(out / f"{NAV}.npz")}
