"""Tests that pin the CoGHP method (paper §4, Appendix A; DESIGN.md §4), not just shapes."""
import copy
import math

import pytest
import torch

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.errors import CheckpointError, ConfigError
from coghp_core.nets.mixer import CausalMixer, MixerBlock
from coghp_core.nets.value import polyak_update

OBS, ACT = 4, 2


def small_cfg(**kw) -> CoGHPConfig:
    base = dict(hidden_dims=(32, 32), feature_dim=8, decoder_hidden_dims=(16,), num_subgoals=2, subgoal_steps=3)
    base.update(kw)
    return CoGHPConfig(**base)


def batch(h: int, n: int = 16, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    succ = (torch.rand(n, generator=g) < 0.3).float()
    return {"observations": r(n, OBS), "next_observations": r(n, OBS),
            "actions": torch.rand(n, ACT, generator=g) * 2 - 1,
            "value_goals": r(n, OBS), "rewards": succ - 1, "masks": 1 - succ, "actor_goals": r(n, OBS),
            "subgoal_targets": r(n, h, OBS)}


# ---- causal mixer -------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["learnable", "fixed"])
def test_causal_mixer_blocks_later_tokens(mode):
    mixer = CausalMixer(5, mode)
    if mode == "learnable":
        torch.nn.init.normal_(mixer.weight)  # make every allowed entry matter
    y = torch.randn(3, 5, 6)
    out = mixer(y)
    for i in range(4):
        y2 = y.clone()
        y2[:, i + 1:] += torch.randn_like(y2[:, i + 1:]) * 10  # perturb tokens after i
        out2 = mixer(y2)
        torch.testing.assert_close(out2[:, :i + 1], out[:, :i + 1])
        assert not torch.allclose(out2[:, i + 1:], out[:, i + 1:])


def test_causal_mixer_is_lower_triangular_and_paper_orientation():
    mixer = CausalMixer(4, "learnable")
    with torch.no_grad():
        mixer.weight.copy_(torch.arange(16.0).view(4, 4) + 1)
    m = mixer.matrix()
    assert torch.all(torch.triu(m, 1) == 0)
    y = torch.randn(1, 4, 3)
    # y'_2 = a_20 y_0 + a_21 y_1 + a_22 y_2 (paper's Y' = M Y).
    expected = 9 * y[0, 0] + 10 * y[0, 1] + 11 * y[0, 2]
    torch.testing.assert_close(mixer(y)[0, 2], expected)


def test_transposed_variant_mixes_later_tokens_like_the_reference_code():
    mixer = CausalMixer(4, "transposed")
    y = torch.randn(2, 4, 3)
    y2 = y.clone()
    y2[:, 0] += 5.0  # the first token reaches only itself under M^T
    torch.testing.assert_close(mixer(y2)[:, 1:], mixer(y)[:, 1:])
    assert not torch.allclose(mixer(y2)[:, 0], mixer(y)[:, 0])


def test_fixed_mixer_averages_and_none_is_identity():
    y = torch.randn(2, 3, 4)
    torch.testing.assert_close(CausalMixer(3, "fixed")(y)[:, 2], y.mean(dim=1))
    torch.testing.assert_close(CausalMixer(3, "none")(y), y)


def test_mixer_block_shapes_and_residual():
    block = MixerBlock(5, 8, causal_mixer="none", layer_norm=False)
    for p in block.channel_mlp.parameters():
        torch.nn.init.zeros_(p)
    x = torch.randn(2, 5, 8)
    y = block.token_mlp(x.transpose(1, 2)).transpose(1, 2)
    torch.testing.assert_close(block(x), x + y)


# ---- generation ---------------------------------------------------------------------------------

def test_changing_the_goal_changes_every_subgoal_and_the_action():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=3), seed=0)
    obs = torch.randn(1, OBS)
    a = agent.act(obs, torch.zeros(1, OBS))
    b = agent.act(obs, torch.full((1, OBS), 2.0))
    for i in range(3):
        assert not torch.allclose(a["latents"][0, i], b["latents"][0, i])
        assert not torch.allclose(a["subgoals"][0, i], b["subgoals"][0, i])
    assert not torch.allclose(a["actions"], b["actions"])


def test_teacher_forcing_feeds_target_latents_into_the_slots():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=3), seed=0)
    seen = []
    agent.policy.backbone.register_forward_hook(lambda m, inp, out: seen.append(inp[0].detach().clone()))
    b = batch(3, n=5)
    agent.actor_loss(b)
    tokens = seen[-1].view(4, 5, 6, -1)  # (H + 1 steps, B, T, F)
    with torch.no_grad():
        latents = agent.value.phi(b["observations"].unsqueeze(1).expand(-1, 3, -1), b["subgoal_targets"])
    init = agent.policy.init_tokens.detach()
    for j in range(4):
        torch.testing.assert_close(tokens[j, :, 2:2 + j], latents[:, :j])  # z_H .. generated in order
        torch.testing.assert_close(tokens[j, :, 2 + j:], init[j:].expand(5, -1, -1))


def test_forward_order_generates_the_nearest_subgoal_first():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=2, generation_order="forward"), seed=0)
    seen = []
    agent.policy.backbone.register_forward_hook(lambda m, inp, out: seen.append(inp[0].detach().clone()))
    b = batch(2, n=3)
    agent.actor_loss(b)
    tokens = seen[-1].view(3, 3, 5, -1)
    with torch.no_grad():
        near = agent.value.phi(b["observations"], b["subgoal_targets"][:, -1])
    torch.testing.assert_close(tokens[1, :, 2], near)


def test_autoregressive_generation_matches_teacher_forcing_on_its_own_outputs():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=2), seed=3)
    obs, goal = torch.randn(4, OBS), torch.randn(4, OBS)
    with torch.no_grad():
        e_o, e_g = agent.policy.embed(obs, goal, agent.value)
        means, filled, action = agent.policy.generate(e_o, e_g)
        tf_means, tf_action = agent.policy.teacher_forced(e_o, e_g, filled)
    torch.testing.assert_close(tf_means, means, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(tf_action, action, atol=1e-5, rtol=1e-5)


# ---- losses -------------------------------------------------------------------------------------

def test_value_loss_equals_hand_computed_expectile_loss():
    cfg = small_cfg()
    agent = CoGHPAgent(OBS, ACT, cfg, seed=1)
    with torch.no_grad():  # make target and online differ
        for p in agent.target_heads.parameters():
            p.add_(0.05 * torch.randn_like(p))
    b = batch(2)
    loss, _ = agent.value_loss(b)
    with torch.no_grad():  # V_bar(s, phi([s; g])): target heads over the online phi (Eq. 9)
        rep = lambda s: agent.value.phi(s, b["value_goals"])  # noqa: E731
        nv = agent.target_heads(torch.cat([b["next_observations"], rep(b["next_observations"])], -1)).squeeze(-1)
        cv = agent.target_heads(torch.cat([b["observations"], rep(b["observations"])], -1)).squeeze(-1)
        v = agent.value(b["observations"], b["value_goals"])
    total = 0.0
    for i in range(len(b["rewards"])):
        r, m = b["rewards"][i].item(), b["masks"][i].item()
        q = r + 0.99 * m * min(nv[0, i].item(), nv[1, i].item())
        adv = q - (cv[0, i].item() + cv[1, i].item()) / 2
        w = 0.7 if adv >= 0 else 0.3
        for k in range(2):
            total += w * (r + 0.99 * m * nv[k, i].item() - v[k, i].item()) ** 2 / len(b["rewards"])
    assert loss.item() == pytest.approx(total, rel=1e-5)


def test_actor_loss_equals_hand_computed_awr_loss():
    cfg = small_cfg(num_subgoals=2, subgoal_weight=0.3, subgoal_discount=0.5, action_weight=0.7,
                    subgoal_alpha=2.0, action_alpha=1.5)
    agent = CoGHPAgent(OBS, ACT, cfg, seed=2)
    b = batch(2, n=6)
    loss, _ = agent.actor_loss(b)
    V = lambda s, g: agent.value(s[None], g[None]).mean().item()  # noqa: E731  mean of the two heads
    with torch.no_grad():
        obs, goals, tg = b["observations"], b["actor_goals"], b["subgoal_targets"]
        lat = agent.value.phi(obs.unsqueeze(1).expand(-1, 2, -1), tg)
        e_o, e_g = agent.policy.embed(obs, goals, agent.value)
        sub_means, act_mean = agent.policy.teacher_forced(e_o, e_g, lat)
        dec = agent.decoder(lat)
    n = obs.shape[0]
    expected = 0.0
    for i in range(n):
        for j, weight in enumerate([0.5, 1.0]):  # far (i = 2) then near (i = 1): gamma_h^(i - 1)
            adv = V(tg[i, j], goals[i]) - V(obs[i], goals[i])
            logp = -0.5 * ((sub_means[i, j] - lat[i, j]) ** 2).sum().item() - 0.5 * 8 * math.log(2 * math.pi)
            expected += -0.3 * weight * min(math.exp(2.0 * adv), 100.0) * logp / n
        near = tg[i, 1]
        adv_l = V(b["next_observations"][i], near) - V(obs[i], near)
        logp_a = -0.5 * ((act_mean[i] - b["actions"][i]) ** 2).sum().item() - 0.5 * ACT * math.log(2 * math.pi)
        expected += -0.7 * min(math.exp(1.5 * adv_l), 100.0) * logp_a / n
        expected += ((dec[i] - tg[i]) ** 2).sum().item() / (n * 2)  # mean over batch and subgoals
    assert loss.item() == pytest.approx(expected, rel=1e-4)


def test_action_advantage_uses_the_nearest_target_subgoal():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=2), seed=4)
    b = batch(2, n=8)
    _, adv_l = agent.advantages(b)
    with torch.no_grad():
        near, far = b["subgoal_targets"][:, -1], b["subgoal_targets"][:, 0]
        want = agent.value(b["next_observations"], near).mean(0) - agent.value(b["observations"], near).mean(0)
        other = agent.value(b["next_observations"], far).mean(0) - agent.value(b["observations"], far).mean(0)
    torch.testing.assert_close(adv_l, want, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(adv_l, other)


def test_advantages_from_the_actors_phi_outputs_match_a_fresh_evaluation():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=2), seed=6)
    b = batch(2, n=8)
    with torch.no_grad():
        phi_goal = agent.value.phi(b["observations"], b["actor_goals"])
        phi_near = agent.value.phi(b["observations"], b["subgoal_targets"][:, -1])
    fresh = agent.advantages(b)
    reused = agent.advantages(b, phi_goal, phi_near)
    for a, r in zip(fresh, reused):
        torch.testing.assert_close(r, a, atol=1e-5, rtol=1e-5)
    # Swapping the two latents must change the result (the slots are not interchangeable).
    swapped = agent.advantages(b, phi_near, phi_goal)
    assert not torch.allclose(swapped[1], fresh[1], atol=1e-4)


def test_without_subgoals_the_action_advantage_uses_the_goal():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=0), seed=4)
    b = batch(0, n=8)
    adv_h, adv_l = agent.advantages(b)
    assert adv_h.shape == (8, 0)
    with torch.no_grad():
        g = b["actor_goals"]
        want = agent.value(b["next_observations"], g).mean(0) - agent.value(b["observations"], g).mean(0)
    torch.testing.assert_close(adv_l, want, atol=1e-5, rtol=1e-5)


def test_subgoal_weights_put_one_on_the_nearest_subgoal():
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=3, subgoal_discount=0.8), seed=0)
    torch.testing.assert_close(agent.subgoal_weights(), torch.tensor([0.64, 0.8, 1.0]))


def test_advantage_weights_are_clipped_at_100():
    cfg = small_cfg(num_subgoals=0, action_alpha=1e4, action_weight=1.0)
    agent = CoGHPAgent(OBS, ACT, cfg, seed=5)
    b = batch(0, n=8)
    _, adv_l = agent.advantages(b)
    loss, _ = agent.actor_loss(b)
    with torch.no_grad():
        e_o, e_g = agent.policy.embed(b["observations"], b["actor_goals"], agent.value)
        _, act = agent.policy.teacher_forced(e_o, e_g, torch.zeros(8, 0, 8))
    w = torch.where(adv_l > 0, 100.0, torch.exp(1e4 * adv_l))
    logp = -0.5 * ((act - b["actions"]) ** 2).sum(-1) - math.log(2 * math.pi)
    assert loss.item() == pytest.approx(-(w * logp).mean().item(), rel=1e-4)


# ---- updates ------------------------------------------------------------------------------------

def snapshot(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def same(a: list[torch.Tensor], module: torch.nn.Module) -> bool:
    return all(torch.equal(x, p) for x, p in zip(a, module.parameters()))


def test_alternating_policy_step_leaves_all_of_the_value_function_bit_for_bit_unchanged():
    agent = CoGHPAgent(OBS, ACT, small_cfg(update_scheme="alternating"), seed=0)
    assert set(agent.optimizers) == {"value", "actor"}
    seen = {}
    actor_opt = agent.optimizers["actor"]
    actor_opt.register_step_pre_hook(lambda *_: seen.update(phi=snapshot(agent.value.goal_rep),
                                                            heads=snapshot(agent.value.heads),
                                                            policy=snapshot(agent.policy)))

    def after_actor_step(*_):
        seen["phi_same"] = same(seen["phi"], agent.value.goal_rep)
        seen["heads_same"] = same(seen["heads"], agent.value.heads)
        seen["policy_moved"] = not same(seen["policy"], agent.policy)
        seen["phi_grad_after_actor"] = [p.grad.clone() for p in agent.value.goal_rep.parameters()]

    actor_opt.register_step_post_hook(after_actor_step)
    agent.optimizers["value"].register_step_post_hook(
        lambda *_: seen.update(phi_grad_after_value=[p.grad.clone() for p in agent.value.goal_rep.parameters()]))
    phi0, pol0 = snapshot(agent.value.goal_rep), snapshot(agent.policy)
    agent.update(batch(2))
    assert seen["phi_same"] and seen["heads_same"] and seen["policy_moved"]
    assert not same(phi0, agent.value.goal_rep)  # the value step did move phi
    # No actor gradient reached phi: its .grad is still exactly the value step's.
    assert all(torch.equal(a, b) for a, b in zip(seen["phi_grad_after_value"], seen["phi_grad_after_actor"]))
    phi_ids = {id(p) for p in agent.value.parameters()}
    assert not any(id(p) in phi_ids for g in actor_opt.param_groups for p in g["params"])
    assert not same(pol0, agent.policy)


def test_alternating_value_step_leaves_the_policy_untouched():
    agent = CoGHPAgent(OBS, ACT, small_cfg(), seed=0)
    pol0 = snapshot(agent.policy)
    loss, _ = agent.value_loss(batch(2))
    loss.backward()
    assert all(p.grad is None for p in agent.policy.parameters())
    agent.optimizers["value"].step()
    assert same(pol0, agent.policy)


def test_joint_step_is_one_adam_step_on_the_summed_gradient_from_pre_step_parameters():
    cfg = small_cfg(update_scheme="joint", lr=0.05)  # a step large enough to tell pre- from post-step weights
    agent = CoGHPAgent(OBS, ACT, cfg, seed=0)
    assert list(agent.optimizers) == ["joint"]
    opt = agent.optimizers["joint"]
    params = [p for g in opt.param_groups for p in g["params"]]
    assert len(params) == len({id(p) for p in params})  # every parameter has exactly one optimiser state
    everything = [*agent.value.parameters(), *agent.policy.parameters(), *agent.decoder.parameters()]
    assert {id(p) for p in params} == {id(p) for p in everything}
    b = batch(2)
    v_loss, _ = agent.value_loss(b)
    a_loss, _ = agent.actor_loss(b)
    phi = list(agent.value.goal_rep.parameters())
    g_sum = torch.autograd.grad(v_loss + a_loss, phi, retain_graph=True)
    g_value = torch.autograd.grad(v_loss, phi, retain_graph=True)
    g_actor = torch.autograd.grad(a_loss, phi)
    assert any(ga.abs().sum() > 0 for ga in g_actor)  # actor gradients reach phi under "joint"
    for gs, gv, ga in zip(g_sum, g_value, g_actor):
        torch.testing.assert_close(gs, gv + ga)
    before = snapshot(agent.value.goal_rep)
    heads0, target0 = snapshot(agent.value.heads), snapshot(agent.target_heads)
    agent.update(b)
    # Adam's first step: m_hat = g, v_hat = g^2, so the step is lr * g / (|g| + eps).
    for p0, p1, g in zip(before, agent.value.goal_rep.parameters(), g_sum):
        torch.testing.assert_close(p1, p0 - 0.05 * g / (g.abs() + 1e-8), atol=1e-6, rtol=1e-5)
    # Polyak from the pre-step online heads.
    for t0, t1, o in zip(target0, agent.target_heads.parameters(), heads0):
        torch.testing.assert_close(t1, t0 + cfg.tau * (o - t0), atol=1e-7, rtol=1e-6)


def test_target_value_reads_the_online_phi_and_holds_no_copy_of_it():
    agent = CoGHPAgent(OBS, ACT, small_cfg(), seed=0)
    b = batch(2)
    loss0, _ = agent.value_loss(b)
    assert not any(p is q for p in agent.target_heads.parameters() for q in agent.value.heads.parameters())
    target = lambda: agent.value.target(agent.target_heads, b["observations"], b["value_goals"])  # noqa: E731
    t0 = target()
    with torch.no_grad():
        for p in agent.value.heads.parameters():
            p.add_(1.0)
    torch.testing.assert_close(target(), t0)  # online heads are not the target
    with torch.no_grad():
        for p in agent.value.goal_rep.parameters():
            p.add_(0.1 * torch.randn_like(p))
    assert not torch.allclose(target(), t0, atol=1e-4)  # the online phi is


def test_decoder_gets_no_gradient_into_the_policy_or_phi():
    # Joint scheme: the only one where phi carries gradient in the actor loss, so a missing detach shows.
    agent = CoGHPAgent(OBS, ACT, small_cfg(update_scheme="joint", subgoal_weight=0.0, action_weight=0.0), seed=0)
    loss, info = agent.actor_loss(batch(2))
    assert info["decoder/mse"] > 0
    loss.backward()  # = the decoder loss (+ 0 x the others)
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in agent.value.parameters())
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in agent.policy.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.decoder.parameters())


def test_subgoal_loss_mean_divides_the_summed_subgoal_loss_by_h():
    b = batch(3)
    summed = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=3), seed=0).actor_loss(b)[1]["subgoal/loss"]
    mean_agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=3, subgoal_loss_mean=True), seed=0)
    mean = mean_agent.actor_loss(b)[1]["subgoal/loss"]
    torch.testing.assert_close(mean * 3, summed)


@pytest.mark.parametrize("scheme", ["alternating", "joint"])
def test_checkpoint_round_trip_keeps_the_scheme_optimisers(scheme):
    a = CoGHPAgent(OBS, ACT, small_cfg(update_scheme=scheme), seed=0)
    a.update(batch(2))
    b = CoGHPAgent(OBS, ACT, small_cfg(update_scheme=scheme), seed=1)
    b.load_state_dict(copy.deepcopy(a.state_dict()))  # a checkpoint shares no tensor with the agent
    a.update(batch(2, seed=1))
    b.update(batch(2, seed=1))
    assert same(snapshot(a.value), b.value) and same(snapshot(a.policy), b.policy)
    other = "joint" if scheme == "alternating" else "alternating"
    with pytest.raises(CheckpointError, match="update_scheme"):
        CoGHPAgent(OBS, ACT, small_cfg(update_scheme=other), seed=0).load_state_dict(a.state_dict())


def test_polyak_update_moves_target_by_tau():
    agent = CoGHPAgent(OBS, ACT, small_cfg(), seed=0)
    with torch.no_grad():
        for p in agent.value.parameters():
            p.add_(1.0)
    before = [p.clone() for p in agent.target_heads.parameters()]
    polyak_update(agent.target_heads, agent.value.heads, 0.005)
    for t0, t1, o in zip(before, agent.target_heads.parameters(), agent.value.heads.parameters()):
        torch.testing.assert_close(t1, t0 + 0.005 * (o - t0))


def test_bf16_update_runs_and_keeps_fp32_weights():
    agent = CoGHPAgent(OBS, ACT, small_cfg(precision="bf16"), seed=0)
    info = agent.update(batch(2))
    assert all(torch.isfinite(v) for v in info.values())
    assert all(p.dtype == torch.float32 for p in agent.policy.parameters())


@pytest.mark.parametrize("h", [0, 1, 4])
@pytest.mark.parametrize("backbone,teacher", [("mixer", True), ("transformer", True), ("mixer", False)])
def test_every_variant_updates_and_acts(h, backbone, teacher):
    agent = CoGHPAgent(OBS, ACT, small_cfg(num_subgoals=h, backbone=backbone, teacher_forcing=teacher), seed=0)
    info = agent.update(batch(h))
    assert torch.isfinite(info["action/loss"])
    out = agent.act(torch.randn(3, OBS), torch.randn(3, OBS), temperature=0.0)
    assert out["latents"].shape == (3, h, 8) and out["subgoals"].shape == (3, h, OBS)
    assert out["actions"].abs().max() <= 1.0


def test_config_rejects_unknown_values():
    with pytest.raises(ConfigError, match="causal_mixer"):
        small_cfg(causal_mixer="diagonal").validate()
    with pytest.raises(ConfigError, match="num_subgoals"):
        small_cfg(num_subgoals=11).validate()
    with pytest.raises(ConfigError, match="unknown"):
        CoGHPConfig.from_dict({"num_subgoal": 2})
    with pytest.raises(ConfigError, match="update_scheme"):
        small_cfg(update_scheme="two-adam").validate()
