"""The multimodal subgoal head (a mixture of Gaussians, beyond the paper) and subgoal noise at acting."""
import math

import numpy as np
import pytest
import torch

from test_coghp_agent import ACT, OBS, batch  # the agent tests' random batches

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.errors import ConfigError
from coghp_core.nets.heads import GaussianHead, MixtureHead, gaussian_log_prob, mixture_log_prob, mixture_select


def cfg(**kw) -> CoGHPConfig:
    base = dict(hidden_dims=(32, 32), feature_dim=8, decoder_hidden_dims=(16,), num_subgoals=2, subgoal_steps=3,
                subgoal_components=3)
    return CoGHPConfig(**{**base, **kw})


def test_mixture_log_prob_by_hand():
    means = torch.tensor([[[0.0, 0.0], [2.0, -1.0]]])
    stds = np.array([[0.5, 2.0], [1.0, 0.25]])
    log_stds = torch.tensor(np.log(stds), dtype=torch.float32)[None]
    logits = torch.tensor([[0.5, -0.5]])
    x = np.array([1.0, 0.5])
    w = np.exp([0.5, -0.5]) / np.exp([0.5, -0.5]).sum()
    dens = [np.prod(np.exp(-0.5 * ((x - m) / s) ** 2) / (np.sqrt(2 * math.pi) * s))
            for m, s in zip(([0, 0], [2, -1]), stds)]
    got = mixture_log_prob(means, log_stds, logits, torch.tensor(x[None], dtype=torch.float32)).item()
    assert got == pytest.approx(math.log(w @ dens), rel=1e-5)
    # One unit-std component is the Gaussian head's log-likelihood.
    one = mixture_log_prob(means[:, :1], torch.zeros(1, 1, 2), logits[:, :1],
                           torch.tensor(x[None], dtype=torch.float32))
    torch.testing.assert_close(one, gaussian_log_prob(means[:, 0], torch.tensor(x[None], dtype=torch.float32)))


def test_mode_selection_takes_the_heaviest_component_and_sampling_follows_the_weights():
    means = torch.tensor([[[0.0, 0.0], [5.0, 5.0]]]).expand(4000, -1, -1)
    log_stds = torch.log(torch.tensor([[[0.5, 0.5], [2.0, 2.0]]])).expand(4000, -1, -1)
    logits = torch.tensor([[math.log(0.25), math.log(0.75)]]).expand(4000, -1)
    torch.testing.assert_close(mixture_select(means[:1], log_stds[:1], logits[:1]), torch.tensor([[5.0, 5.0]]))
    drawn = mixture_select(means, log_stds, logits, temperature=0.1, generator=torch.Generator().manual_seed(0))
    heavy = drawn[:, 0] > 2.5
    assert heavy.float().mean().item() == pytest.approx(0.75, abs=0.03)
    # Temperature scales each component's own std: 0.1 x 2.0 for the heavy one, 0.1 x 0.5 for the light one.
    assert (drawn[heavy] - 5.0).std().item() == pytest.approx(0.2, rel=0.1)
    assert drawn[~heavy].std().item() == pytest.approx(0.05, rel=0.1)


def test_awr_fit_on_two_modes_keeps_both_where_the_gaussian_blends_them():
    """A branch: 2/3 of the relabelled targets go north (+y), 1/3 south, with equal AWR weights."""
    torch.manual_seed(0)
    targets = torch.tensor([[0.0, 1.0]] * 2 + [[0.0, -1.0]]).repeat(64, 1)
    targets = targets + 0.05 * torch.randn_like(targets)
    h = torch.ones(len(targets), 4)
    mix, gauss = MixtureHead(4, (32,), 2, components=2), GaussianHead(4, (32,), 2)
    for head, logp in ((mix, lambda: mixture_log_prob(*mix(h), targets)),
                       (gauss, lambda: gaussian_log_prob(gauss(h), targets))):
        opt = torch.optim.Adam(head.parameters(), lr=1e-3)
        for _ in range(800):
            opt.zero_grad()
            (-logp().mean()).backward()
            opt.step()
    with torch.no_grad():
        z_mix = mixture_select(*mix(h[:1]))[0]
        z_gauss = gauss(h[:1])[0]
    assert z_mix[1].item() == pytest.approx(1.0, abs=0.1)  # the heavier mode, not a blend
    assert abs(z_gauss[1].item() - 1 / 3) < 0.1  # the paper's head: the mean of the two modes


def test_agent_actor_loss_uses_the_mixture_likelihood():
    agent = CoGHPAgent(OBS, ACT, cfg(subgoal_weight=0.5, subgoal_discount=0.5), seed=0)
    b = batch(2)
    _, info = agent.actor_loss(b)
    with torch.no_grad():
        obs, goals, tg = b["observations"], b["actor_goals"], b["subgoal_targets"]
        lat = agent.value.phi(obs.unsqueeze(1).expand(-1, 2, -1), tg)
        e_o, e_g = agent.policy.embed(obs, goals, agent.value)
        (means, log_stds, logits), _ = agent.policy.teacher_forced_heads(e_o, e_g, lat)
        adv_h, _ = agent.advantages(b)
    w = torch.exp(3.0 * adv_h).clamp(max=100.0)
    expected = 0.0
    for j, gamma in enumerate([0.5, 1.0]):
        for i in range(len(obs)):
            p = torch.softmax(logits[i, j], -1)
            s = torch.exp(log_stds[i, j])
            dens = (torch.exp(-0.5 * ((means[i, j] - lat[i, j]) / s) ** 2) / (math.sqrt(2 * math.pi) * s)).prod(-1)
            expected += -0.5 * gamma * w[i, j].item() * math.log((p * dens).sum().item()) / len(obs)
    assert info["subgoal/loss"].item() == pytest.approx(expected, rel=1e-4)


def test_agent_with_a_mixture_head_updates_and_acts_through_its_heaviest_component():
    agent = CoGHPAgent(OBS, ACT, cfg(), seed=0)
    info = agent.update(batch(2))
    assert torch.isfinite(info["subgoal/loss"])
    obs, goal = torch.randn(3, OBS), torch.randn(3, OBS)
    out = agent.act(obs, goal)
    with torch.no_grad():
        e_o, e_g = agent.policy.embed(obs, goal, agent.value)
        hid = agent.policy.backbone(agent.policy.tokens(e_o, e_g, e_o.new_zeros(3, 0, 8)))[:, 2]
        means, _, logits = agent.policy.subgoal_head(hid)
    heaviest = means[torch.arange(3), logits.argmax(-1)]
    torch.testing.assert_close(out["latents"][:, 0], heaviest)  # z_H, the first generated


def test_config_needs_teacher_forcing_for_a_mixture():
    with pytest.raises(ConfigError, match="teacher_forcing"):
        cfg(teacher_forcing=False).validate()
    with pytest.raises(ConfigError, match="subgoal_components"):
        cfg(subgoal_components=0).validate()


def test_subgoal_noise_reaches_later_subgoals_and_the_action():
    agent = CoGHPAgent(OBS, ACT, cfg(subgoal_components=1, num_subgoals=2), seed=0)
    obs, goal = torch.randn(2, OBS), torch.randn(2, OBS)
    clean = agent.act(obs, goal)
    noisy = agent.act(obs, goal, generator=torch.Generator().manual_seed(1), subgoal_noise=0.5)
    again = agent.act(obs, goal, generator=torch.Generator().manual_seed(1), subgoal_noise=0.5)
    torch.testing.assert_close(noisy["actions"], again["actions"])
    # z_H (row 0, generated first) carries the noise: z_1's step saw the noisy z_H.
    assert (noisy["latents"][:, 0] - clean["latents"][:, 0]).abs().max() > 0.1
    assert not torch.allclose(noisy["actions"], clean["actions"])
    torch.testing.assert_close(agent.act(obs, goal, subgoal_noise=0.0)["actions"], clean["actions"])
