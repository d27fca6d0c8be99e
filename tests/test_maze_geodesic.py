"""The maze's oracle path lengths and the oracle-critic ablation built on them (the branch-stall issue)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from coghp_core.agents import get_agent
from coghp_core.data.dataset import load as load_dataset
from coghp_core.envs import make_env
from coghp_core.errors import ConfigError
from coghp_core.maze_geodesic import MazeGeodesic, reference_value
from coghp_core.train import sampler_for

G = 0.99


@pytest.fixture(scope="module")
def maze():
    env = make_env("pointmaze-medium-navigate-v0")
    yield env.unwrapped
    env.close()


def oracle_distance(maze, p: np.ndarray, goal: np.ndarray) -> float:
    """One point at a time, straight from the environment's oracle."""
    sub, bfs = maze.get_oracle_subgoal(p, goal)
    unit = np.linalg.norm(np.subtract(maze.ij_to_xy((0, 1)), maze.ij_to_xy((0, 0))))
    return float(np.linalg.norm(p - sub) + unit * bfs[maze.xy_to_ij(sub)])


def test_path_lengths_follow_the_maze_not_the_crow(maze):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from branch_diagnostic import bfs_path

    geo = MazeGeodesic(maze)
    start, goal = (np.asarray(maze.ij_to_xy(c), float) for c in ((6, 5), (6, 1)))  # task 4
    path = bfs_path(maze, start, goal)
    assert len(path) == 11  # ten cells around the wall, against four as the crow flies
    assert geo.distance(np.asarray(path), goal).tolist() == [4.0 * (len(path) - 1 - i) for i in range(len(path))]
    # Off the cell centre: the path leaves the start cell eastward, so east of the centre is nearer.
    assert geo.distance(np.array([[17.0, 20.0], [15.0, 20.0]]), goal).tolist() == [39.0, 41.0]


def test_a_batch_with_a_goal_per_row_matches_the_oracle_point_by_point(maze):
    rng = np.random.default_rng(0)
    free = np.argwhere(maze.maze_map == 0)
    cells = free[rng.integers(len(free), size=(2, 60))]
    centres = np.array([[maze.ij_to_xy(tuple(c)) for c in row] for row in cells])
    xy = centres[0] + rng.uniform(-1.9, 1.9, size=(60, 2))  # anywhere inside the cell
    goals = centres[1] + rng.uniform(-1.9, 1.9, size=(60, 2))
    geo = MazeGeodesic(maze)
    assert [tuple(ij) for ij in np.stack(geo.cells(xy), 1).tolist()] == [maze.xy_to_ij(p) for p in xy]
    want = [oracle_distance(maze, p, g) for p, g in zip(xy, goals)]
    np.testing.assert_allclose(geo.distance(np.c_[xy, np.zeros((60, 3))], goals), want, rtol=1e-12)
    assert geo.tabulated.sum() == len({tuple(c) for c in cells[1]})  # one table per goal cell met


def test_reference_value_is_the_discounted_step_count():
    assert reference_value(np.array([0.0]), 0.2, G).tolist() == [0.0]
    assert reference_value(np.array([40.0]), 0.2, G)[0] == pytest.approx(-(1 - G ** 200) / (1 - G))


def oracle_agent(**kw):
    agent_cls, cfg_cls = get_agent("coghp-oracle")
    cfg = cfg_cls(hidden_dims=(16, 16), feature_dim=4, decoder_hidden_dims=(8,), batch_size=16, **kw)
    return agent_cls(2, 2, cfg, seed=0)


def test_oracle_critic_scores_subgoals_by_the_maze_and_actions_by_the_learned_value(maze):
    from coghp_core.agents.coghp import CoGHPAgent

    agent = oracle_agent(oracle_speed=0.2, num_subgoals=2)
    s, behind_wall, far = [16.0, 20.0], [0.0, 20.0], [0.0, 0.0]  # task 4's dead-end start; cells (6, 1), (1, 1)
    # Row 0: subgoals toward the corridor and into the dead end; row 1: another goal, the other way round.
    t = torch.tensor([[[17.5, 20.0], [14.5, 20.0]], [[14.5, 20.0], [17.0, 20.0]]])
    b = {"observations": torch.tensor([s, s]), "next_observations": torch.tensor([[16.2, 20.0], [15.8, 20.0]]),
         "actor_goals": torch.tensor([behind_wall, far]), "subgoal_targets": t}
    adv_h, adv_l = agent.advantages(b)
    toward, away = (G ** 192.5 - G ** 200) / (1 - G), (G ** 207.5 - G ** 200) / (1 - G)
    np.testing.assert_allclose(adv_h[0].numpy(), [toward, away], rtol=1e-5)
    v = lambda p, g: -(1 - G ** (oracle_distance(maze, np.asarray(p), np.asarray(g)) / 0.2)) / (1 - G)  # noqa: E731
    np.testing.assert_allclose(adv_h[1].numpy(), [v(t[1, i], far) - v(s, far) for i in range(2)], rtol=1e-5)
    torch.testing.assert_close(adv_l, CoGHPAgent.advantages(agent, b)[1])  # A^l is CoGHP's
    both = oracle_agent(oracle_speed=0.2, num_subgoals=2, oracle_levels="both")
    adv_h_both, adv_l_both = both.advantages(b)
    torch.testing.assert_close(adv_h_both, adv_h)
    np.testing.assert_allclose(adv_l_both.numpy(), [v(b["next_observations"][i], t[i, -1]) - v(s, t[i, -1])
                                                    for i in range(2)], rtol=1e-5)
    with pytest.raises(ConfigError, match="oracle_levels"):
        oracle_agent(oracle_levels="action")
    with pytest.raises(ConfigError, match="oracle_env = a maze"):
        oracle_agent(oracle_env="cube-single-play-v0")


def test_a_local_oracle_scores_only_the_rows_near_its_center_and_the_learned_value_the_rest(maze):
    from coghp_core.agents.coghp import CoGHPAgent

    t = torch.tensor([[[17.5, 20.0], [14.5, 20.0]], [[14.5, 20.0], [17.0, 20.0]]])
    # Row 0 starts at task 4's dead end (inside a radius of 2 around it), row 1 behind the wall (16 away).
    b = {"observations": torch.tensor([[16.0, 20.0], [0.0, 20.0]]),
         "next_observations": torch.tensor([[16.2, 20.0], [0.2, 20.0]]),
         "actor_goals": torch.tensor([[0.0, 20.0], [0.0, 0.0]]), "subgoal_targets": t}
    for levels in ("subgoal", "both"):
        everywhere = oracle_agent(oracle_speed=0.2, num_subgoals=2, oracle_levels=levels)
        local = oracle_agent(oracle_speed=0.2, num_subgoals=2, oracle_levels=levels, oracle_radius=2.0,
                             oracle_center=(16.0, 20.0))
        (h_all, l_all), (h_loc, l_loc) = everywhere.advantages(b), local.advantages(b)
        h_learned, l_learned = CoGHPAgent.advantages(local, b)  # same seed, so the same value net as `everywhere`
        torch.testing.assert_close(h_loc[0], h_all[0])
        torch.testing.assert_close(h_loc[1], h_learned[1])
        assert not torch.allclose(h_all[1], h_learned[1])  # so the row above is the learned value's, not the oracle's
        torch.testing.assert_close(l_loc, torch.stack([l_all[0], l_learned[1]]))
    with pytest.raises(ConfigError, match="oracle_center"):
        oracle_agent(oracle_radius=3.0)


def test_oracle_critic_trains_coghps_value_bit_for_bit_and_a_different_subgoal_head(tiny_pointmaze):
    _, data, _ = load_dataset("pointmaze-medium-navigate-v0", str(tiny_pointmaze))
    oracle = oracle_agent()
    coghp_cls, coghp_cfg = get_agent("coghp")
    coghp = coghp_cls(2, 2, coghp_cfg(**{k: v for k, v in oracle.cfg.to_dict().items()
                                         if not k.startswith("oracle_")}), seed=0)
    sampler = sampler_for(oracle.cfg, data)
    rng = np.random.default_rng(0)
    for _ in range(3):
        batch = sampler.sample(16, rng)
        info_o, info_c = oracle.update(batch), coghp.update(batch)
    assert float(info_o["subgoal/adv"]) != float(info_c["subgoal/adv"])
    for (k, a), b in zip(oracle.value.state_dict().items(), coghp.value.state_dict().values()):
        assert torch.equal(a, b), k
    heads = zip(oracle.policy.subgoal_head.parameters(), coghp.policy.subgoal_head.parameters())
    assert any(not torch.equal(a, b) for a, b in heads)
