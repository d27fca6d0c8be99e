"""coghp-qd: CoGHP whose subgoal advantages come from a learned quasimetric distance (the branch-stall issue)."""
import math

import numpy as np
import pytest
import torch

from coghp_core.agents import get_agent
from coghp_core.agents.coghp import CoGHPAgent
from coghp_core.checkpoint import load_checkpoint
from coghp_core.errors import ConfigError
from coghp_core.rundir import read_log
from coghp_core.train import TrainSpec, train

torch.set_num_threads(1)
G = 0.99
SMALL = {"hidden_dims": (16, 16), "feature_dim": 4, "decoder_hidden_dims": (8,), "batch_size": 16,
         "distance_hidden_dims": (16, 16), "distance_latent_dim": 8, "distance_dim_per_component": 4}


def qd_agent(**kw):
    agent_cls, cfg_cls = get_agent("coghp-qd")
    return agent_cls(2, 2, cfg_cls(**{**SMALL, **kw}), seed=0)


def batch(n: int = 6, h: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 2, generator=g) * 5
    return {"observations": obs, "next_observations": obs + 0.2 * torch.randn(n, 2, generator=g),
            "actions": torch.rand(n, 2, generator=g) * 2 - 1, "value_goals": torch.randn(n, 2, generator=g) * 5,
            "rewards": -torch.ones(n), "masks": torch.ones(n), "actor_goals": torch.randn(n, 2, generator=g) * 5,
            "subgoal_targets": torch.randn(n, h, 2, generator=g) * 5}


@pytest.mark.parametrize("eps", [0.03, 1e6])
def test_distance_step_is_qrls_objective_with_the_batchs_neighbours_as_random_goals(eps):
    agent = qd_agent(distance_eps=eps)
    with torch.no_grad():
        agent.distance_lam.log_value.fill_(math.log(2.0))
        agent.distance.phi.net[-1].weight.mul_(30.0)  # one-step distances above 1: the constraint binds
    b = batch()
    obs, nxt = b["observations"], b["next_observations"]
    with torch.no_grad():
        d = lambda i, y: float(agent.distance(obs[i:i + 1], y[None]))  # noqa: E731
        d_random = [d(i, obs[i - 1]) for i in range(6)]  # row 0's goal is the last row's state
        d_step = [d(i, nxt[i]) for i in range(6)]
    value_before = {k: v.clone() for k, v in agent.value.state_dict().items()}
    log_lam_before = agent.distance_lam.log_value.item()
    info = agent.distance_step(b)
    constraint = sum(max(x - 1, 0.0) ** 2 for x in d_step) / 6
    want = sum(100 * math.log1p(math.exp(5 - x / 100)) for x in d_random) / 6 + 2.0 * constraint
    assert float(info["distance/loss"]) == pytest.approx(want, rel=1e-5)
    assert float(info["distance/d_random"]) == pytest.approx(np.mean(d_random), rel=1e-5)
    assert float(info["distance/d_step"]) == pytest.approx(np.mean(d_step), rel=1e-5)
    assert 1.0 < constraint < 1e6
    # Dual ascent: lambda grows while the constraint is violated beyond eps (0.03), shrinks otherwise (1e6);
    # Adam's first step moves log lambda by lr.
    moved = agent.distance_lam.log_value.item() - log_lam_before
    assert moved == pytest.approx(math.copysign(agent.cfg.lr, constraint - eps), rel=1e-3)
    for k, v in agent.value.state_dict().items():  # the distance step never touches CoGHP's value
        assert torch.equal(v, value_before[k]), k


def test_subgoal_advantage_is_the_discounted_progress_under_the_distance_and_the_action_keeps_coghps():
    agent = qd_agent(num_subgoals=2)
    with torch.no_grad():  # distances of tens of steps, where the discount bends the scale
        agent.distance.phi.net[-1].weight.mul_(30.0)
    b = batch(h=2)
    adv_h, adv_l = agent.advantages(b)
    obs, goals, targets = b["observations"], b["actor_goals"], b["subgoal_targets"]
    with torch.no_grad():
        def v(s, g):  # -(1 - gamma^d) / (1 - gamma), one pair at a time
            return -(1 - G ** float(agent.distance(s[None], g[None]))) / (1 - G)
        want = [[v(targets[r, i], goals[r]) - v(obs[r], goals[r]) for i in range(2)] for r in range(6)]
    np.testing.assert_allclose(adv_h.numpy(), want, rtol=1e-4, atol=1e-4)
    assert len({round(x, 4) for row in want for x in row}) == 12  # every row and subgoal told apart
    torch.testing.assert_close(adv_l, CoGHPAgent.advantages(agent, b)[1])  # A^l is CoGHP's value's


def test_distance_levels_both_takes_the_actions_advantage_from_the_distance_too():
    """A^l = V_d(s', s_1) - V_d(s, s_1), s_1 the nearest subgoal target; A^h as with the subgoal level alone."""
    subgoal_only, both = qd_agent(num_subgoals=2), qd_agent(num_subgoals=2, distance_levels="both")
    with torch.no_grad():
        for agent in (subgoal_only, both):
            agent.distance.phi.net[-1].weight.mul_(30.0)
    b = batch(h=2)
    adv_h, adv_l = both.advantages(b)
    obs, nxt, near = b["observations"], b["next_observations"], b["subgoal_targets"][:, -1]
    with torch.no_grad():
        def v(s, g):
            return -(1 - G ** float(both.distance(s[None], g[None]))) / (1 - G)
        want = [v(nxt[r], near[r]) - v(obs[r], near[r]) for r in range(6)]
    np.testing.assert_allclose(adv_l.numpy(), want, rtol=1e-4, atol=1e-4)
    assert np.abs(want).min() > 1e-3  # a real step of progress or regress on every row, not zeros
    assert not torch.allclose(adv_l, CoGHPAgent.advantages(both, b)[1])  # not the learned value's any more
    torch.testing.assert_close(adv_h, subgoal_only.advantages(b)[0])


def test_config_refuses_a_latent_not_split_into_components():
    with pytest.raises(ConfigError, match="multiple of distance_dim_per_component"):
        qd_agent(distance_latent_dim=10)
    with pytest.raises(ConfigError, match="distance_levels must be subgoal or both, got 'action'"):
        qd_agent(distance_levels="action")
    with pytest.raises(ConfigError, match="distance_eps must be in"):
        get_agent("coghp-qd")[1].from_dict({"distance_eps": 0.0})


@pytest.mark.parametrize("scheme", ["alternating", "joint"])
def test_each_update_steps_the_distance_once_after_coghps_critic(scheme, monkeypatch):
    """Alternating: inside the value step, before the actor's step. Joint (the authors' scheme, no value step):
    after the joint step, so the A^h of that step came from the distance before it."""
    agent = qd_agent(update_scheme=scheme)
    before = {k: v.clone() for k, v in agent.distance.state_dict().items()}
    seen = []
    real = agent.distance_step

    def spy(b):
        seen.append({k: int(o.state_dict()["state"][0]["step"]) if o.state_dict()["state"] else 0
                     for k, o in agent.optimizers.items() if k != "distance"})
        return real(b)

    monkeypatch.setattr(agent, "distance_step", spy)
    info = agent.update({k: v.numpy() for k, v in batch(h=agent.cfg.num_subgoals).items()})
    assert seen == ([{"value": 1, "actor": 0}] if scheme == "alternating" else [{"joint": 1}])
    assert {"distance/loss", "value/loss"} <= set(info)
    assert any(not torch.equal(v, agent.distance.state_dict()[k]) for k, v in before.items())


def test_coghp_qd_trains_coghps_value_bit_for_bit_and_its_own_subgoal_head(tiny_pointmaze, tmp_path):
    """Two `coghp train` runs, same seed: the sampler's draws, the value's initialisation and every value step
    must be coghp's, while the subgoal head follows the distance's weights."""
    small = {k: list(v) if isinstance(v, tuple) else v for k, v in SMALL.items()}
    runs = {}
    for agent in ("coghp", "coghp-qd"):
        overrides = small if agent == "coghp-qd" else {k: v for k, v in small.items() if not k.startswith("distance")}
        runs[agent] = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", agent=agent, steps=5, seed=2,
                                      dataset_dir=str(tiny_pointmaze), out=str(tmp_path / agent), overrides=overrides,
                                      log_every=1, ckpt_every=5, threads=1, precision="fp32", tensorboard=False),
                            show_progress=False)
    plain, payload = load_checkpoint(runs["coghp"])["state"], load_checkpoint(runs["coghp-qd"])
    qd = payload["state"]
    for part in ("value", "target_heads"):
        for name, tensor in plain[part].items():
            assert torch.equal(tensor, qd[part][name]), f"{part}.{name}"
    for p_plain, p_qd in zip(plain["optimizers"]["value"]["state"].values(),
                             qd["optimizers"]["value"]["state"].values()):
        assert all(torch.equal(p_plain[k], p_qd[k]) for k in ("exp_avg", "exp_avg_sq"))
    head = "subgoal_head."
    assert any(not torch.equal(v, qd["policy"][k]) for k, v in plain["policy"].items() if k.startswith(head))
    agent_cls, cfg_cls = get_agent("coghp-qd")
    fresh = agent_cls(2, 2, cfg_cls.from_dict(payload["config"]), seed=2).distance.state_dict()
    assert any(not torch.equal(v, qd["distance"][k]) for k, v in fresh.items())  # the distance was trained
    fields, rows = read_log(runs["coghp-qd"] / "metrics.csv")
    assert len(rows) == 5 and {"distance/loss", "distance/lam"} <= set(fields)


def test_a_coghp_qd_policy_exports_lean_and_acts_as_its_agent(tiny_pointmaze, tmp_path):
    """Only CoGHP's acting networks go into the policy (the distance rides in the warm-start file), and the
    runtime built from qd's config acts as the trained agent does."""
    from coghp_core.checkpoint import build_agent
    from coghp_core.export import export, warm_start_agent
    from coghp_core.policy_format import read_policy
    from coghp_core.runtime import Policy

    small = {k: list(v) if isinstance(v, tuple) else v for k, v in SMALL.items()}
    run = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", agent="coghp-qd", steps=20, seed=1,
                          dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "run"), overrides=small, log_every=10,
                          ckpt_every=20, threads=1, precision="fp32", tensorboard=False), show_progress=False)
    policy_dir = export(run, tmp_path / "policy")
    _, acting = read_policy(policy_dir)
    assert {k.split(".")[0] for k in acting} == {"goal_rep", "policy", "decoder"}
    trained = build_agent(load_checkpoint(run), with_optimizers=False)
    policy = Policy.load(policy_dir)
    rng = np.random.default_rng(0)
    obs, goals = (rng.uniform(-2, 2, (6, trained.obs_dim)).astype(np.float32) for _ in range(2))
    want = trained.act(torch.from_numpy(obs), torch.from_numpy(goals))
    for i in range(len(obs)):
        out = policy.act(obs[i], goals[i])
        np.testing.assert_allclose(out.action, want["actions"][i].numpy(), atol=1e-6)
        np.testing.assert_allclose(out.subgoals, want["subgoals"][i].numpy(), atol=1e-5)
    warm, _ = warm_start_agent(policy_dir, {}, seed=9)
    for name, tensor in trained.distance.state_dict().items():  # bf16 snapshot: close, and not a fresh init
        assert torch.allclose(warm.distance.state_dict()[name], tensor, rtol=1e-2, atol=1e-2), name
