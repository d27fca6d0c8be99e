"""Training and inference throughput of CoGHP, measured as ratios to a reference unit.

Reference unit: one fp32 eager forward+backward of a 3x512 GELU LayerNorm MLP at batch 256.
Measured in one process: that unit, the CoGHP update (pointmaze preset H=1 f=32, and the
antmaze-giant preset H=2 f=128) in fp32 eager, bf16 autocast and (optionally) torch.compile;
updates/s, cost in reference units and peak memory; evaluation episodes/s batched vs one at a
time; runtime (exported policy) inference latency p50/p99 on one thread (the shipped pointmaze
policy when present), for the fast path, without the decoder, with exact=False, and the eager
modules, plus the time of its matmuls alone (the weight-streaming floor).

    .venv/bin/python benchmarks/train_throughput.py --threads 2 --out benchmarks/results/train_throughput.md
"""
from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from coghp_core.machine import cpu_summary
from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.data.sampling import GoalSampler, GoalSampling
from coghp_core.nets.mlp import MLP


def timed(fn, iters: int, warmup: int = 3) -> float:
    """Median seconds per call over `iters` calls (after `warmup`)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def reference_step():
    """One call = one reference unit: fp32 eager forward+backward of a 3x512 MLP at batch 256."""
    mlp = MLP(512, (512, 512, 512), 1)
    x = torch.randn(256, 512)

    def step():
        mlp.zero_grad(set_to_none=True)
        mlp(x).sum().backward()

    return step


def reference_unit(iters: int) -> float:
    return timed(reference_step(), iters)


def interleaved(fn, ref, iters: int, warmup: int = 3) -> tuple[float, float]:
    """Median seconds of `fn` and of `ref`, called alternately, so that a machine whose load
    changes over the run slows both alike and their ratio stays meaningful."""
    for _ in range(warmup):
        fn()
        ref()
    a, b = [], []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        a.append(time.perf_counter() - t)
        t = time.perf_counter()
        ref()
        b.append(time.perf_counter() - t)
    return statistics.median(a), statistics.median(b)


def synthetic_dataset(obs_dim: int, action_dim: int, n: int = 200_000) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((n, obs_dim)).astype(np.float32)
    term = np.zeros(n, np.float32)
    term[999::1000] = 1
    return {"observations": obs, "next_observations": np.roll(obs, -1, 0),
            "actions": rng.uniform(-1, 1, (n, action_dim)).astype(np.float32), "terminals": term}


def agent_and_sampler(preset: dict, obs_dim: int, action_dim: int, precision: str, device: str = "cpu",
                      n: int = 200_000) -> tuple[CoGHPConfig, GoalSampler, CoGHPAgent]:
    """A fresh CoGHP agent for `preset` and a goal sampler over a synthetic dataset of n transitions."""
    cfg = CoGHPConfig(**preset, precision=precision)
    sampler = GoalSampler(synthetic_dataset(obs_dim, action_dim, n),
                          GoalSampling(num_subgoals=cfg.num_subgoals, subgoal_steps=cfg.subgoal_steps))
    return cfg, sampler, CoGHPAgent(obs_dim, action_dim, cfg, device=device)


def coghp_update(preset: dict, obs_dim: int, action_dim: int, precision: str, compile_: bool, iters: int,
                 device: str, ref=None) -> tuple[float, float] | tuple[float, float, float]:
    """(median seconds per update, first call's seconds), or with `ref` (a reference step) the
    update's and the reference's medians measured interleaved, and the first call."""
    cfg, sampler, agent = agent_and_sampler(preset, obs_dim, action_dim, precision, device)
    if compile_:
        agent.value_loss = torch.compile(agent.value_loss)
        agent.actor_loss = torch.compile(agent.actor_loss)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    agent.update(sampler.sample(cfg.batch_size, rng))
    first = time.perf_counter() - t0
    step = lambda: agent.update(sampler.sample(cfg.batch_size, rng))  # noqa: E731
    if ref is None:
        return timed(step, iters), first
    sec, ref_sec = interleaved(step, ref, iters)
    return sec, ref_sec, first


def update_flops(preset: dict, obs_dim: int, action_dim: int) -> int:
    """Floating-point operations of one fp32 update (matmuls, forward and backward), as torch counts them."""
    from torch.utils.flop_counter import FlopCounterMode

    cfg, sampler, agent = agent_and_sampler(preset, obs_dim, action_dim, "fp32", n=20_000)
    batch = sampler.sample(cfg.batch_size, np.random.default_rng(0))
    with FlopCounterMode(display=False) as counter:
        agent.update(batch)
    return counter.get_total_flops()


def matmul_peak(dtype: torch.dtype, iters: int) -> float:
    """FLOP/s of this CPU's matmul at the update's typical shape: (1024 x 512) @ (512 x 512)."""
    a, w = torch.randn(1024, 512, dtype=dtype), torch.randn(512, 512, dtype=dtype)
    return 2 * 1024 * 512 * 512 / timed(lambda: a @ w, max(iters, 50), warmup=10)


def eval_speed(episodes: int) -> tuple[float, float]:
    from coghp_core.envs import make_env
    from coghp_core.evaluate import agent_act_fn, run_task

    agent = CoGHPAgent(2, 2, CoGHPConfig())
    envs = [make_env("pointmaze-medium-navigate-v0") for _ in range(episodes)]
    act = agent_act_fn(agent)
    out = []
    for batched in (True, False):
        t = time.perf_counter()
        res = run_task(envs, act, task_id=1, seed=0, batched=batched)
        out.append(res["env_steps"] / 1000 / (time.perf_counter() - t))  # 1000-step episodes per second
    return out[0], out[1]


SHIPPED_POLICY = Path(__file__).resolve().parents[1] / "policies" / "pointmaze-medium-navigate"


def _random_policy_dir(d: str) -> str:
    from coghp_core.export import acting_state
    from coghp_core.policy_format import FORMAT_VERSION, PolicyMeta, write_policy

    agent = CoGHPAgent(2, 2, CoGHPConfig())
    meta = PolicyMeta(
        format_version=FORMAT_VERSION, agent="coghp", env_name="pointmaze-medium-navigate-v0", obs_dim=2, goal_dim=2,
        action_dim=2, num_subgoals=1, subgoal_steps=25, feature_dim=32, action_low=(-1.0, -1.0),
        action_high=(1.0, 1.0), goal_template=(0.0, 0.0), xy_indices=(0, 1), config=agent.cfg.to_dict())
    write_policy(d, meta, acting_state(agent))
    return d


def _matmul_floor(policy) -> float:
    """Seconds per action of the fast path's matmuls alone (its weights streamed from cache/memory)."""
    f = policy._fast
    seq = f.state_encoder + (f.goal_rep or f.state_encoder) + f.subgoal_head * f.h + f.action_head + f.decoder
    xs = [torch.zeros(1, L.wt.shape[0]) for L in seq]

    def run():
        for L, x in zip(seq, xs):
            torch.addmm(L.b, x, L.wt)

    with torch.inference_mode():
        return timed(run, 2000, warmup=200)


def runtime_latency(samples: int, path: str | None = None) -> dict[str, tuple[float, float]]:
    """p50/p99 wall-clock ms per `Policy.act` for the exported policy at `path` (default: the shipped
    pointmaze policy, else a random one): the default fast path, without the decoder, with
    `exact=False`, and the eager modules; interleaved in rounds so load affects all alike."""
    from coghp_core.runtime import Policy

    with tempfile.TemporaryDirectory() as d:
        src = path or (str(SHIPPED_POLICY) if SHIPPED_POLICY.exists() else _random_policy_dir(d))
        cases = {"fast (default)": (Policy.load(src, num_threads=1), True),
                 "fast, decode_subgoals=False": (Policy.load(src, num_threads=1), False),
                 "fast, exact=False": (Policy.load(src, num_threads=1, exact=False), True),
                 "eager modules (fast=False)": (Policy.load(src, num_threads=1, fast=False), True)}
    p0 = cases["fast (default)"][0]
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 20, (64, p0.obs_dim)).astype(np.float32)
    goal = np.asarray(p0.meta.goal_template, np.float32)
    lat: dict[str, list[float]] = {k: [] for k in cases}
    for k, (pol, dec) in cases.items():
        for i in range(200):
            pol.act(obs[i % 64], goal, decode_subgoals=dec)
    rounds = 10
    for _ in range(rounds):
        for k, (pol, dec) in cases.items():
            for i in range(samples // rounds):
                t = time.perf_counter()
                pol.act(obs[i % 64], goal, decode_subgoals=dec)
                lat[k].append(time.perf_counter() - t)
    out = {k: (float(np.percentile(v, 50) * 1e3), float(np.percentile(v, 99) * 1e3)) for k, v in lat.items()}
    out["matmuls alone (floor)"] = (_matmul_floor(p0) * 1e3, float("nan"))
    out["_policy"] = src  # type: ignore[assignment]
    return out


POINTMAZE = dict(feature_dim=32, num_subgoals=1, subgoal_steps=25, subgoal_weight=0.04)
ANTMAZE_GIANT = dict(feature_dim=128, num_subgoals=2, subgoal_steps=50, subgoal_weight=0.02, discount=0.995)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--iters", type=int, default=20)
    p.add_argument("--device", default="cpu")
    p.add_argument("--compile", action="store_true", help="also time torch.compile (minutes of compilation)")
    p.add_argument("--eval-episodes", type=int, default=50, help="per task (the evaluation protocol uses 50)")
    p.add_argument("--latency-samples", type=int, default=4000)
    p.add_argument("--gelu-variants", action="store_true",
                   help="also time the pointmaze update with the tanh-approximate GELU (gelu=tanh, the JAX "
                        "reference's; the default is the exact erf GELU)")
    p.add_argument("--skip", default="", help="comma-separated sections to skip: updates, eval, latency, roofline")
    p.add_argument("--out", help="write the markdown table here")
    args = p.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    torch.set_num_threads(args.threads)
    ref_step = reference_step()
    ref = reference_unit(args.iters)
    rows = []
    for name, preset, obs_dim, act_dim in (("pointmaze (H=1, f=32)", POINTMAZE, 2, 2),
                                          ("antmaze-giant (H=2, f=128)", ANTMAZE_GIANT, 29, 8)):
        if "updates" in skip:
            break
        modes = [("fp32", False, None), ("bf16", False, None)] + ([("bf16", True, None)] if args.compile else [])
        if args.gelu_variants and preset is POINTMAZE:
            modes += [("fp32", False, "tanh"), ("bf16", False, "tanh")]
        for precision, comp, gelu in modes:
            sec, ref_sec, first = coghp_update(dict(preset, gelu=gelu) if gelu else preset, obs_dim, act_dim,
                                               precision, comp, args.iters, args.device, ref=ref_step)
            label = precision + (" + compile" if comp else " eager") + (f", gelu={gelu}" if gelu else "")
            rows.append((name, label, 1 / sec, sec / ref_sec, ref_sec, first))
            print(f"{name:28s} {label:16s} {1 / sec:7.1f} updates/s  {sec / ref_sec:5.1f} ref units "
                  f"(ref {ref_sec * 1e3:.1f} ms, first call {first:.1f} s)", flush=True)
    roofline = []
    if "roofline" not in skip:  # the update's matmul FLOPs over this CPU's matmul speed: no update beats it
        peaks = {"fp32": matmul_peak(torch.float32, args.iters), "bf16": matmul_peak(torch.bfloat16, args.iters)}
        for name, preset, obs_dim, act_dim in (("pointmaze (H=1, f=32)", POINTMAZE, 2, 2),
                                              ("antmaze-giant (H=2, f=128)", ANTMAZE_GIANT, 29, 8)):
            flops = update_flops(preset, obs_dim, act_dim)
            roofline.append((name, flops, peaks))
            print(f"{name:28s} {flops / 1e9:.2f} GFLOP per update; matmul ceiling "
                  + ", ".join(f"{k} {v / 1e9:.0f} GFLOP/s = {v / flops:.1f} updates/s" for k, v in peaks.items()),
                  flush=True)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    batched, single = eval_speed(args.eval_episodes) if "eval" not in skip else (float("nan"), float("nan"))
    lat = runtime_latency(args.latency_samples) if "latency" not in skip else {"_policy": "-"}
    policy_path = lat.pop("_policy")
    lines = [f"Machine: {cpu_summary()}, {torch.get_num_threads()} torch threads, "
             f"torch {torch.__version__}, device {args.device}",
             f"Reference unit (fp32 3x512 MLP fwd+bwd, batch 256), alone at the start: {ref * 1e3:.2f} ms; "
             "each row's cost divides by the reference measured interleaved with that row's updates", "",
             "| update | mode | updates/s | cost (ref units) | ref unit (ms) | first call (s) |",
             "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {n} | {m} | {u:.1f} | {c:.1f} | {r * 1e3:.1f} | {f:.1f} |" for n, m, u, c, r, f in rows]
    if roofline:
        lines += ["", "Matmul ceiling: the update's FLOPs (torch's counter, fp32, forward and backward) over the "
                  "matmul speed of this CPU at (1024 x 512) @ (512 x 512):", "",
                  "| update | GFLOP per update | fp32 matmul GFLOP/s | fp32 ceiling (updates/s) | bf16 matmul GFLOP/s "
                  "| bf16 ceiling (updates/s) |", "| --- | --- | --- | --- | --- | --- |"]
        lines += [f"| {n} | {f / 1e9:.2f} | {pk['fp32'] / 1e9:.0f} | {pk['fp32'] / f:.1f} | {pk['bf16'] / 1e9:.0f} "
                  f"| {pk['bf16'] / f:.1f} |" for n, f, pk in roofline]
    lines += ["", f"Peak resident memory of the process: {peak_mb:.0f} MB", "",
              f"Evaluation, {args.eval_episodes} pointmaze episodes of task 1 (random-init CoGHP, 1000-step episodes): "
              f"batched {batched:.2f} episodes/s, one at a time {single:.2f} episodes/s ({batched / single:.1f}x)", "",
              f"Runtime inference, `Policy.act` on 1 thread, policy {Path(str(policy_path)).name} (ms per action):", "",
              "| path | p50 | p99 |", "| --- | --- | --- |"]
    lines += [f"| {k} | {a:.3f} | {'-' if b != b else f'{b:.3f}'} |" for k, (a, b) in lat.items()]
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
