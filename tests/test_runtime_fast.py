"""The runtime's flattened batch-1 CoGHP forward against the eager modules and `CoGHPAgent.act`."""
import numpy as np
import pytest
import torch

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.export import acting_state
from coghp_core.policy_format import FORMAT_VERSION, PolicyMeta, write_policy
from coghp_core.runtime import Policy

SMALL = dict(hidden_dims=(32, 32), decoder_hidden_dims=(16,), feature_dim=8, mixer_hidden=8)


def make_policy_dir(path, obs_dim=3, action_dim=2, **cfg):
    """An exported CoGHP policy with every parameter randomised (LayerNorm affines included)."""
    config = CoGHPConfig(**{**SMALL, **cfg})
    agent = CoGHPAgent(obs_dim, action_dim, config)
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for module in (agent.value, agent.policy, agent.decoder):
            for p in module.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=gen))
    meta = PolicyMeta(
        format_version=FORMAT_VERSION, agent="coghp", env_name="test", obs_dim=obs_dim, goal_dim=obs_dim,
        action_dim=action_dim, num_subgoals=config.num_subgoals, subgoal_steps=config.subgoal_steps,
        feature_dim=config.feature_dim, action_low=(-1.0,) * action_dim, action_high=(1.0,) * action_dim,
        goal_template=(0.0,) * obs_dim, xy_indices=None, config=config.to_dict())
    write_policy(path, meta, acting_state(agent))
    return path, agent


def inputs(n=6, obs_dim=3, seed=0):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-5, 25, obs_dim).astype(np.float32), rng.uniform(-5, 25, obs_dim).astype(np.float32))
            for _ in range(n)]


VARIANTS = [
    dict(),
    dict(gelu="tanh"),  # the tanh approximation (the JAX reference's activation)
    dict(num_subgoals=3, generation_order="forward"),
    dict(num_subgoals=0),
    dict(goal_encoding="separate", num_subgoals=2),
    dict(causal_mixer="none", mixer_layer_norm=False, num_mixer_blocks=2),
    dict(causal_mixer="fixed", gelu="tanh", num_subgoals=2),
    dict(causal_mixer="transposed"),
    dict(subgoal_components=3, num_subgoals=2),  # the mixture subgoal head (branch-stall issue)
]


@pytest.mark.parametrize("cfg", VARIANTS, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()) or "default")
def test_fast_forward_is_bitwise_the_eager_forward_and_the_agent(cfg, tmp_path):
    d, agent = make_policy_dir(tmp_path / "p", **cfg)
    fast, eager = Policy.load(d), Policy.load(d, fast=False)
    assert fast._fast is not None and eager._fast is None
    for i, (obs, goal) in enumerate(inputs()):
        temperature = 0.0 if i < 3 else 0.7
        a = fast.act(obs, goal, temperature, np.random.default_rng(i))
        b = eager.act(obs, goal, temperature, np.random.default_rng(i))
        np.testing.assert_array_equal(a.action, b.action)
        np.testing.assert_array_equal(a.latents, b.latents)
        np.testing.assert_array_equal(a.subgoals, b.subgoals)
        assert a.subgoals.shape == (agent.cfg.num_subgoals, 3)
        if temperature == 0:
            ref = agent.act(torch.from_numpy(obs[None]), torch.from_numpy(goal[None]))
            np.testing.assert_allclose(a.action, ref["actions"][0].numpy(), atol=1e-6)
            np.testing.assert_allclose(a.latents, ref["latents"][0].numpy(), atol=1e-6)
            np.testing.assert_allclose(a.subgoals, ref["subgoals"][0].numpy(), atol=1e-5)


@pytest.mark.parametrize("fast", [True, False])
def test_skipping_the_decoder_changes_nothing_else(fast, tmp_path):
    d, _ = make_policy_dir(tmp_path / "p", num_subgoals=2)
    policy = Policy.load(d, fast=fast)
    for i, (obs, goal) in enumerate(inputs()):
        temperature = 0.0 if i % 2 else 1.0
        full = policy.act(obs, goal, temperature, np.random.default_rng(i))
        lean = policy.act(obs, goal, temperature, np.random.default_rng(i), decode_subgoals=False)
        assert lean.subgoals is None and full.subgoals.shape == (2, 3)
        np.testing.assert_array_equal(lean.action, full.action)
        np.testing.assert_array_equal(lean.latents, full.latents)


def test_inexact_gelu_is_close_and_restores_the_onednn_flag(tmp_path):
    d, _ = make_policy_dir(tmp_path / "p", gelu="none", num_subgoals=2)
    exact, loose = Policy.load(d), Policy.load(d, exact=False)
    before = torch._C._get_mkldnn_enabled()
    for obs, goal in inputs():
        a, b = exact.act(obs, goal), loose.act(obs, goal)
        np.testing.assert_allclose(b.action, a.action, atol=1e-4)
        np.testing.assert_allclose(b.latents, a.latents, atol=1e-4)
    assert torch._C._get_mkldnn_enabled() == before


def test_transformer_policies_fall_back_to_the_eager_modules(tmp_path):
    d, agent = make_policy_dir(tmp_path / "p", backbone="transformer")
    policy = Policy.load(d)
    assert policy._fast is None
    obs, goal = inputs(1)[0]
    ref = agent.act(torch.from_numpy(obs[None]), torch.from_numpy(goal[None]))
    np.testing.assert_allclose(policy.act(obs, goal).action, ref["actions"][0].numpy(), atol=1e-6)
    assert policy.act(obs, goal, decode_subgoals=False).subgoals is None
