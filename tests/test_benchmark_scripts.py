"""The benchmark scripts run (tiny sizes on the CPU); their numbers are not asserted, their checks are."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import numpy as np
import torch
from benchmark_modules import benchmark_module

DEVICE_CHECK = Path(__file__).resolve().parents[1] / "benchmarks" / "device_check.py"


def test_device_check_on_the_cpu_agrees_with_itself_and_reports_every_row(tmp_path):
    out = tmp_path / "report.md"
    proc = subprocess.run([sys.executable, str(DEVICE_CHECK), "--device", "cpu", "--small", "--updates", "2",
                           "--check-steps", "2", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = out.read_text()
    # The same seed and batches on the same device: bit-identical losses and parameters.
    assert "max relative loss difference 0.00e+00, max parameter difference 0.00e+00" in text
    rows = re.findall(r"\| (pointmaze|antmaze-giant) .*? \| (fp32|bf16) \| ([0-9.]+) \|", text)
    assert [(a, b) for a, b, _ in rows] == [("pointmaze", "fp32"), ("pointmaze", "bf16"),
                                            ("antmaze-giant", "fp32"), ("antmaze-giant", "bf16")]
    assert all(float(rate) > 0 for _, _, rate in rows)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_device_check_without_a_gpu_says_so():
    proc = subprocess.run([sys.executable, str(DEVICE_CHECK), "--device", "cuda"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode != 0
    assert "no CUDA device visible" in proc.stderr


DEVICE_TRAIN = DEVICE_CHECK.parent / "device_train.py"
SMALL = ["--", "--set", "hidden_dims=[32, 32]", "--set", "decoder_hidden_dims=[16]", "--set", "batch_size=16",
         "--threads", "1", "--log-every", "1", "--ckpt-every", "1000"]


def test_device_train_stops_on_time_with_a_resumable_run_and_reports_its_rate(tiny_pointmaze, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(DEVICE_TRAIN), "--env", "pointmaze-medium-navigate-v0",
                           "--minutes", "0.4", "--device", "cpu", "--dataset-dir", str(tiny_pointmaze),
                           "--out", str(out), *SMALL], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    first = json.loads((out / "device_train.json").read_text())
    assert first["steps"] > 0 and first["minutes"] >= 0.4 and first["updates_per_s_incl_startup"] > 0
    assert (out / "checkpoint.pt").exists()
    # Resume to a budget two updates further: training ends on its own and the run went on from the stop.
    proc = subprocess.run([sys.executable, str(DEVICE_TRAIN), "--env", "pointmaze-medium-navigate-v0",
                           "--minutes", "5", "--device", "cpu", "--out", str(out), "--resume",
                           "--steps", str(first["steps"] + 2)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    second = json.loads((out / "device_train.json").read_text())
    assert (second["start_step"], second["steps"]) == (first["steps"], first["steps"] + 2)


def test_branch_pairs_take_k_steps_ahead_clipped_at_the_trajectory_end():
    sys.path.insert(0, str(DEVICE_CHECK.parent))
    from branch_diagnostic import branch_pairs

    obs = np.stack([np.arange(10.0), np.zeros(10)], 1)  # two trajectories: 0..4 and 5..9, x = index
    terminals = np.zeros(10)
    terminals[[4, 9]] = 1
    s, t = branch_pairs({"observations": obs, "terminals": terminals}, np.array([3.0, 0.0]), 1.5, k=2)
    assert s[:, 0].tolist() == [2.0, 3.0, 4.0]
    assert t[:, 0].tolist() == [4.0, 4.0, 4.0]  # 3 + 2 and 4 + 2 clip at the end of their trajectory (4)


def test_reference_ranking_prefers_the_way_out_and_the_data_speed_stays_within_trajectories():
    """The path lengths themselves: tests/test_maze_geodesic.py."""
    sys.path.insert(0, str(DEVICE_CHECK.parent))
    from branch_diagnostic import bfs_path, mean_speed, reference_ranking

    from coghp_core.envs import make_env

    maze = make_env("pointmaze-medium-navigate-v0").unwrapped
    start, goal = (np.asarray(maze.ij_to_xy(c), float) for c in ((6, 5), (6, 1)))  # task 4
    path = bfs_path(maze, start, goal)
    s = np.array([[16.0, 20.0], [16.0, 20.0]])
    t = np.array([[17.5, 20.0], [14.5, 20.0]])  # toward the corridor, into the dead end (both in the start cell)
    ref = reference_ranking(maze, s, t, np.array([True, False]), path, goal, speed=0.2, discount=0.99,
                            alpha=3.0, clip=100.0)
    g = 0.99
    assert ref["modes"]["toward"]["mean_adv"] == pytest.approx((g ** 192.5 - g ** 200) / (1 - g))
    assert ref["modes"]["away"]["mean_adv"] == pytest.approx((g ** 207.5 - g ** 200) / (1 - g))
    assert ref["modes"]["toward"]["weight_share"] > 0.9
    assert ref["value_along_path"][-1][1] == 0.0
    assert ref["value_along_path"][0][1] == pytest.approx(-(1 - g ** 200) / (1 - g))
    # Two trajectories, 0 -> 1 -> 3 and 10 -> 10.5: the jump between them is not a step.
    data = {"observations": np.array([[0.0, 0], [1, 0], [3, 0], [10, 0], [10.5, 0]]),
            "terminals": np.array([0, 0, 1, 0, 1])}
    assert mean_speed(data) == pytest.approx(3.5 / 3)


def test_branch_diagnostic_splits_the_pairs_and_follows_the_bfs_path(tiny_pointmaze, tmp_path):
    sys.path.insert(0, str(DEVICE_CHECK.parent))
    from branch_diagnostic import diagnose

    from coghp_core.train import TrainSpec, train

    run = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", steps=3, dataset_dir=str(tiny_pointmaze),
                          out=str(tmp_path / "run"), overrides={"hidden_dims": [32, 32], "decoder_hidden_dims": [16],
                                                                 "batch_size": 16}, threads=1), show_progress=False)
    point = np.array([19.4, 18.0])
    d = diagnose(str(run), str(tiny_pointmaze), task=4, point=point, radius=3.0, episodes=0)
    obs = np.load(tiny_pointmaze / "pointmaze-medium-navigate-v0.npz")["observations"]
    near = int((np.linalg.norm(obs - point, axis=1) < 3.0).sum())
    modes = d["H1_modes"]
    assert modes["toward"]["pairs"] + modes["away"]["pairs"] == near > 0
    assert modes["toward"]["weight_share"] + modes["away"]["weight_share"] == pytest.approx(1.0)
    path = [p for p, _ in d["H1_value_along_path"]]
    assert path[0] == [16.0, 20.0] and path[-1] == [0.0, 20.0]  # task 4: start cell to goal cell
    assert max(abs(a - c) + abs(b - e) for (a, b), (c, e) in zip(path, path[1:])) == 4.0  # one cell per hop
    assert d["H2_cos_task_goal_vs"]["(6, 1)"] == pytest.approx(1.0, abs=1e-5)  # (6, 1) is task 4's goal cell


def test_branch_diagnostic_reads_hiql_runs_and_follows_one_task_episode(tiny_pointmaze, tmp_path):
    sys.path.insert(0, str(DEVICE_CHECK.parent))
    from branch_diagnostic import diagnose

    from coghp_core.train import TrainSpec, train

    run = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", agent="hiql", steps=3,
                          dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "run"),
                          overrides={"actor_hidden_dims": [16], "value_hidden_dims": [16], "decoder_hidden_dims": [8],
                                     "batch_size": 16, "rep_dim": 4}, threads=1), show_progress=False)
    d = diagnose(str(run), str(tiny_pointmaze), task=4, point=np.array([19.4, 18.0]), radius=3.0, episodes=0,
                 trace=2)
    assert {m["pairs"] for m in d["H1_modes"].values()} != {0}
    assert len(d["H3_task_z1_blend"]) == 2  # HIQL's one latent z, written in the two modes
    assert [tr["seed"] for tr in d["traces"]] == [0, 1]
    for tr in d["traces"]:
        assert np.linalg.norm(np.subtract(tr["xy"][0], [16.0, 20.0])) < 1.0  # task 4 starts in cell (6, 5)
        assert len(tr["xy"]) == 1 + -(-tr["steps"] // 50)  # the start, every 50 steps, and the last step
        assert len(tr["subgoal_xy"]) == len(tr["xy"]) - 1 and all(len(sg) == 2 for sg in tr["subgoal_xy"])
        assert tr["success"] or tr["steps"] == 1000
    assert d["traces"][0]["xy"] != d["traces"][1]["xy"]  # two seeds, two start noises


def test_critic_gate_needs_the_ranking_and_the_corridors_share_of_the_weight():
    sys.path.insert(0, str(DEVICE_CHECK.parent))
    from branch_diagnostic import critic_gate

    def modes(adv_toward: float, adv_away: float, share: float) -> dict:
        return {"toward": {"pairs": 3, "mean_adv": adv_toward, "weight_share": share},
                "away": {"pairs": 2, "mean_adv": adv_away, "weight_share": 1 - share}}

    assert critic_gate(modes(2.3, -0.1, 0.994))["passes"]  # the oracle's numbers at the task-4 start
    assert critic_gate(modes(2.3, -0.1, 0.9))["passes"]  # 90 % is enough
    assert not critic_gate(modes(2.3, -0.1, 0.85))["passes"]  # ranked right, too little weight
    wrong = critic_gate(modes(-0.2, 0.1, 0.95))  # most weight from a few clipped pairs, the mean ranks wrong
    assert not wrong["passes"] and not wrong["dead_end_below_corridor"]


QD_SMALL = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 16, "distance_hidden_dims": [16, 16],
            "distance_latent_dim": 8, "distance_dim_per_component": 4}


def test_branch_diagnostic_scores_a_coghp_qd_run_by_its_learned_distance(tiny_pointmaze, tmp_path):
    sys.path.insert(0, str(DEVICE_CHECK.parent))
    from branch_diagnostic import diagnose, report, split_pairs

    from coghp_core.checkpoint import build_agent, load_checkpoint
    from coghp_core.data.dataset import load as load_dataset
    from coghp_core.envs import make_env
    from coghp_core.train import TrainSpec, train

    run = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", agent="coghp-qd", steps=3,
                          dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "run"), overrides=QD_SMALL, threads=1,
                          precision="fp32", tensorboard=False),
                show_progress=False)
    point = np.array([19.4, 18.0])
    d = diagnose(str(run), str(tiny_pointmaze), task=4, point=point, radius=3.0, episodes=0)
    crit = d["H1_critic"]
    assert {k: m["pairs"] for k, m in crit["modes"].items()} == {k: m["pairs"] for k, m in d["H1_modes"].items()}
    # By hand: A^h = V_d(s_k, g) - V_d(s, g) over the pairs toward the goal, V_d from the run's distance.
    agent = build_agent(load_checkpoint(run), with_optimizers=False)
    maze = make_env("pointmaze-medium-navigate-v0").unwrapped
    goal = np.asarray(maze.ij_to_xy(maze.task_infos[3]["goal_ij"]), float)
    _, data, _ = load_dataset("pointmaze-medium-navigate-v0", str(tiny_pointmaze))
    s, t, toward = split_pairs(data, maze, point, goal, 3.0, agent.cfg.subgoal_steps)
    @torch.no_grad()
    def v_d(x: np.ndarray) -> np.ndarray:
        dist = agent.distance(torch.as_tensor(x), torch.as_tensor(np.tile(goal, (len(x), 1)), dtype=torch.float32))
        return -(1 - 0.99 ** dist.double().numpy()) / (1 - 0.99)
    want = (v_d(t) - v_d(s))[toward].mean()
    assert crit["modes"]["toward"]["mean_adv"] == pytest.approx(want, rel=1e-4)
    assert crit["modes"]["toward"]["mean_adv"] != pytest.approx(d["H1_modes"]["toward"]["mean_adv"], rel=1e-2)
    assert crit["distance_along_path"][-1] == ([0.0, 20.0], 0.0)  # the goal is no step from itself
    assert max(dist for _, dist in crit["distance_along_path"]) > 1.0
    for (_, v), (_, dist) in zip(crit["value_along_path"], crit["distance_along_path"]):
        assert v == pytest.approx(-(1 - 0.99 ** dist) / (1 - 0.99), rel=1e-4, abs=1e-6)
    assert crit["gate"]["corridor_share"] == crit["modes"]["toward"]["weight_share"]
    assert "gate: dead end below the corridor" in report(d)


def test_value_horizon_trains_coghp_qds_distance_alone_and_tracks_its_ranking(tiny_pointmaze, tmp_path):
    sys.path.insert(0, str(DEVICE_CHECK.parent))
    from branch_diagnostic import diagnose

    from coghp_core.agents import get_agent
    from coghp_core.checkpoint import load_checkpoint
    from coghp_core.rundir import read_log

    vh = benchmark_module("value_horizon")
    out = tmp_path / "gate"
    common = ["--agent", "coghp-qd", "--critic-only", "--seed", "3", "--check-every", "2", "--log-every", "1",
              "--point", "19.4", "18.0", "--radius", "3.0", "--dataset-dir", str(tiny_pointmaze), "--out", str(out),
              "--set", "lr=0.01", *[a for k, v in QD_SMALL.items() for a in ("--set", f"{k}={v}")]]
    assert vh.main([*common, "--steps", "4"]) == 0
    payload = load_checkpoint(out)
    assert payload["agent"] == "coghp-qd" and payload["step"] == 4
    agent_cls, cfg_cls = get_agent("coghp-qd")
    fresh = agent_cls(2, 2, cfg_cls.from_dict(payload["config"]), seed=3)
    for name, tensor in fresh.value.state_dict().items():  # the value is left at its initialisation
        assert torch.equal(tensor, payload["state"]["value"][name]), name
    assert any(not torch.equal(v, payload["state"]["distance"][k]) for k, v in fresh.distance.state_dict().items())
    fields, rows = read_log(out / "horizon.csv")
    assert [int(float(r[0])) for r in rows] == [0, 2, 4]
    shares = [float(r[fields.index("toward_share")]) for r in rows]
    assert len({r[fields.index("toward_adv")] for r in rows}) == 3  # the distance's ranking, re-measured as it trains
    # The rows measure the critic the diagnostic scores (not the untrained value).
    d = diagnose(str(out), str(tiny_pointmaze), task=4, point=np.array([19.4, 18.0]), radius=3.0, episodes=0)
    assert shares[-1] == round(d["H1_critic"]["modes"]["toward"]["weight_share"], 4)
    assert vh.main([*common[2:], "--steps", "4", "--critic-only", "--out", str(tmp_path / "plain")]) == 2


def test_value_horizon_trains_the_value_of_the_full_paper_run_and_continues_exactly(tiny_pointmaze, tmp_path):
    from coghp_core.checkpoint import load_checkpoint
    from coghp_core.rundir import read_log
    from coghp_core.train import TrainSpec, train

    vh = benchmark_module("value_horizon")
    small = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 16}
    run = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", steps=6, seed=3, dataset_dir=str(tiny_pointmaze),
                          out=str(tmp_path / "run"), overrides=small, log_every=1, ckpt_every=6, threads=1,
                          precision="fp32", tensorboard=False), show_progress=False)
    out = tmp_path / "horizon"
    common = ["--seed", "3", "--check-every", "3", "--log-every", "1", "--point", "19.4", "18.0", "--radius", "3.0",
              "--dataset-dir", str(tiny_pointmaze), "--out", str(out),
              *[a for k, v in small.items() for a in ("--set", f"{k}={v}")]]
    assert vh.main([*common, "--steps", "3"]) == 0
    assert vh.main([*common, "--steps", "6"]) == 0  # continues from OUT's checkpoint
    full, mine = load_checkpoint(run)["state"], load_checkpoint(out)["state"]
    for part in ("value", "target_heads"):  # bit for bit, after a stop and a continuation
        for name, tensor in full[part].items():
            assert torch.equal(tensor, mine[part][name]), f"{part}.{name}"
    fields, rows = read_log(out / "horizon.csv")
    assert [int(float(r[0])) for r in rows] == [0, 3, 6]
    shares = [float(r[fields.index("toward_share")]) for r in rows]
    assert all(0.0 < s < 1.0 for s in shares) and len(set(shares)) == 3  # the ranking is re-measured as V trains

    def value_losses(path: Path) -> list[str]:
        head, body = read_log(path)
        return [r[head.index("value/loss")] for r in body]

    assert value_losses(run / "metrics.csv") == value_losses(out / "metrics.csv")  # row for row, steps 1-6
    assert (out / "horizon.png").stat().st_size > 0
    assert vh.main([*common, "--steps", "6", "--out", str(tmp_path / "joint"), "--preset", "authors"]) == 2


def test_hiql_from_jax_reproduces_ogbench_hiql_outputs():
    """The fixture holds a tiny network of OGBench's JAX HIQL and what *their* code computes with it."""
    convert = benchmark_module("reference/hiql_from_jax").convert
    with np.load(Path(__file__).parent / "fixtures" / "ogbench_hiql_tiny.npz") as f:
        ref = {k: f[k] for k in f.files}
    agent = convert({k.removeprefix("params/"): v for k, v in ref.items() if k.startswith("params/")})
    assert agent.cfg.value_hidden_dims == (8, 8) and agent.cfg.rep_dim == 3
    obs, goals = torch.as_tensor(ref["obs"]), torch.as_tensor(ref["goals"])
    with torch.no_grad():
        value = agent.nets["value"](obs, goals).numpy()
        target = agent.target_value(obs, goals).numpy()
        actions = agent.act(obs, goals)["actions"].numpy()
    # LayerNorm eps (torch 1e-5, Flax 1e-6) is the only difference left.
    np.testing.assert_allclose(value, ref["value"], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(target, ref["target_value"], rtol=1e-4, atol=1e-4)
    assert np.abs(ref["value"] - ref["target_value"]).max() > 0.1  # the two are told apart
    np.testing.assert_allclose(actions, ref["actions"], rtol=1e-4, atol=1e-4)


VS_AUTHORS = DEVICE_CHECK.parent / "vs_authors_jax.py"


def test_vs_authors_rate_is_total_updates_over_total_time_after_the_governor_probes(tmp_path):
    cli_rate = benchmark_module("vs_authors_jax").cli_rate
    metrics = tmp_path / "metrics.csv"
    # Rows every 50 updates; the first two (steps <= 100) are the probes and must not count.
    rows = [(50, 100.0, 2), (100, 100.0, 2), (150, 10.0, 1), (200, 2.0, 1)]
    metrics.write_text("step,train_time,updates_per_s,threads\n" + "".join(f"{s},0,{r},{t}\n" for s, r, t in rows))
    rate, threads = cli_rate(metrics, 50)
    assert rate == pytest.approx(100 / (50 / 10.0 + 50 / 2.0))  # 3.33/s: time-weighted, not the mean of rates (6)
    assert threads == 1


def test_vs_authors_without_their_code_says_what_to_pass(tmp_path):
    proc = subprocess.run([sys.executable, str(VS_AUTHORS), "--authors-dir", str(tmp_path), "--jax-python",
                           sys.executable], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "agents/coghp.py not found: pass their repository's impls folder" in proc.stderr


COMPARE_DATASETS = DEVICE_CHECK.parent / "compare_datasets.py"


def test_compare_datasets_separates_a_shifted_dataset_from_sampling_noise(tmp_path):
    cmp = benchmark_module("compare_datasets")
    half_split_tv, occupancy, tv = cmp.half_split_tv, cmp.occupancy, cmp.tv
    rng = np.random.default_rng(0)
    edges = np.arange(-1.0, 12.0, 1.0)
    xy = rng.uniform(0, 10, size=(20000, 2))
    same = rng.uniform(0, 10, size=(20000, 2))
    shifted = same + np.array([1.5, 0.0])
    noise = half_split_tv(xy, edges)
    assert 0 < noise < 0.1
    assert tv(occupancy(xy, edges), occupancy(same, edges)) < 2 * noise
    assert tv(occupancy(xy, edges), occupancy(shifted, edges)) == pytest.approx(0.15, abs=0.03)  # 1.5 of 10 units
    for name, data in (("a", xy), ("b", shifted)):
        np.savez(tmp_path / f"{name}.npz", observations=data, actions=np.zeros_like(data),
                 terminals=np.r_[np.zeros(len(data) - 1), 1.0])
    proc = subprocess.run([sys.executable, str(COMPARE_DATASETS), str(tmp_path / "a.npz"), str(tmp_path / "b.npz")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "occupancy TV between the files 0.1" in proc.stdout


def test_act_latency_times_each_block_after_its_rewarm_calls_only(monkeypatch):
    # A fake clock: a backend's first 3 calls after the other backend ran cost 50 units, later ones 1.
    bench = benchmark_module("policy_act_latency")
    now = [0.0]
    last = [None]

    class Backend:
        def __init__(self, name):
            self.name, self.cold = name, 0

        def act(self, obs, goal):
            if last[0] != self.name:
                self.cold, last[0] = 3, self.name
            now[0] += 50.0 if self.cold else 1.0
            self.cold = max(0, self.cold - 1)

    monkeypatch.setattr(bench.time, "perf_counter", lambda: now[0])
    backends = {"a": Backend("a"), "b": Backend("b")}
    warm = bench.time_backends(backends, [(0, 0)], samples=50, block=10, warmup=5, rewarm=3)
    assert {k: (len(v), set(v.tolist())) for k, v in warm.items()} == {"a": (50, {1.0}), "b": (50, {1.0})}
    cold = bench.time_backends(backends, [(0, 0)], samples=50, block=10, warmup=5)
    assert (cold["a"] == 50.0).sum() == 15 and (cold["b"] == 50.0).sum() == 15  # 3 of every block of 10


def test_act_latency_paces_the_timed_calls_at_the_period(monkeypatch):
    bench = benchmark_module("policy_act_latency")
    now = [0.0]
    starts = []

    class Backend:
        def act(self, obs, goal):
            starts.append(now[0])
            now[0] += 0.25

    monkeypatch.setattr(bench.time, "perf_counter", lambda: now[0])
    monkeypatch.setattr(bench.time, "sleep", lambda s: now.__setitem__(0, now[0] + s))
    times = bench.time_backends({"a": Backend()}, [(0, 0)], samples=20, block=10, warmup=0, period=2.0)
    assert times["a"].tolist() == [0.25] * 20
    # One call per period within each block of 10, whatever each call costs.
    assert np.allclose(np.diff(starts[:10]), 2.0) and np.allclose(np.diff(starts[10:]), 2.0)
