"""The ant locomotion expert: SAC's losses, the directional task's state, exact resume, the frozen
expert on disk, and the CLI's errors."""
from __future__ import annotations

import copy
import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from coghp_core import cli
from coghp_core.errors import CheckpointError
from coghp_core.expert.locomotion import get_env_state, make_xy_env, set_env_state
from coghp_core.expert.policy import ExpertPolicy
from coghp_core.expert.sac import SAC, SACConfig, TanhGaussianActor
from coghp_core.expert.train_expert import evaluate_expert, train_expert

SMALL = SACConfig(actor_hidden_dims=(16, 16), value_hidden_dims=(16, 16), batch_size=8)


def _batch(n: int = 8, obs_dim: int = 5, act_dim: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"observations": torch.randn(n, obs_dim, generator=g),
            "actions": torch.rand(n, act_dim, generator=g) * 2 - 1,
            "rewards": torch.randn(n, generator=g), "masks": (torch.rand(n, generator=g) > 0.3).float(),
            "next_observations": torch.randn(n, obs_dim, generator=g)}


def test_tanh_gaussian_log_prob_matches_torch_distributions() -> None:
    actor = TanhGaussianActor(5, 3, (16, 16), fc_scale=1.0).double()
    obs = torch.randn(64, 5, dtype=torch.float64)
    gen = torch.Generator().manual_seed(1)
    actions, logp = actor.sample(obs, gen)
    mean, log_std = actor(obs)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Independent(torch.distributions.Normal(mean, log_std.exp()), 1),
        [torch.distributions.TanhTransform()])
    np.testing.assert_allclose(logp.detach(), dist.log_prob(actions).detach(), rtol=1e-6, atol=1e-6)
    assert actions.abs().max() < 1.0
    np.testing.assert_allclose(actor.mode(obs).detach(), torch.tanh(mean).detach())


def test_log_std_is_clipped_to_ogbench_range() -> None:
    actor = TanhGaussianActor(2, 2, (4,), fc_scale=1.0)
    with torch.no_grad():
        actor.log_std.bias.copy_(torch.tensor([50.0, -50.0]))
    _, log_std = actor(torch.zeros(1, 2))
    assert log_std.tolist() == [[2.0, -5.0]]


def test_critic_loss_is_the_soft_min_q_target() -> None:
    sac = SAC(5, 3, SMALL, seed=0)
    with torch.no_grad():
        sac.log_alpha.fill_(math.log(0.3))
        for p in sac.target_critic.parameters():  # make target differ from the online critic
            p.add_(0.1 * torch.randn_like(p))
    b = _batch()
    state = sac.gen.get_state()
    loss, _ = sac.critic_loss(b)
    # by hand, with the same noise
    gen = torch.Generator()
    gen.set_state(state)
    with torch.no_grad():
        mean, log_std = sac.actor(b["next_observations"])
        eps = torch.randn(mean.shape, generator=gen)
        x = mean + log_std.exp() * eps
        a = torch.tanh(x)
        logp = (torch.distributions.Normal(mean, log_std.exp()).log_prob(x).sum(-1)
                - torch.log(1 - a ** 2 + 1e-12).sum(-1))
        q_next = torch.minimum(*sac.target_critic(b["next_observations"], a))
        target = b["rewards"] + 0.99 * b["masks"] * (q_next - 0.3 * logp)
        q = sac.critic(b["observations"], b["actions"])
        expected = ((q - target) ** 2).mean()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-4)


def test_each_loss_reaches_only_its_own_parameters() -> None:
    sac = SAC(5, 3, SMALL, seed=0)
    b = _batch()
    actor_loss, _ = sac.actor_loss(b)
    actor_loss.backward()
    assert all(p.grad is None for p in sac.critic.parameters())  # the actor reads a frozen critic
    assert all(p.grad is not None for p in sac.actor.parameters()) and sac.log_alpha.grad is not None
    sac.opt.zero_grad(set_to_none=True)
    critic_loss, _ = sac.critic_loss(b)
    critic_loss.backward()
    assert all(p.grad is None for p in sac.actor.parameters()) and sac.log_alpha.grad is None
    assert all(p.grad is not None for p in sac.critic.parameters())


def test_temperature_moves_toward_target_entropy() -> None:
    sac = SAC(5, 3, SMALL, seed=0)
    assert sac.target_entropy == -1.5  # -0.5 * dim(A)
    b = _batch()
    _, info = sac.actor_loss(b)
    before = sac.log_alpha.item()
    sac.update(b)
    # entropy above target -> alpha must shrink (and vice versa)
    assert (sac.log_alpha.item() < before) == (info["entropy"].item() > sac.target_entropy)


def test_target_critic_is_polyak_averaged() -> None:
    sac = SAC(5, 3, SMALL, seed=0)
    with torch.no_grad():
        for p in sac.target_critic.parameters():
            p.add_(1.0)
    old_target = [p.clone() for p in sac.target_critic.parameters()]
    sac.update(_batch())
    for t, old, c in zip(sac.target_critic.parameters(), old_target, sac.critic.parameters()):
        torch.testing.assert_close(t, 0.995 * old + 0.005 * c)


def test_directional_task_state_round_trip() -> None:
    env = make_xy_env("ant")
    np.random.seed(3)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (130, 8))
    for a in actions[:90]:
        env.step(a)
    state = copy.deepcopy(get_env_state(env))
    first = [env.step(a) for a in actions[90:]]  # crosses the 100-step direction resample
    set_env_state(env, state)
    again = [env.step(a) for a in actions[90:]]
    for (ob1, r1, *_), (ob2, r2, *_) in zip(first, again):
        assert np.array_equal(ob1, ob2) and r1 == r2
    assert not np.allclose(first[5][0][-2:], first[15][0][-2:])  # the direction did change at step 100


def test_reward_is_displacement_along_the_commanded_direction() -> None:
    env = make_xy_env("ant")
    np.random.seed(0)
    ob, _ = env.reset(seed=0)
    direction = ob[-2:]
    xy = env.unwrapped.data.qpos[:2].copy()
    _, reward, *_ = env.step(np.ones(8))
    assert reward == pytest.approx(float((env.unwrapped.data.qpos[:2] - xy) @ direction))
    assert np.linalg.norm(direction) == pytest.approx(1.0)


def test_training_resumes_exactly(tmp_path: Path) -> None:
    kw = dict(seed_steps=40, eval_every=10 ** 9, ckpt_every=10 ** 9, eval_episodes=1, show_progress=False, cfg=SMALL)
    straight = train_expert(tmp_path / "a", steps=120, **kw)
    train_expert(tmp_path / "b", steps=70, **kw)
    resumed = train_expert(tmp_path / "b", steps=120, resume=True, **kw)
    a, b = straight.sac.state_dict(), resumed.sac.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert np.array_equal(straight.ob, resumed.ob) and straight.i == resumed.i == 120
    assert straight.ep_return == resumed.ep_return


def test_expert_round_trip_and_evaluation(tmp_path: Path) -> None:
    run = train_expert(tmp_path / "run", steps=60, seed_steps=40, eval_every=10 ** 9, ckpt_every=10 ** 9,
                       eval_episodes=1, show_progress=False, cfg=SMALL)
    expert = ExpertPolicy.load(tmp_path / "run" / "expert")  # written at the last step
    assert expert.meta["train_steps"] == 60 and expert.meta["robot"] == "ant"
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert rows[-1]["step"] == "60" and float(rows[-1]["eval_speed"]) == pytest.approx(expert.meta["eval_speed"])
    assert cli.main(["plot", str(tmp_path / "run")]) == 0
    png = tmp_path / "run" / "plots" / "expert-curves.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    obs = np.random.default_rng(0).standard_normal((7, 29)).astype(np.float32)
    np.testing.assert_array_equal(expert.act(obs), run.sac.act(torch.from_numpy(obs), deterministic=True).numpy())
    state = np.random.get_state()
    metrics = evaluate_expert(expert.act, "ant", episodes=1)
    assert np.array_equal(np.random.get_state()[1], state[1])  # evaluation leaves training's RNG alone
    assert metrics["eval_speed"] == pytest.approx(metrics["eval_return"] / (metrics["eval_length"] * 0.1))


def test_corrupt_or_missing_expert_is_a_clear_error(tmp_path: Path, random_ant_expert: Path) -> None:
    with pytest.raises(CheckpointError, match="coghp expert train"):
        ExpertPolicy.load(tmp_path / "nothing")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "expert.json").write_text((random_ant_expert / "expert.json").read_text())
    (bad / "expert.safetensors").write_bytes((random_ant_expert / "expert.safetensors").read_bytes()[:100])
    with pytest.raises(CheckpointError, match="corrupt"):
        ExpertPolicy.load(bad)


def test_cli_refuses_to_overwrite_a_run_and_rejects_corrupt_checkpoints(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "expert-checkpoint.pt").write_bytes(b"not a checkpoint")
    assert cli.main(["expert", "train", "--out", str(out), "--steps", "20000"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert cli.main(["expert", "train", "--out", str(out), "--steps", "20000", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and len(err.strip().splitlines()) == 1
    assert cli.main(["expert", "train", "--out", str(tmp_path / "new"), "--steps", "100"]) == 2
    assert "--seed-steps" in capsys.readouterr().err
