"""Goal and subgoal sampling rules (DESIGN.md §4) on hand-built trajectories."""
import numpy as np
import pytest

from coghp_core.data.sampling import GoalSampler, GoalSampling


def two_trajectories(len_a: int = 10, len_b: int = 6) -> dict[str, np.ndarray]:
    """Observations are their own index, so sampled states reveal the sampled indices."""
    n = len_a + len_b
    obs = np.arange(n, dtype=np.float32)[:, None]
    terminals = np.zeros(n, dtype=np.float32)
    terminals[len_a - 1] = terminals[n - 1] = 1
    return {"observations": obs, "next_observations": obs + 1, "actions": np.zeros((n, 1), np.float32),
            "terminals": terminals}


def idx(states: np.ndarray) -> np.ndarray:
    return states[..., 0].astype(int)


def test_final_index_is_the_trajectory_end():
    s = GoalSampler(two_trajectories(), GoalSampling())
    np.testing.assert_array_equal(s.final_index(np.array([0, 5, 9, 10, 15])), [9, 9, 9, 15, 15])


def test_subgoals_every_k_steps_far_to_near():
    s = GoalSampler(two_trajectories(), GoalSampling(num_subgoals=3, subgoal_steps=2))
    got = s.subgoal_indices(np.array([1, 0]), np.array([9, 3]))
    # t=1, goal 9: s_3 = 7, s_2 = 5, s_1 = 3; t=0, goal 3: min(6,3), min(4,3), min(2,3).
    np.testing.assert_array_equal(got, [[7, 5, 3], [3, 3, 2]])


def test_subgoals_clip_at_goal_when_k_exceeds_the_remaining_trajectory():
    s = GoalSampler(two_trajectories(), GoalSampling(num_subgoals=2, subgoal_steps=25))
    np.testing.assert_array_equal(s.subgoal_indices(np.array([4, 12]), np.array([9, 15])), [[9, 9], [15, 15]])


def test_zero_subgoals_gives_empty_targets():
    s = GoalSampler(two_trajectories(), GoalSampling(num_subgoals=0))
    b = s.sample(8, np.random.default_rng(0))
    assert b["subgoal_targets"].shape == (8, 0, 1)


def test_actor_goals_are_strictly_later_states_of_the_same_trajectory():
    s = GoalSampler(two_trajectories(), GoalSampling())
    rng = np.random.default_rng(0)
    idxs = rng.integers(0, 16, size=5000)
    goals = s.actor_goal_indices(idxs, rng)
    final = s.final_index(idxs)
    at_end = idxs == final
    assert np.all(goals[~at_end] > idxs[~at_end]) and np.all(goals <= final)
    np.testing.assert_array_equal(goals[at_end], idxs[at_end])  # last state: the goal is itself
    # Uniform: from t = 0 of trajectory A every later index 1..9 appears about equally often.
    g0 = s.actor_goal_indices(np.zeros(9000, dtype=int), rng)
    counts = np.bincount(g0, minlength=10)[1:10]
    assert counts.min() > 800 and counts.max() < 1200


def long_trajectory(n: int = 2001) -> dict[str, np.ndarray]:
    obs = np.arange(n, dtype=np.float32)[:, None]
    return {"observations": obs, "next_observations": obs + 1, "actions": np.zeros((n, 1), np.float32),
            "terminals": np.r_[np.zeros(n - 1), 1.0]}


def test_value_goal_mixture_proportions():
    s = GoalSampler(long_trajectory(), GoalSampling(discount=0.9))
    offsets = s.value_goal_indices(np.full(20000, 100), np.random.default_rng(1)) - 100
    assert abs(np.mean(offsets == 0) - 0.2) < 0.015  # random goals hit index 100 with probability 1/2001
    # Geometric offsets with mean 10 stay below 100 (p ~ 3e-5 otherwise); random goals spread uniformly.
    assert abs(np.mean((offsets > 0) & (offsets < 100)) - (0.5 + 0.3 * 99 / 2001)) < 0.015
    assert abs(np.mean(offsets < 0) - 0.3 * 100 / 2001) < 0.01


def test_geometric_future_goal_offsets_have_mean_one_over_one_minus_discount():
    s = GoalSampler(long_trajectory(), GoalSampling(discount=0.9, value_p_curgoal=0.0, value_p_trajgoal=1.0,
                                                    value_p_randomgoal=0.0))
    offsets = s.value_goal_indices(np.full(20000, 100), np.random.default_rng(1)) - 100
    assert offsets.min() == 1
    assert abs(offsets.mean() - 10.0) < 0.3


def test_geometric_goals_never_leave_the_trajectory():
    s = GoalSampler(two_trajectories(), GoalSampling(value_p_curgoal=0.0, value_p_trajgoal=1.0, value_p_randomgoal=0.0))
    rng = np.random.default_rng(0)
    idxs = np.array([8, 9, 14, 15] * 500)
    goals = s.value_goal_indices(idxs, rng)
    assert np.all(goals > idxs - 1) and np.all(goals <= s.final_index(idxs))
    assert np.all(goals[idxs == 9] == 9) and np.all(goals[idxs == 15] == 15)


def test_rewards_and_masks_mark_success_exactly_when_goal_is_current_state():
    s = GoalSampler(two_trajectories(), GoalSampling(value_p_curgoal=0.5, value_p_trajgoal=0.5, value_p_randomgoal=0.0))
    b = s.sample(4000, np.random.default_rng(2))
    hit = idx(b["observations"]) == idx(b["value_goals"])
    assert 0.45 < hit.mean() < 0.62  # 0.5 current + geometric draws clipped at the end
    np.testing.assert_array_equal(b["rewards"], np.where(hit, 0.0, -1.0))
    np.testing.assert_array_equal(b["masks"], np.where(hit, 0.0, 1.0))
    np.testing.assert_array_equal(idx(b["next_observations"]), idx(b["observations"]) + 1)


def test_batch_subgoals_follow_the_batch_actor_goal():
    s = GoalSampler(two_trajectories(), GoalSampling(num_subgoals=2, subgoal_steps=3))
    b = s.sample(2000, np.random.default_rng(3))
    t, g, sub = idx(b["observations"]), idx(b["actor_goals"]), idx(b["subgoal_targets"])
    np.testing.assert_array_equal(sub[:, 0], np.minimum(t + 6, g))
    np.testing.assert_array_equal(sub[:, 1], np.minimum(t + 3, g))


def test_rejects_dataset_without_final_terminal_and_bad_probabilities():
    d = two_trajectories()
    d["terminals"][-1] = 0
    with pytest.raises(ValueError, match="terminal"):
        GoalSampler(d, GoalSampling())
    with pytest.raises(ValueError, match="sum to 1"):
        GoalSampler(two_trajectories(), GoalSampling(value_p_curgoal=0.5))


def test_same_seed_same_batch():
    s = GoalSampler(two_trajectories(), GoalSampling(num_subgoals=2, subgoal_steps=2))
    a, b = s.sample(64, np.random.default_rng(7)), s.sample(64, np.random.default_rng(7))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
