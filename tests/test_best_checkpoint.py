"""RUN/best.pt: the checkpoint of the best periodic evaluation, kept across a resume, exported with a card
that says how it was chosen."""
from __future__ import annotations

import json

import pytest
import torch

from coghp_core.checkpoint import load_checkpoint
from coghp_core.export import export
from coghp_core.train import TrainSpec, train

ENV = "pointmaze-medium-navigate-v0"
SMALL = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 32}
SUCCESS_AT = {2: 0.4, 4: 0.8, 6: 0.2, 8: 0.8}  # step 8 ties step 4: the earlier one stays


@pytest.fixture
def fake_evaluate(monkeypatch):
    import coghp_core.evaluate as evaluate_mod

    monkeypatch.setattr(evaluate_mod, "evaluate", lambda agent, env_name, **kw: {
        "overall": SUCCESS_AT[agent.step], "tasks": {t: {"success": SUCCESS_AT[agent.step]} for t in range(1, 6)}})


def flat(tree) -> list[torch.Tensor]:
    """A checkpoint state's floating-point tensors in order."""
    if isinstance(tree, dict):
        return [t for v in tree.values() for t in flat(v)]
    return [tree] if isinstance(tree, torch.Tensor) and tree.is_floating_point() else []


def spec(data, out, steps: int, eval_every: int = 2) -> TrainSpec:
    return TrainSpec(env_name=ENV, steps=steps, dataset_dir=str(data), out=str(out), overrides=dict(SMALL),
                     log_every=1, ckpt_every=2, eval_every=eval_every, eval_episodes=3, threads=1,
                     precision="fp32", tensorboard=False)


def test_best_checkpoint_is_the_best_evaluated_step_and_survives_a_resume(tiny_pointmaze, tmp_path, fake_evaluate):
    run = train(spec(tiny_pointmaze, tmp_path / "run", 6), show_progress=False)
    train(TrainSpec(env_name=ENV, steps=8), resume=str(run), show_progress=False)  # step 6 (0.2) must not win
    best = load_checkpoint(run / "best.pt")
    assert (best["step"], best["best_overall"]) == (4, 0.8)
    assert load_checkpoint(run)["step"] == 8
    # The same weights as a run of the same seed stopped at step 4 (exact batches), not the last step's.
    at4 = load_checkpoint(train(spec(tiny_pointmaze, tmp_path / "at4", 4, eval_every=0), show_progress=False))
    assert all(torch.equal(a, b) for a, b in zip(flat(at4["state"]), flat(best["state"]), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(flat(load_checkpoint(run)["state"]), flat(best["state"])))

    card = (export(run / "best.pt", tmp_path / "policy") / "README.md").read_text()
    assert "- chosen: the best of the run's periodic evaluations (every 2 steps, 3 episodes per task)" in card
    assert "Measured success at step 4 (eval.csv, 3 episode(s) per task)" in card and "| all | 80.0 % |" in card
    assert "--eval-every 2 --eval-episodes 3" in card  # the command that made best.pt says how it chose


def test_overwrite_clears_the_best_checkpoint(tiny_pointmaze, tmp_path, fake_evaluate):
    run = train(spec(tiny_pointmaze, tmp_path / "run", 2), show_progress=False)
    assert (run / "best.pt").exists()
    train(spec(tiny_pointmaze, run, 2, eval_every=0), show_progress=False, overwrite=True)
    assert not (run / "best.pt").exists()


def test_a_resume_can_change_the_evaluation_schedule_without_changing_the_training(tiny_pointmaze, tmp_path,
                                                                                   monkeypatch):
    import coghp_core.evaluate as evaluate_mod

    seen = []  # (step, episodes) of every periodic evaluation

    def fake(agent, env_name, episodes, **kw):
        seen.append((agent.step, episodes))
        return {"overall": 0.5, "tasks": {t: {"success": 0.5} for t in range(1, 6)}}

    monkeypatch.setattr(evaluate_mod, "evaluate", fake)
    run = train(spec(tiny_pointmaze, tmp_path / "run", 4), show_progress=False)
    train(TrainSpec(env_name=ENV, steps=12, eval_every=4, eval_episodes=5), resume=str(run), show_progress=False)
    assert seen == [(2, 3), (4, 3), (8, 5), (12, 5)]  # the old schedule to the checkpoint, the new one after it
    config = json.loads((run / "config.json").read_text())
    assert (config["spec"]["eval_every"], config["spec"]["eval_episodes"], config["spec"]["ckpt_every"]) == (4, 5, 2)
    assert config["schedule_changes"] == [{"step": 4, "eval_every": 4, "eval_episodes": 5}]
    straight = load_checkpoint(train(spec(tiny_pointmaze, tmp_path / "straight", 12, eval_every=0),
                                     show_progress=False))
    assert all(torch.equal(a, b) for a, b in zip(flat(straight["state"]), flat(load_checkpoint(run)["state"]),
                                                 strict=True))
