"""Training (exact resume, checkpoints), evaluation, export and the runtime, end to end on tiny data."""
import csv
import json
import pickle

import numpy as np
import pytest
import torch

from coghp_core.checkpoint import build_agent, load_checkpoint
from coghp_core.cli import main as cli
from coghp_core.errors import CheckpointError
from coghp_core.envs import make_env, reset_env
from coghp_core.evaluate import agent_act_fn, evaluate, run_task
from coghp_core.export import export
from coghp_core.runtime import Policy
from coghp_core.train import TrainSpec, train

ENV = "pointmaze-medium-navigate-v0"
SMALL = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 32}


def spec(data, out, steps, **kw) -> TrainSpec:
    return TrainSpec(env_name=ENV, steps=steps, dataset_dir=str(data), out=str(out), overrides=dict(SMALL, **kw),
                     log_every=2, ckpt_every=3, threads=1, precision="auto" if "precision" in kw else "fp32")


def weights(run):
    return load_checkpoint(run)["state"]


def test_resume_is_exact(tiny_pointmaze, tmp_path):
    straight = train(spec(tiny_pointmaze, tmp_path / "a", 8), show_progress=False)
    part = train(spec(tiny_pointmaze, tmp_path / "b", 5), show_progress=False)
    assert load_checkpoint(part)["step"] == 5
    torch.set_num_threads(2)
    resumed = train(TrainSpec(env_name=ENV, steps=8), resume=str(part), show_progress=False)
    assert torch.get_num_threads() == 1  # the run's own --threads, not the resuming call's default
    a, b = weights(straight), weights(resumed)
    for module in ("value", "target_heads", "policy", "decoder"):
        for k in a[module]:
            assert torch.equal(a[module][k], b[module][k]), f"{module}.{k} differs after resume"
    assert a["optimizers"]["actor"]["state"][0]["step"] == b["optimizers"]["actor"]["state"][0]["step"]
    rows_a = list(csv.DictReader((straight / "metrics.csv").open()))
    rows_b = list(csv.DictReader((resumed / "metrics.csv").open()))
    assert [r["step"] for r in rows_a] == ["2", "4", "6", "8"]
    assert [r["step"] for r in rows_b] == ["2", "4", "5", "6", "8"]  # the first run logged where it stopped
    rows_b = [r for r in rows_b if r["step"] != "5"]
    assert [r["value/loss"] for r in rows_b] == [r["value/loss"] for r in rows_a]


def test_run_directory_contents_and_config(tiny_pointmaze, tmp_path):
    run = train(spec(tiny_pointmaze, tmp_path / "r", 4, num_subgoals=2), show_progress=False)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["config"]["num_subgoals"] == 2 and cfg["config"]["subgoal_steps"] == 25  # paper medium preset k
    assert cfg["obs_dim"] == 2 and cfg["action_dim"] == 2
    assert not list(run.glob(".*.tmp"))  # atomic writes leave no temporaries


def test_corrupt_checkpoints_give_clear_errors(tiny_pointmaze, tmp_path):
    run = train(spec(tiny_pointmaze, tmp_path / "r", 3), show_progress=False)
    ckpt = run / "checkpoint.pt"
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(run)

    class Evil:
        def __reduce__(self):
            return (print, ("code ran",))

    ckpt.write_bytes(pickle.dumps({"x": Evil()}))
    with pytest.raises(CheckpointError):
        load_checkpoint(ckpt)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing")


def test_mismatched_checkpoint_weights_are_reported(tiny_pointmaze, tmp_path):
    run = train(spec(tiny_pointmaze, tmp_path / "r", 3), show_progress=False)
    payload = load_checkpoint(run)
    payload["config"]["feature_dim"] = 16
    with pytest.raises(CheckpointError, match="do not match"):
        build_agent(payload)


def test_cli_train_eval_export_and_runtime_agree(tiny_pointmaze, tmp_path, capsys):
    run = tmp_path / "run"
    sets = sum((["--set", f"{k}={json.dumps(v)}"] for k, v in SMALL.items()), [])
    assert cli(["train", "--env", ENV, "--steps", "4", "--dataset-dir", str(tiny_pointmaze), "--out", str(run),
                "--threads", "1", *sets]) == 0
    assert cli(["eval", str(run), "--episodes", "2", "--tasks", "1,3", "--json", str(tmp_path / "e.json")]) == 0
    out = capsys.readouterr().out
    assert "task" in out and "all" in out
    res = json.loads((tmp_path / "e.json").read_text())
    assert set(res["tasks"]) == {"1", "3"} and res["episodes_per_task"] == 2
    assert 0.0 <= res["overall"] <= 1.0

    pol_dir = tmp_path / "policy"
    assert cli(["export", str(run), "--out", str(pol_dir)]) == 0
    policy = Policy.load(pol_dir)
    meta = json.loads((pol_dir / "policy.json").read_text())
    assert meta["env_name"] == ENV and meta["num_subgoals"] == 1 and meta["xy_indices"] == [0, 1]
    assert len(meta["goal_template"]) == 2 and meta["subgoal_order"] == "far_to_near"

    agent = build_agent(load_checkpoint(run), with_optimizers=False)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, goal = rng.uniform(-5, 25, 2).astype(np.float32), rng.uniform(-5, 25, 2).astype(np.float32)
        ref = agent.act(torch.from_numpy(obs[None]), torch.from_numpy(goal[None]))
        got = policy.act(obs, goal)
        np.testing.assert_allclose(got.action, ref["actions"][0].numpy(), atol=1e-6)
        np.testing.assert_allclose(got.subgoals, ref["subgoals"][0].numpy(), atol=1e-5)
        assert got.action.dtype == np.float32 and got.subgoals.shape == (1, 2)
    np.testing.assert_array_equal(policy.goal_from_xy(3.0, 4.0), [3.0, 4.0])


def exported_and_reference(run, out):
    """(the exported runtime's Policy, its output, the checkpointed agent's output) on one fixed input."""
    policy = Policy.load(export(run, out))
    agent = build_agent(load_checkpoint(run), with_optimizers=False)
    obs, goal = np.array([1.0, 2.0], np.float32), np.array([15.0, 9.0], np.float32)
    return policy, policy.act(obs, goal), agent.act(torch.from_numpy(obs[None]), torch.from_numpy(goal[None]))


def test_bf16_trained_run_acts_in_fp32_exactly_like_its_exported_runtime(tiny_pointmaze, tmp_path):
    run = train(spec(tiny_pointmaze, tmp_path / "r", 3, precision="bf16", num_subgoals=2), show_progress=False)
    _, got, ref = exported_and_reference(run, tmp_path / "p")
    np.testing.assert_allclose(got.action, ref["actions"][0].numpy(), atol=1e-6)
    np.testing.assert_allclose(got.latents, ref["latents"][0].numpy(), atol=1e-5)


@pytest.mark.parametrize("agent", ["gcbc", "hiql", "gcivl"])
def test_baselines_export_and_act_through_the_same_runtime(agent, tiny_pointmaze, tmp_path):
    small = {"batch_size": 32}  # default widths: each baseline names its own network fields
    run = train(TrainSpec(env_name=ENV, agent=agent, steps=2, dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "r"),
                          overrides=small, log_every=1, ckpt_every=2, threads=1), show_progress=False)
    policy, got, ref = exported_and_reference(run, tmp_path / "p")
    np.testing.assert_allclose(got.action, ref["actions"][0].numpy(), atol=1e-6)
    assert policy.num_subgoals == (1 if agent == "hiql" else 0) == got.subgoals.shape[0]
    assert json.loads((tmp_path / "p" / "policy.json").read_text())["agent"] == agent


def test_runtime_rejects_bad_policy_dirs(tmp_path):
    with pytest.raises(CheckpointError, match="coghp export"):
        Policy.load(tmp_path)
    (tmp_path / "policy.json").write_text("{not json")
    (tmp_path / "weights.safetensors").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        Policy.load(tmp_path)


def test_runtime_rejects_corrupt_weights(tiny_pointmaze, tmp_path):
    run = train(spec(tiny_pointmaze, tmp_path / "r", 2), show_progress=False)
    pol = export(run, tmp_path / "p")
    w = pol / "weights.safetensors"
    w.write_bytes(w.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="does not match the SHA-256"):
        Policy.load(pol)


def test_batched_and_one_at_a_time_evaluation_agree(tiny_pointmaze, tmp_path):
    run = train(spec(tiny_pointmaze, tmp_path / "r", 2), show_progress=False)
    agent = build_agent(load_checkpoint(run), with_optimizers=False)
    envs = [make_env(ENV) for _ in range(3)]
    act = agent_act_fn(agent)
    a = run_task(envs, act, task_id=2, seed=5, batched=True, record=True)
    b = run_task(envs, act, task_id=2, seed=5, batched=False, record=True)
    np.testing.assert_array_equal(a["successes"], b["successes"])
    assert a["env_steps"] == b["env_steps"] == 3 * 1000  # the env's own step limit, no success
    np.testing.assert_allclose(a["trace"]["observations"], b["trace"]["observations"], atol=1e-4)


def test_evaluation_counts_success_at_episode_end():
    """An oracle policy (unit direction to the maze oracle's subgoal) mostly solves the tasks, and the
    success evaluate() reports equals the env's own info['success'] at the end of a manual rollout."""
    env = make_env(ENV)

    def direction(o, g):
        sub, _ = env.unwrapped.get_oracle_subgoal(o[:2], g[:2])
        d = np.asarray(sub) - o[:2]
        return (d / (np.linalg.norm(d) + 1e-6)).astype(np.float32)

    def oracle(obs, goals):
        return {"actions": np.stack([direction(o, g) for o, g in zip(obs, goals)]),
                "subgoals": np.zeros((len(obs), 0, 2))}

    envs = [make_env(ENV) for _ in range(3)]
    res = run_task(envs, oracle, task_id=1, seed=11)
    manual = []
    for i in range(3):
        ob, info = reset_env(env, 11 + i, dict(task_id=1, render_goal=False))
        goal, done, steps = info["goal"], False, 0
        while not done:
            ob, _, term, trunc, info = env.step(direction(ob, goal))
            done, steps = term or trunc, steps + 1
        manual.append(bool(info["success"]))
    assert res["successes"].tolist() == manual
    assert sum(manual) >= 2
    full = evaluate(oracle, ENV, tasks=[1, 2], episodes=2, show_progress=False)
    assert full["overall"] >= 0.5 and set(full["tasks"]) == {1, 2}


def test_metrics_reach_disk_at_every_log_step_not_only_at_checkpoints(tiny_pointmaze, tmp_path, monkeypatch):
    from coghp_core.data.sampling import GoalSampler

    class Killed(BaseException):
        pass

    run, calls, on_disk = tmp_path / "r", [], []
    real_sample = GoalSampler.sample

    def dies_at_the_fourth_batch(self, n, rng):
        calls.append(1)
        if len(calls) == 4:  # what another process (tail -f, TensorBoard) sees now, before any cleanup
            on_disk.extend(r["step"] for r in csv.DictReader((run / "metrics.csv").open()))
            raise Killed
        return real_sample(self, n, rng)

    monkeypatch.setattr(GoalSampler, "sample", dies_at_the_fourth_batch)
    with pytest.raises(Killed):
        train(TrainSpec(env_name=ENV, steps=10, dataset_dir=str(tiny_pointmaze), out=str(run), overrides=SMALL,
                        log_every=1, ckpt_every=100, threads=1, precision="fp32", tensorboard=False),
              show_progress=False)
    assert not (run / "checkpoint.pt").exists()
    assert on_disk == ["1", "2", "3"]


def test_tensorboard_events_mirror_metrics_csv_and_can_be_turned_off(tiny_pointmaze, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = train(spec(tiny_pointmaze, tmp_path / "on", 4), show_progress=False)  # TensorBoard on by default
    events = EventAccumulator(str(run))
    events.Reload()
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    logged = events.Scalars("value/loss")
    assert [e.step for e in logged] == [int(r["step"]) for r in rows] == [2, 4]
    np.testing.assert_allclose([e.value for e in logged], [float(r["value/loss"]) for r in rows], rtol=1e-5)
    assert "speed/updates_per_s" in events.Tags()["scalars"]
    off = train(TrainSpec(**dict(spec(tiny_pointmaze, tmp_path / "off", 2).__dict__, tensorboard=False)),
                show_progress=False)
    assert not list(off.glob("events.out.tfevents.*"))
