"""Baselines (GCBC, GCIVL, GCIQL, QRL, CRL, HIQL): losses against hand computation, gradient flow,
OGBench presets, and training + evaluation end to end on the tiny generated dataset."""
import math

import numpy as np
import pytest
import torch

from coghp_core import presets
from coghp_core.agents import get_agent
from coghp_core.agents.common import frozen
from coghp_core.checkpoint import build_agent, load_checkpoint
from coghp_core.data.baseline_sampling import hierarchical_sampler
from coghp_core.errors import ConfigError
from coghp_core.evaluate import evaluate
from coghp_core.nets.quasimetric import IQE, interval_union_length
from coghp_core.train import TrainSpec, make_config, sampler_for, train

torch.set_num_threads(1)
OBS, ACT, N = 3, 2, 6
LOG2PI = math.log(2 * math.pi)
BASELINES = ["gcbc", "gcivl", "gciql", "qrl", "crl", "hiql"]


def tiny(agent: str, **kw) -> dict:
    out = {"actor_hidden_dims": (8, 8)}
    if agent != "gcbc":
        out["value_hidden_dims"] = (8, 8)
    if agent in ("qrl", "crl"):
        out["latent_dim"] = 8
    if agent == "qrl":
        out["dim_per_component"] = 4
    if agent == "hiql":
        out.update(rep_dim=4, decoder_hidden_dims=(8,))
    out.update(kw)
    return out


def make(agent: str, seed: int = 0, **kw):
    agent_cls, cfg_cls = get_agent(agent)
    return agent_cls(OBS, ACT, cfg_cls(**tiny(agent, **kw)), seed=seed)


def batch(seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    succ = torch.tensor([1.0, 0, 0, 1, 0, 0])
    return {"observations": r(N, OBS), "next_observations": r(N, OBS),
            "actions": torch.rand(N, ACT, generator=g) * 2 - 1,
            "value_goals": r(N, OBS), "rewards": succ - 1, "masks": 1 - succ, "actor_goals": r(N, OBS),
            "subgoal_targets": r(N, 1, OBS), "low_actor_goals": r(N, OBS)}


def logp(mean, x) -> float:
    """log N(x; mean, I) by hand."""
    d = len(x)
    return -0.5 * sum((float(m) - float(v)) ** 2 for m, v in zip(mean, x)) - 0.5 * d * LOG2PI


def perturb_targets(agent) -> None:
    with torch.no_grad():
        for p in agent.targets.parameters():
            p.add_(0.05 * torch.randn_like(p))


def ivl_by_hand(value, target, b, goals, gamma, tau) -> float:
    with torch.no_grad():
        nv, cv = target(b["next_observations"], goals), target(b["observations"], goals)
        v = value(b["observations"], goals)
    total = 0.0
    for i in range(N):
        r, m = b["rewards"][i].item(), b["masks"][i].item()
        adv = r + gamma * m * min(nv[0, i].item(), nv[1, i].item()) - (cv[0, i].item() + cv[1, i].item()) / 2
        w = tau if adv >= 0 else 1 - tau
        for k in range(2):
            total += w * (r + gamma * m * nv[k, i].item() - v[k, i].item()) ** 2 / N
    return total


def ddpg_by_hand(q: list[float], means, actions, alpha: float) -> float:
    abs_mean = sum(abs(x) for x in q) / len(q)
    q_loss = -(sum(q) / len(q)) / (abs_mean + 1e-6)
    bc = -alpha * sum(logp(means[i], actions[i]) for i in range(len(q))) / len(q)
    return q_loss + bc


# ---- losses by hand --------------------------------------------------------------------------------

def test_gcbc_loss_is_the_gaussian_negative_log_likelihood():
    agent = make("gcbc")
    b = batch()
    loss, _ = agent.losses(b)
    with torch.no_grad():
        mu = agent.nets["actor"](b["observations"], b["actor_goals"])
    expected = -sum(logp(mu[i], b["actions"][i]) for i in range(N)) / N
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    # With a zero mean the loss is 0.5 E||a||^2 + log(2 pi) (two action dims): plain numbers.
    with torch.no_grad():
        for p in agent.nets["actor"].head.net.net[-1].parameters():
            p.zero_()
    a = b["actions"].numpy().astype(np.float64)
    assert agent.losses(b)[0].item() == pytest.approx(0.5 * (a ** 2).sum(1).mean() + LOG2PI, rel=1e-6)


def test_gcivl_loss_is_ivl_plus_awr_with_alpha_10():
    agent = make("gcivl")
    perturb_targets(agent)
    b = batch(1)
    loss, info = agent.losses(b)
    value = agent.nets["value"]
    expected = ivl_by_hand(value, agent.targets["value"], b, b["value_goals"], 0.99, 0.9)
    assert info["value/loss"] == pytest.approx(expected, rel=1e-5)
    with torch.no_grad():
        mu = agent.nets["actor"](b["observations"], b["actor_goals"])
        nv = value(b["next_observations"], b["actor_goals"]).mean(0)
        cv = value(b["observations"], b["actor_goals"]).mean(0)
    for i in range(N):
        w = min(math.exp(10.0 * (nv[i].item() - cv[i].item())), 100.0)
        expected += -w * logp(mu[i], b["actions"][i]) / N
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_gciql_loss_is_expectile_value_td_critic_and_ddpg_bc():
    agent = make("gciql", alpha=0.5)
    perturb_targets(agent)
    b = batch(2)
    loss, info = agent.losses(b)
    obs, vg, ag, act = b["observations"], b["value_goals"], b["actor_goals"], b["actions"]
    with torch.no_grad():
        qt = agent.targets["critic"](obs, vg, act)
        v = agent.v(obs, vg)
        nv = agent.v(b["next_observations"], vg)
        q = agent.nets["critic"](obs, vg, act)
        mu = agent.nets["actor"](obs, ag)
        q_pi = agent.nets["critic"](obs, ag, mu.clamp(-1, 1)).min(0).values
    v_loss = q_loss = 0.0
    for i in range(N):
        diff = min(qt[0, i].item(), qt[1, i].item()) - v[i].item()
        v_loss += (0.9 if diff >= 0 else 0.1) * diff ** 2 / N
        y = b["rewards"][i].item() + 0.99 * b["masks"][i].item() * nv[i].item()
        q_loss += ((q[0, i].item() - y) ** 2 + (q[1, i].item() - y) ** 2) / N
    a_loss = ddpg_by_hand(q_pi.tolist(), mu, act, 0.5)
    assert info["value/loss"] == pytest.approx(v_loss, rel=1e-5)
    assert info["critic/loss"] == pytest.approx(q_loss, rel=1e-5)
    assert loss.item() == pytest.approx(v_loss + q_loss + a_loss, rel=1e-5)


def union_by_hand(starts, ends) -> float:
    """Merge sorted intervals and add their lengths."""
    total, cur = 0.0, None
    for s, e in sorted(zip(starts, ends)):
        if cur is None or s > cur[1]:
            if cur:
                total += cur[1] - cur[0]
            cur = [s, e]
        else:
            cur[1] = max(cur[1], e)
    return total + (cur[1] - cur[0] if cur else 0.0)


def iqe_by_hand(x, y, per: int, a: float) -> float:
    comps = []
    for c in range(len(x) // per):
        xs, ys = x[c * per:(c + 1) * per], y[c * per:(c + 1) * per]
        comps.append(union_by_hand(xs, [max(u, v) for u, v in zip(xs, ys)]))
    return a * sum(comps) / len(comps) + (1 - a) * max(comps)


def test_iqe_union_of_intervals():
    # Intervals [0, 2], [1, 1.5], [3, 4] and an empty one at 2.5: union length 2 + 1 = 3.
    starts, ends = torch.tensor([0.0, 1.0, 3.0, 2.5]), torch.tensor([2.0, 1.5, 4.0, 2.5])
    assert interval_union_length(starts, ends).item() == pytest.approx(3.0)
    # Two components [3, 1] (0 < 2 only in the first: length 2) and [0.5, 0.5] (4 < 6: [4, 6] and [5, 5.5] -> 2):
    iqe = IQE(dim_per_component=2)
    x, y = torch.tensor([0.0, 3.0, 4.0, 5.0]), torch.tensor([2.0, 1.0, 6.0, 5.5])
    assert iqe(x, y).item() == pytest.approx(0.5 * 2.0 + 0.5 * 2.0)
    assert iqe(y, x).item() == pytest.approx(0.5 * (2.0 + 0.0) / 2 + 0.5 * 2.0)  # asymmetric: [1, 3] only
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        x, y = torch.randn(12, generator=g), torch.randn(12, generator=g)
        assert iqe(x, y).item() == pytest.approx(iqe_by_hand(x.tolist(), y.tolist(), 2, 0.5), abs=1e-5)
        assert iqe(x, x).item() == pytest.approx(0.0)


def test_qrl_loss_is_quasimetric_dual_dynamics_and_ddpg_bc():
    agent = make("qrl", alpha=0.2)
    with torch.no_grad():
        agent.nets["lam"].log_value.fill_(math.log(2.0))
        agent.nets["value"].iqe.alpha_logit.fill_(0.3)
    b = batch(3)
    loss, info = agent.losses(b)
    value = agent.nets["value"]
    a = 1 / (1 + math.exp(-0.3))
    d = lambda x, y: iqe_by_hand(x.tolist(), y.tolist(), 4, a)  # noqa: E731
    with torch.no_grad():
        zs, zn, zg = value.phi(b["observations"]), value.phi(b["next_observations"]), value.phi(b["value_goals"])
        zpred = agent.predict_next(zs, b["actions"])
        mu = agent.nets["actor"](b["observations"], b["actor_goals"])
        za = value.phi(b["actor_goals"])
        zpi = agent.predict_next(zs, mu.clamp(-1, 1))
    d_neg = sum(100 * math.log1p(math.exp(5 - d(zs[i], zg[i]) / 100)) for i in range(N)) / N
    d_pos = sum(max(d(zs[i], zn[i]) - 1, 0.0) ** 2 for i in range(N)) / N
    v_loss = d_neg + 2.0 * d_pos
    lam_loss = 2.0 * (0.05 - d_pos)
    dyn = sum(d(zn[i], zpred[i]) + d(zpred[i], zn[i]) for i in range(N)) / (2 * N)
    a_loss = ddpg_by_hand([-d(zpi[i], za[i]) for i in range(N)], mu, b["actions"], 0.2)
    assert info["value/loss"] == pytest.approx(v_loss, rel=1e-5)
    assert info["dynamics/loss"] == pytest.approx(dyn, rel=1e-5)
    assert loss.item() == pytest.approx(v_loss + lam_loss + dyn + a_loss, rel=1e-5)


def test_crl_loss_is_binary_nce_over_the_batch_and_ddpg_bc():
    agent = make("crl", alpha=0.7)
    b = batch(4)
    loss, info = agent.losses(b)
    critic = agent.nets["critic"]
    with torch.no_grad():
        phi, psi = critic.embed(b["observations"], b["actions"], b["value_goals"])
        mu = agent.nets["actor"](b["observations"], b["actor_goals"])
        phi_pi, psi_a = critic.embed(b["observations"], mu.clamp(-1, 1), b["actor_goals"])
    bce = 0.0
    for e in range(2):
        for i in range(N):
            for j in range(N):
                x = sum(phi[e, i, k].item() * psi[e, j, k].item() for k in range(8)) / math.sqrt(8)
                bce += math.log1p(math.exp(-x)) if i == j else math.log1p(math.exp(x))
    bce /= 2 * N * N
    q = [min(sum(phi_pi[e, i, k].item() * psi_a[e, i, k].item() for k in range(8)) / math.sqrt(8) for e in range(2))
         for i in range(N)]
    assert info["critic/loss"] == pytest.approx(bce, rel=1e-5)
    assert loss.item() == pytest.approx(bce + ddpg_by_hand(q, mu, b["actions"], 0.7), rel=1e-5)


def test_hiql_loss_is_ivl_plus_high_and_low_awr_plus_decoder():
    agent = make("hiql", high_alpha=2.0, low_alpha=1.5)
    perturb_targets(agent)
    b = batch(5)
    loss, info = agent.losses(b)
    value = agent.nets["value"]
    obs, nxt, lg, hg = b["observations"], b["next_observations"], b["low_actor_goals"], b["actor_goals"]
    ht = b["subgoal_targets"][:, 0]
    expected = ivl_by_hand(value, agent.target_value, b, b["value_goals"], 0.99, 0.7)
    V = lambda s, g: value(s[None], g[None]).mean().item()  # noqa: E731  mean of the two heads
    with torch.no_grad():
        low_rep, tgt_rep = value.phi(obs, lg), value.phi(obs, ht)
        act_mu = agent.nets["low_actor"](obs, low_rep)
        rep_mu = agent.nets["high_actor"](obs, hg)
        dec = agent.nets["decoder"](tgt_rep)
    for i in range(N):
        w_low = min(math.exp(1.5 * (V(nxt[i], lg[i]) - V(obs[i], lg[i]))), 100.0)
        expected += -w_low * logp(act_mu[i], b["actions"][i]) / N
        expected += -min(math.exp(2.0 * (V(ht[i], hg[i]) - V(obs[i], hg[i]))), 100.0) * logp(rep_mu[i], tgt_rep[i]) / N
        expected += sum((dec[i, k].item() - ht[i, k].item()) ** 2 for k in range(OBS)) / N
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    assert tgt_rep.norm(dim=-1).allclose(torch.full((N,), 2.0))  # length-normalised to sqrt(rep_dim)


# ---- gradient flow ------------------------------------------------------------------------------

@pytest.mark.parametrize("agent_name,critic", [("gciql", "critic"), ("crl", "critic"), ("qrl", "dynamics")])
def test_ddpg_bc_actor_loss_does_not_train_the_critic(agent_name, critic):
    agent = make(agent_name)
    b = batch(6)
    mean = agent.nets["actor"](b["observations"], b["actor_goals"])
    net = agent.nets[critic]
    with frozen(net):
        if agent_name == "qrl":
            z = agent.nets["value"].phi(b["observations"]).detach()
            q = -agent.nets["value"].iqe(agent.predict_next(z, mean), z)
        elif agent_name == "crl":
            q = net(b["observations"], mean, b["actor_goals"]).min(0).values
        else:
            q = net(b["observations"], b["actor_goals"], mean).min(0).values
    q.mean().backward()
    assert all(p.grad is None for p in net.parameters())
    assert all(p.requires_grad for p in net.parameters())  # restored afterwards
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.nets["actor"].parameters())


def test_hiql_actors_do_not_train_phi_and_target_moves_by_tau_towards_the_pre_step_heads():
    agent = make("hiql", lr=0.05)  # a step large enough to tell pre- from post-step weights
    perturb_targets(agent)
    b = batch(7)
    agent.opt.zero_grad()
    loss, _ = agent.losses(b)
    # Drop the value loss: what is left (actors, decoder) must not reach phi or the value heads.
    from coghp_core.agents.gcivl import ivl_value_loss
    v_loss, _ = ivl_value_loss(agent.nets["value"], agent.target_value, b, b["value_goals"], 0.99, 0.7)
    (loss - v_loss).backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in agent.nets["value"].parameters())
    before = [p.clone() for p in agent.targets.parameters()]
    online = [p.clone() for p in agent.nets["value"].heads.parameters()]
    agent.update(b)
    assert not all(torch.equal(o, p) for o, p in zip(online, agent.nets["value"].heads.parameters()))
    for t0, t1, o in zip(before, agent.targets.parameters(), online):  # OGBench: Polyak on pre-step weights
        torch.testing.assert_close(t1, t0 + 0.005 * (o - t0), atol=1e-7, rtol=1e-6)


def test_hiql_target_value_reads_the_online_phi_and_has_no_copy_of_it():
    agent = make("hiql")
    perturb_targets(agent)
    b = batch(8)
    s, g = b["observations"], b["value_goals"]
    t0 = agent.target_value(s, g)
    assert all("goal_rep" not in name for name, _ in agent.targets.named_parameters())
    with torch.no_grad():
        for p in agent.nets["value"].heads.parameters():  # the online heads do not enter the target
            p.add_(1.0)
    torch.testing.assert_close(agent.target_value(s, g), t0)
    with torch.no_grad():
        for p in agent.nets["value"].goal_rep.parameters():  # the online phi does
            p.add_(0.1 * torch.randn_like(p))
    assert not torch.allclose(agent.target_value(s, g), t0, atol=1e-4)


def test_hiql_sampler_low_goals_clip_at_trajectory_end_high_targets_at_goal():
    # Two trajectories of 10 states each; observations are their own indices.
    obs = np.arange(20, dtype=np.float32)[:, None].repeat(3, 1)
    terminals = np.zeros(20, np.float32)
    terminals[[9, 19]] = 1
    ds = {"observations": obs, "next_observations": obs, "actions": np.zeros((20, 2), np.float32),
          "terminals": terminals}
    cfg = get_agent("hiql")[1](subgoal_steps=4)
    sampler = hierarchical_sampler(cfg, ds)
    idxs = np.array([0, 3, 7, 12, 18, 19])
    b = sampler.sample(6, np.random.default_rng(0), idxs)
    low = b["low_actor_goals"][:, 0].astype(int)
    assert low.tolist() == [4, 7, 9, 16, 19, 19]
    goal = b["actor_goals"][:, 0].astype(int)
    target = b["subgoal_targets"][:, 0, 0].astype(int)
    assert (target == np.minimum(idxs + 4, goal)).all()
    assert ((goal > idxs) | (idxs == np.array([9, 9, 9, 19, 19, 19]))).all()


def test_value_goal_rules_follow_ogbench():
    def probs(name):
        cfg = get_agent(name)[1]()
        return cfg.value_p_curgoal, cfg.value_p_trajgoal, cfg.value_p_randomgoal

    assert probs("qrl") == (0.0, 0.0, 1.0)  # QRL: random goals only
    assert probs("crl") == (0.0, 1.0, 0.0)  # CRL: geometric future goals only
    assert probs("gcivl") == probs("gciql") == probs("hiql") == (0.2, 0.5, 0.3)


# ---- presets ------------------------------------------------------------------------------------

def test_ogbench_presets_per_environment():
    r = presets.resolve
    assert r("gcivl", "pointmaze-medium-navigate-v0", "paper") == {"alpha": 10.0}
    assert r("gciql", "pointmaze-large-navigate-v0", "paper") == {"alpha": 0.003}
    assert r("qrl", "pointmaze-giant-navigate-v0", "paper") == {"alpha": 0.0003, "discount": 0.995}
    assert r("crl", "pointmaze-medium-navigate-v0", "paper") == {"alpha": 0.03}
    assert r("hiql", "pointmaze-giant-navigate-v0", "paper") == {"high_alpha": 3.0, "low_alpha": 3.0,
                                                                 "subgoal_steps": 25, "discount": 0.995}
    assert r("hiql", "cube-double-noisy-v0", "paper")["subgoal_steps"] == 10
    assert r("gciql", "cube-single-noisy-v0", "paper") == {"alpha": 0.03}
    assert r("crl", "scene-play-v0", "paper") == {"alpha": 3.0}
    assert r("gcbc", "pointmaze-giant-navigate-v0", "paper") == {}
    with pytest.raises(ConfigError, match="actor_p_randomgoal"):
        r("gcivl", "pointmaze-medium-stitch-v0", "paper")
    with pytest.raises(ConfigError, match="ablation"):
        r("hiql", "pointmaze-medium-navigate-v0", "ablation-transformer")


def test_coghp_ablation_presets_sit_on_top_of_paper():
    paper = presets.resolve("coghp", "pointmaze-large-navigate-v0", "paper")
    for name, switch in presets.ABLATIONS.items():
        got = presets.resolve("coghp", "pointmaze-large-navigate-v0", name)
        assert got == dict(paper, **switch)
        make_config(TrainSpec(env_name="pointmaze-large-navigate-v0", preset=name))  # a valid CoGHPConfig
    assert presets.resolve("coghp", "cube-double-noisy-v0", "ablation-no-causal")["causal_mixer"] == "none"


def test_configs_round_trip_and_reject_bad_values():
    for name in BASELINES:
        cfg = get_agent(name)[1](**tiny(name))
        assert type(cfg).from_dict(cfg.to_dict()) == cfg
        with pytest.raises(ConfigError, match="unknown"):
            type(cfg).from_dict({"not_a_key": 1})
    with pytest.raises(ConfigError, match="sum to 1"):
        get_agent("gcivl")[1](value_p_curgoal=0.5).validate()
    with pytest.raises(ConfigError, match="multiple"):
        get_agent("qrl")[1](latent_dim=10).validate()


# ---- end to end on the tiny dataset --------------------------------------------------------------

@pytest.mark.parametrize("name", BASELINES)
def test_each_baseline_trains_checkpoints_and_evaluates(name, tiny_pointmaze, tmp_path):
    env = "pointmaze-medium-navigate-v0"
    spec = TrainSpec(env_name=env, agent=name, steps=4, dataset_dir=str(tiny_pointmaze), out=str(tmp_path / name),
                     overrides=dict(tiny(name), batch_size=16), log_every=2, ckpt_every=2, threads=1)
    run = train(spec, show_progress=False)
    payload = load_checkpoint(run)
    assert payload["agent"] == name and payload["step"] == 4
    agent = build_agent(payload, with_optimizers=False)
    tiny_data = {"observations": np.zeros((3, 2), np.float32), "next_observations": np.zeros((3, 2), np.float32),
                 "actions": np.zeros((3, 2), np.float32), "terminals": np.array([0, 0, 1.0])}
    b = dict(sampler_for(agent.cfg, tiny_data).sample(2, np.random.default_rng(0)))
    assert np.isfinite(list(agent.update(b).values())).all()
    res = evaluate(agent, env, tasks=[1], episodes=1, show_progress=False)
    assert 0.0 <= res["overall"] <= 1.0 and res["env_steps"] > 0
    out = agent.act(torch.zeros(2, 2), torch.ones(2, 2))
    assert out["actions"].shape == (2, 2) and out["actions"].abs().max() <= 1
    h = 1 if name == "hiql" else 0
    assert out["subgoals"].shape == (2, h, 2)


# ---- CoGHP with a separate low-level actor (ablation) -------------------------------------------

def separate_agent(seed=0):
    agent_cls, cfg_cls = get_agent("coghp-separate")
    cfg = cfg_cls(hidden_dims=(8, 8), feature_dim=4, decoder_hidden_dims=(8,), num_subgoals=2, subgoal_steps=3,
                  low_actor_weight=0.7, action_alpha=1.5)
    return agent_cls(OBS, ACT, cfg, seed=seed)


def test_separate_actor_loss_is_coghp_subgoal_loss_plus_awr_of_the_low_actor():
    from coghp_core.agents.coghp import CoGHPAgent

    agent = separate_agent()
    b = dict(batch(8), subgoal_targets=torch.randn(N, 2, OBS, generator=torch.Generator().manual_seed(9)))
    loss, info = agent.actor_loss(b)
    coghp_part, coghp_info = CoGHPAgent.actor_loss(agent, b)
    assert float(coghp_info["action/loss"]) == 0.0  # the mixer's action slot is not trained
    V = lambda s, g: agent.value(s[None], g[None]).mean().item()  # noqa: E731
    with torch.no_grad():
        near = b["subgoal_targets"][:, -1]
        z1 = agent.value.phi(b["observations"], near)
        mu = agent.low_actor(torch.cat([b["observations"], z1], -1))
    low = 0.0
    for i in range(N):
        adv = V(b["next_observations"][i], near[i]) - V(b["observations"][i], near[i])
        low += -0.7 * min(math.exp(1.5 * adv), 100.0) * logp(mu[i], b["actions"][i]) / N
    assert loss.item() == pytest.approx(coghp_part.item() + low, rel=1e-5)
    assert float(info["low_actor/loss"]) == pytest.approx(low, rel=1e-5)


def test_separate_actor_acts_from_the_generated_nearest_subgoal():
    agent = separate_agent()
    obs, goals = torch.randn(3, OBS), torch.randn(3, OBS)
    out = agent.act(obs, goals)
    with torch.no_grad():
        want = agent.low_actor(torch.cat([obs, out["latents"][:, -1]], -1)).clamp(-1, 1)
    torch.testing.assert_close(out["actions"], want)
    assert out["subgoals"].shape == (3, 2, OBS)
    with pytest.raises(ConfigError, match="num_subgoals"):
        get_agent("coghp-separate")[1](num_subgoals=0).validate()


def test_separate_actor_trains_and_reloads(tiny_pointmaze, tmp_path):
    spec = TrainSpec(env_name="pointmaze-medium-navigate-v0", agent="coghp-separate", steps=3,
                     dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "sep"), log_every=1, ckpt_every=3, threads=1,
                     overrides={"hidden_dims": [16], "decoder_hidden_dims": [8], "batch_size": 16})
    run = train(spec, show_progress=False)
    payload = load_checkpoint(run)
    agent = build_agent(payload)
    assert payload["config"]["action_weight"] == 0.0 and payload["config"]["subgoal_steps"] == 25  # paper preset
    for k, v in payload["state"]["low_actor"].items():
        assert torch.equal(agent.low_actor.state_dict()[k], v)
