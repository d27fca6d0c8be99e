"""`coghp train --warm-start POLICY_DIR`: a new run from an exported policy continues the old curve.

The export writes the networks acting lacks (value, target) in bf16 beside the policy; a warm start
rebuilds the whole agent from both files at the policy's step, with a fresh optimiser."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from coghp_core.checkpoint import build_agent, load_checkpoint
from coghp_core.cli import main as cli
from coghp_core.errors import CheckpointError, ConfigError
from coghp_core.export import acting_state, export, warm_start_agent
from coghp_core.policy_format import WARM_NAME, read_policy, write_policy
from coghp_core.train import TrainSpec, sampler_for, train

ENV = "pointmaze-medium-navigate-v0"
SMALL = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 32, "num_subgoals": 2}


def value_losses(rows: list[dict[str, str]]) -> list[float]:
    return [float(r["value/loss"]) for r in rows]


@pytest.fixture(scope="module")
def source(tiny_pointmaze, tmp_path_factory) -> tuple[Path, Path]:
    """(run, its exported policy): 100 updates, enough to leave the initial losses far behind."""
    out = tmp_path_factory.mktemp("warm")
    run = train(TrainSpec(env_name=ENV, steps=100, dataset_dir=str(tiny_pointmaze), out=str(out / "run"),
                          overrides=SMALL, log_every=10, ckpt_every=1000, threads=1, precision="fp32",
                          tensorboard=False), show_progress=False)
    return run, export(run, out / "policy")


def fixed_batches(agent, dataset_dir: Path, n: int = 4) -> list[dict[str, torch.Tensor]]:
    from coghp_core.data.dataset import load

    _, train_ds, _ = load(ENV, dataset_dir)
    sampler, rng = sampler_for(agent.cfg, train_ds), np.random.default_rng(123)
    return [agent.to_tensors(sampler.sample(64, rng)) for _ in range(n)]


def mean_value_loss(agent, batches) -> float:
    with torch.no_grad():
        return float(np.mean([float(agent.value_loss(b)[0]) for b in batches]))


def test_the_warm_started_agent_is_the_trained_one_not_a_fresh_one(source, tiny_pointmaze):
    run, policy = source
    trained = build_agent(load_checkpoint(run), with_optimizers=False)
    warm, meta = warm_start_agent(policy, {}, seed=7)  # another seed: nothing may come from the init
    assert warm.step == meta.training_step == 100
    fresh = type(trained)(trained.obs_dim, trained.action_dim, trained.cfg, seed=7)
    batches = fixed_batches(trained, tiny_pointmaze)
    trained_loss, warm_loss, fresh_loss = (mean_value_loss(a, batches) for a in (trained, warm, fresh))
    assert abs(warm_loss - trained_loss) < 0.1 * trained_loss  # bf16 value weights: close, not exact
    assert trained_loss < 0.7 * fresh_loss
    # Acting weights come back exactly (the policy's own fp32 file).
    _, acting = read_policy(policy)
    rebuilt = acting_state(warm)
    assert rebuilt.keys() == acting.keys() and all(torch.equal(rebuilt[k], acting[k]) for k in acting)
    for name, tensor in warm.target_heads.state_dict().items():
        assert torch.allclose(tensor, trained.target_heads.state_dict()[name], rtol=1e-2, atol=1e-3)


def test_a_warm_started_run_continues_the_step_count_and_the_curve(source, tiny_pointmaze, tmp_path, capsys):
    run, policy = source
    out = tmp_path / "warm-run"
    assert cli(["train", "--warm-start", str(policy), "--steps", "130", "--dataset-dir", str(tiny_pointmaze),
                "--out", str(out), "--log-every", "10", "--threads", "1", "--no-tensorboard"]) == 0
    with (run / "metrics.csv").open() as f:
        old = list(csv.DictReader(f))
    with (out / "metrics.csv").open() as f:
        new = list(csv.DictReader(f))
    assert [int(r["step"]) for r in new] == [110, 120, 130]  # the step count goes on from the policy's 100
    assert load_checkpoint(out)["step"] == 130
    # The new run's first losses are the old run's late ones, far below a fresh run's first (its rows 10-30).
    first_new, last_old, first_old = (np.mean(value_losses(rows)) for rows in (new, old[-3:], old[:3]))
    assert first_new < 0.7 * first_old and first_new < 1.5 * last_old
    record = json.loads((out / "config.json").read_text())
    assert record["warm_start"]["policy"] == str(policy) and record["warm_start"]["step"] == 100
    assert record["spec"]["env_name"] == ENV and record["config"]["hidden_dims"] == [32, 32]
    assert record["spec"]["warm_start"] == str(policy)


def test_warm_start_refusals_are_one_line(source, tiny_pointmaze, tmp_path, capsys):
    run, policy = source
    with pytest.raises(ConfigError, match="--steps 100 does not go past the policy's 100 training steps"):
        train(TrainSpec(env_name="", steps=100, dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "a"),
                        warm_start=str(policy)), show_progress=False)
    with pytest.raises(ConfigError, match=f"was trained on {ENV}, not pointmaze-large-navigate-v0"):
        train(TrainSpec(env_name="pointmaze-large-navigate-v0", steps=200, dataset_dir=str(tiny_pointmaze),
                        out=str(tmp_path / "b"), warm_start=str(policy)), show_progress=False)
    with pytest.raises(CheckpointError, match="do not fit its config"):
        warm_start_agent(policy, {"hidden_dims": [16, 16]})
    assert cli(["train", "--warm-start", str(policy), "--resume", str(run)]) == 2
    assert "give one of them" in capsys.readouterr().err
    # A policy exported without the snapshot (or before it existed) says how to get one.
    meta, acting = read_policy(policy)
    bare = write_policy(tmp_path / "bare", meta, acting)
    assert not (bare / WARM_NAME).exists()
    with pytest.raises(CheckpointError, match=f"has no {WARM_NAME}"):
        warm_start_agent(bare, {})
    (policy / WARM_NAME).write_bytes((policy / WARM_NAME).read_bytes()[:-8])  # last: it damages the fixture
    with pytest.raises(CheckpointError, match="does not match the SHA-256"):
        warm_start_agent(policy, {})
