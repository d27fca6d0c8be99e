"""The exported-policy format (coghp_core/policy_format.py): every policy.json field is checked on load,
exports are atomic and checksummed, and policy directories are first-class for eval, plot and the card."""
from __future__ import annotations

import copy
import errno
import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from coghp_core.checkpoint import load_checkpoint, save_checkpoint
from coghp_core.cli import main as cli
from coghp_core.errors import CheckpointError
from coghp_core.export import export
from coghp_core.runtime import Policy
from coghp_core.train import TrainSpec, train

ENV = "pointmaze-medium-navigate-v0"
SMALL = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 32}


@pytest.fixture(scope="module")
def run_and_policy(tiny_pointmaze, tmp_path_factory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("fmt")
    run = train(TrainSpec(env_name=ENV, steps=2, dataset_dir=str(tiny_pointmaze), out=str(out / "run"),
                          overrides=SMALL, log_every=1, ckpt_every=2, threads=1, precision="fp32", tensorboard=False),
                show_progress=False)
    return run, export(run, out / "policy")


def edited_copy(src: Path, dst: Path, edit) -> Path:
    shutil.copytree(src, dst)
    meta = json.loads((dst / "policy.json").read_text())
    edit(meta)
    (dst / "policy.json").write_text(json.dumps(meta))
    return dst


def setter(key, value):
    return lambda m: m.__setitem__(key, value)


BAD_FIELDS = [
    ("bounds longer than action_dim", setter("action_low", [-1.0] * 3), "action_low has 3 values, action_dim is 2"),
    ("bounds shorter", setter("action_high", [1.0]), "action_high has 1 values"),
    ("bounds swapped", lambda m: m.update(action_low=[1.0, 1.0], action_high=[-1.0, -1.0]), "below action_high"),
    ("infinite bound", setter("action_high", [float("inf"), 1.0]), "action_high must be a list of finite numbers"),
    ("xy out of range", setter("xy_indices", [0, 5]), "xy_indices must be two different indices in 0..1"),
    ("negative xy", setter("xy_indices", [-1, 0]), "xy_indices must be two"),
    ("fractional xy", setter("xy_indices", [0.5, 1]), "xy_indices must be a list of integers"),
    ("one xy", setter("xy_indices", [0]), "xy_indices must be two"),
    ("string dim", setter("obs_dim", "2"), "obs_dim must be an integer"),
    ("goal_dim differs", setter("goal_dim", 3), "goal_dim 3 differs from obs_dim 2"),
    ("short goal template", setter("goal_template", [0.0]), "goal_template has 1 values"),
    ("wrong H", setter("num_subgoals", 2), "num_subgoals 2, its networks make 1"),
    ("wrong action_dim", lambda m: m.update(action_dim=3, action_low=[-1.0] * 3, action_high=[1.0] * 3),
     "policy weights do not match"),
    ("missing field", lambda m: m.pop("feature_dim"), "lacks feature_dim"),
    ("old format", setter("format_version", 1), "policy format 1, this coghp reads 2"),
    ("bad config", lambda m: m["config"].update(num_subgoals="two"), "num_subgoals must be an integer"),
    ("config not an object", setter("config", [1, 2]), "config must be an object"),
]


@pytest.mark.parametrize("edit, fragment", [b[1:] for b in BAD_FIELDS], ids=[b[0] for b in BAD_FIELDS])
def test_every_policy_json_field_is_checked_with_a_one_line_error(run_and_policy, tmp_path, edit, fragment):
    bad = edited_copy(run_and_policy[1], tmp_path / "p", edit)
    with pytest.raises(CheckpointError) as exc:
        Policy.load(bad)
    assert fragment in str(exc.value) and "\n" not in str(exc.value)


def test_the_real_policy_loads_and_acts_within_bounds(run_and_policy):
    policy = Policy.load(run_and_policy[1])
    out = policy.act(np.array([1.0, 2.0], np.float32), np.array([15.0, 9.0], np.float32))
    assert out.action.shape == (2,) and np.all(np.abs(out.action) <= 1.0)


def test_a_flipped_byte_in_the_weights_is_caught_by_the_checksum(run_and_policy, tmp_path):
    pol = shutil.copytree(run_and_policy[1], tmp_path / "p")
    data = bytearray((pol / "weights.safetensors").read_bytes())
    data[-7] ^= 0x01  # inside the last tensor's values: safetensors itself would load it
    (pol / "weights.safetensors").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="does not match the SHA-256"):
        Policy.load(pol)


def test_nan_weights_in_a_policy_are_refused(run_and_policy, tmp_path):
    pol = shutil.copytree(run_and_policy[1], tmp_path / "p")
    state = load_file(str(pol / "weights.safetensors"))
    state["policy.init_tokens"][0, 0] = float("nan")
    save_file(state, str(pol / "weights.safetensors"))
    meta = json.loads((pol / "policy.json").read_text())
    meta["weights_sha256"] = hashlib.sha256((pol / "weights.safetensors").read_bytes()).hexdigest()
    (pol / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"NaN or inf weights \(policy.init_tokens\)"):
        Policy.load(pol)


def test_export_refuses_a_run_whose_dimensions_disagree_with_the_env(run_and_policy, tmp_path, capsys):
    """A run trained on 3-D actions for pointmaze (2-D) would make a policy whose bounds do not fit."""
    from coghp_core.agents import get_agent

    payload = load_checkpoint(run_and_policy[0])
    agent_cls, cfg_cls = get_agent("coghp")
    agent = agent_cls(2, 3, cfg_cls.from_dict(payload["config"]))
    bad = dict({k: v for k, v in payload.items() if k != "format_version"}, action_dim=3, state=agent.state_dict())
    (tmp_path / "run").mkdir()
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", bad)
    assert cli(["export", str(tmp_path / "run"), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "3-D actions, but pointmaze-medium-navigate-v0 has 2 and 2" in err and "\n" not in err.strip()
    assert not (tmp_path / "p").exists()


def test_a_failed_re_export_leaves_the_deployed_policy_intact(run_and_policy, tmp_path, monkeypatch):
    deployed = shutil.copytree(run_and_policy[1], tmp_path / "deployed")
    (deployed / "notes.txt").write_text("kept")
    before = {p.name: p.read_bytes() for p in deployed.iterdir()}
    real_replace = os.replace

    def disk_full_at_policy_json(src, dst, *a, **k):
        if str(dst).endswith("policy.json"):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real_replace(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", disk_full_at_policy_json)
    with pytest.raises(OSError):
        export(run_and_policy[0], deployed)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in deployed.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deployed"]  # no temporary directory left behind
    Policy.load(deployed)
    export(run_and_policy[0], deployed)  # a successful re-export keeps files it does not own
    assert (deployed / "notes.txt").read_text() == "kept"


def test_export_refuses_a_folder_that_is_not_a_policy(run_and_policy, tmp_path):
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "thesis.tex").write_text("precious")
    with pytest.raises(CheckpointError, match="not a policy directory"):
        export(run_and_policy[0], tmp_path / "home")
    assert sorted(p.name for p in (tmp_path / "home").iterdir()) == ["thesis.tex"]


def test_eval_of_a_policy_directory_matches_eval_of_its_run(run_and_policy, tmp_path, capsys):
    run, policy = run_and_policy
    for source, name in ((run, "run.json"), (policy, "policy.json")):
        assert cli(["eval", str(source), "--episodes", "2", "--tasks", "1,4", "--json", str(tmp_path / name)]) == 0
    a, b = (json.loads((tmp_path / n).read_text()) for n in ("run.json", "policy.json"))
    assert a["tasks"] == b["tasks"] and a["step"] == b["step"] == 2 and a["env_steps"] == b["env_steps"]


def test_eval_refuses_a_policy_whose_bounds_do_not_fit_its_env(run_and_policy, tmp_path, capsys):
    bad = edited_copy(run_and_policy[1], tmp_path / "p", lambda m: m.update(action_low=[-2.0] * 2,
                                                                          action_high=[2.0] * 2))
    Policy.load(bad)  # a consistent policy.json on its own
    assert cli(["eval", str(bad), "--episodes", "1", "--tasks", "1"]) == 2
    err = capsys.readouterr().err
    assert "does not fit pointmaze-medium-navigate-v0" in err and "[-2.0, 2.0]^2" in err and "[-1.0, 1.0]^2" in err


def test_eval_batched_policy_acts_like_the_runtime(run_and_policy):
    policy = Policy.load(run_and_policy[1])
    rng = np.random.default_rng(0)
    obs, goals = rng.uniform(-5, 25, (4, 2)).astype(np.float32), rng.uniform(-5, 25, (4, 2)).astype(np.float32)
    batch = policy.act_batch(obs, goals)
    for i in range(4):
        one = policy.act(obs[i], goals[i])
        np.testing.assert_allclose(batch["actions"][i], one.action, atol=1e-6)
        np.testing.assert_allclose(batch["subgoals"][i], one.subgoals, atol=1e-5)


def test_plot_draws_rollouts_of_a_policy_directory(run_and_policy, tmp_path, capsys):
    pol = shutil.copytree(run_and_policy[1], tmp_path / "p")
    assert cli(["plot", str(pol), "--tasks", "2", "--every", "500"]) == 0
    assert sorted(p.name for p in (pol / "plots").iterdir()) == ["rollout_task2.png"]


def test_policy_card_names_what_made_the_policy_and_how_well_it_did(run_and_policy, tmp_path):
    run = shutil.copytree(run_and_policy[0], tmp_path / "run")
    card = (export(run, tmp_path / "p") / "README.md").read_text()
    assert f"# coghp policy for {ENV}" in card and "Not evaluated" in card
    for line in ("- preset: paper", "- update scheme: alternating", "- training steps: 2",
                 f"coghp train --env {ENV} --agent coghp --preset paper --steps 2",
                 "--set 'hidden_dims=[32, 32]'", f"coghp export {run} --out {tmp_path / 'p'}"):
        assert line in card, line
    tasks = {str(t): {"success": s} for t, s in zip(range(1, 6), (1.0, 0.5, 0.0, 0.25, 0.75))}
    (run / "eval.json").write_text(json.dumps({"step": 2, "tasks": tasks, "overall": 0.5, "episodes_per_task": 4}))
    card = (export(run, tmp_path / "p") / "README.md").read_text()
    assert "4 episode(s) per task" in card and "| 2 | 50.0 % |" in card and "| all | 50.0 % |" in card
    stale = json.loads((run / "eval.json").read_text())
    (run / "eval.json").write_text(json.dumps(dict(stale, step=1)))  # another step's result is not this policy's
    assert "Not evaluated" in (export(run, tmp_path / "p") / "README.md").read_text()


def test_a_policy_card_update_scheme_reads_from_its_config(run_and_policy):
    meta = json.loads((run_and_policy[1] / "policy.json").read_text())
    assert meta["config"]["update_scheme"] in (run_and_policy[1] / "README.md").read_text()
    assert meta["provenance"]["preset"] == "paper"
    assert copy.deepcopy(meta)["weights_sha256"] == hashlib.sha256(
        (run_and_policy[1] / "weights.safetensors").read_bytes()).hexdigest()
    assert torch.tensor(meta["action_low"]).tolist() == [-1.0, -1.0]


def test_policy_card_is_written_from_the_runs_own_record(tiny_pointmaze, tmp_path):
    from coghp_core.checkpoint import file_sha256
    from coghp_core.data.generate import datagen_record_path

    data = shutil.copytree(tiny_pointmaze, tmp_path / "data")
    sha = file_sha256(data / f"{ENV}.npz")
    made = f"coghp datagen --env {ENV} --out {data} --seed 3 --episodes 6"
    datagen_record_path(data, ENV).write_text(json.dumps({"command": made, "train_sha256": sha}))
    run = train(TrainSpec(env_name=ENV, steps=2, seed=5, dataset_dir=str(data), out=str(tmp_path / "run"),
                          overrides=SMALL, log_every=1, ckpt_every=2, threads=1, precision="fp32", tensorboard=False),
                show_progress=False)
    size = json.loads((run / "config.json").read_text())["dataset_size"]
    card = (export(run, tmp_path / "p") / "README.md").read_text()
    for line in ("- precision: fp32\n", "- training steps: 2 (budget 2)\n", "- seed: 5\n",
                 f"- dataset: {ENV}.npz in {data}, {size} transitions, SHA-256 {sha[:16]}\n", made + "\n"):
        assert line in card, line
    # A datagen record of other data (regenerated since) is not this run's: the card says it is unknown.
    datagen_record_path(data, ENV).write_text(json.dumps({"command": made, "train_sha256": "0" * 64}))
    run = train(TrainSpec(env_name=ENV, steps=1, seed=5, dataset_dir=str(data), out=str(tmp_path / "run2"),
                          overrides=SMALL, threads=1, precision="fp32", tensorboard=False), show_progress=False)
    card = (export(run, tmp_path / "p2") / "README.md").read_text()
    assert made not in card and "# the dataset's command was not recorded" in card
