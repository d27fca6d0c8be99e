"""Evaluate a run, a checkpoint or an exported policy directory with OGBench's protocol.

The 5 evaluation tasks (`env.reset(options=dict(task_id=i))`), success = `info['success']` at the
end of the episode, the environment's own step limit, deterministic actions (temperature 0).
All episodes of a task step together: the policy runs once per step for every live episode.
Torch's threads follow `coghp_core.threads` (`--threads`, `evaluate(threads=)`: 0 follows the load).
A policy whose actions are not finite is refused (MuJoCo would take NaN silently and fail every episode).
"""
from __future__ import annotations

import argparse
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from coghp_core.agents import agent_entry, hierarchical_names
from coghp_core.backends import BACKENDS, acts_at
from coghp_core.checkpoint import build_agent, load_checkpoint, write_json
from coghp_core.envs import episode_seed, make_env, reset_env
from coghp_core.errors import CheckpointError, ConfigError
from coghp_core.policy_format import is_policy_dir
from coghp_core.runtime import Policy
from coghp_core.shipped import shipped_or_path
from coghp_core.threads import THREADS_HELP, check_threads, governed, governor_for

# Headless: MuJoCo's default GL (GLFW) warns that there is no X11 display when a manipulation env is
# made; EGL renders offscreen (sim_node does the same). It must be chosen before mujoco is imported.
if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

ActFn = Callable[[np.ndarray, np.ndarray], dict[str, np.ndarray]]
NUM_TASKS = 5


def agent_act_fn(agent, temperature: float = 0.0, seed: int = 0, subgoal_noise: float = 0.0) -> ActFn:
    """Wrap an agent's batched `act` as numpy in -> numpy out; `subgoal_noise` > 0 (hierarchical agents)
    adds N(0, subgoal_noise^2) to every generated subgoal latent (the paper's "-noise" ablation)."""
    gen = torch.Generator(device=agent.device).manual_seed(seed)  # sampling noise is drawn on the agent's device
    extra = {"subgoal_noise": subgoal_noise} if subgoal_noise else {}

    def act(obs: np.ndarray, goals: np.ndarray) -> dict[str, np.ndarray]:
        out = agent.act(torch.as_tensor(obs, dtype=torch.float32, device=agent.device),
                        torch.as_tensor(goals, dtype=torch.float32, device=agent.device), temperature, gen, **extra)
        return {k: v.cpu().numpy() for k, v in out.items()}

    return act


def policy_act_fn(policy, temperature: float = 0.0, seed: int = 0) -> ActFn:
    """Wrap an exported policy's batched `act_batch` (the networks the ROS node runs) as an ActFn."""
    gen = torch.Generator().manual_seed(seed)
    return lambda obs, goals: policy.act_batch(obs, goals, temperature, gen)


def make_quiet_env(env_name: str, **kwargs: Any):
    """`make_env` without gymnasium's float64-to-float32 bound warnings (OGBench's manipulation spaces)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*precision lowered by casting", category=UserWarning)
        return make_env(env_name, **kwargs)


@dataclass
class Evaluable:
    """What `coghp eval` and `coghp plot` act with: a trained run or an exported policy."""
    act: ActFn
    env_name: str
    agent: str
    step: int  # training updates behind it


def check_policy_fits_env(meta, env_name: str) -> None:
    """An exported policy's sizes and action bounds against the env it is about to drive."""
    env = make_quiet_env(env_name)
    try:
        obs_shape, space = env.observation_space.shape, env.action_space
    finally:
        env.close()
    fits = (obs_shape == (meta.obs_dim,) and space.shape == (meta.action_dim,)
            and np.allclose(space.low, meta.action_low) and np.allclose(space.high, meta.action_high))
    if not fits:
        raise CheckpointError(f"the policy ({meta.obs_dim}-D observations, actions in [{min(meta.action_low)}, "
                              f"{max(meta.action_high)}]^{meta.action_dim}) does not fit {env_name} "
                              f"({obs_shape[0]}-D, [{space.low.min()}, {space.high.max()}]^{space.shape[0]}): "
                              "pass the env it was trained for, or re-export it from its run")


def load_evaluable(path: str | Path, temperature: float = 0.0, seed: int = 0, subgoal_noise: float = 0.0,
                   env_name: str | None = None, backend: str = "torch") -> Evaluable:
    """A run directory, its checkpoint.pt, or a policy directory made by `coghp export` (a policy is
    checked against `env_name`, by default its own; a bare name not found as a path may name a shipped
    policy, e.g. pointmaze-medium-navigate). `backend` (a policy directory's): see `Policy.load`."""
    path = shipped_or_path(path)
    if subgoal_noise < 0:
        raise ConfigError(f"--subgoal-noise must be at least 0, got {subgoal_noise}")
    if is_policy_dir(path) and subgoal_noise:
        raise ConfigError(f"--subgoal-noise needs the run that made {path} (its checkpoint), not the exported policy")
    if backend != "torch":
        if not is_policy_dir(path):
            raise ConfigError(f"--backend {backend} acts through an exported policy's graph, and {path} is not one: "
                              f"coghp export {path} --out DIR --{backend}, then coghp eval DIR --backend {backend}")
        if not acts_at(backend, temperature):
            raise ConfigError(f"--backend {backend} acts at temperature 0 only: drop --temperature, or use the "
                              "torch backend")
    if is_policy_dir(path):
        policy = Policy.load(path, num_threads=None, backend=backend)  # None: evaluate() runs the thread policy
        m = policy.meta
        check_policy_fits_env(m, env_name or m.env_name)
        return Evaluable(policy_act_fn(policy, temperature, seed), m.env_name, m.agent, m.training_step)
    try:
        payload = load_checkpoint(path)
    except CheckpointError as exc:
        if Path(path).exists():
            raise
        raise CheckpointError(f"{path} does not exist: pass a run directory, its checkpoint.pt, or a policy "
                              "directory made by `coghp export`") from exc
    if subgoal_noise and not agent_entry(payload["agent"]).hierarchical:
        raise ConfigError(f"--subgoal-noise needs a hierarchical agent ({hierarchical_names()}); {path} is "
                          f"{payload['agent']}")
    agent = build_agent(payload, with_optimizers=False)
    return Evaluable(agent_act_fn(agent, temperature, seed, subgoal_noise), payload["env_name"], payload["agent"],
                     int(payload["step"]))


def run_task(envs: list, act: ActFn, task_id: int, seed: int, batched: bool = True,
             record: bool = False) -> dict[str, Any]:
    """Run one episode per env on `task_id` (env i reset with `seed + i`); returns successes and
    (if `record`) episode 0's trace."""
    n = len(envs)
    obs, goals = [], []
    saved = np.random.get_state()
    for i, env in enumerate(envs):
        ob, info = reset_env(env, seed + i, dict(task_id=task_id, render_goal=False))
        obs.append(ob)
        goals.append(info["goal"])
    np.random.set_state(saved)
    obs_arr, goal_arr = np.asarray(obs, np.float32), np.asarray(goals, np.float32)
    live = np.ones(n, dtype=bool)
    success = np.zeros(n, dtype=bool)
    trace: dict[str, list] = {"observations": [], "subgoals": [], "actions": []}
    steps = t = 0
    while live.any():
        idx = np.nonzero(live)[0]
        if batched:
            out = act(obs_arr[idx], goal_arr[idx])
        else:
            parts = [act(obs_arr[i:i + 1], goal_arr[i:i + 1]) for i in idx]
            out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        if not np.isfinite(out["actions"]).all():
            raise CheckpointError(f"the policy's actions are not finite (NaN or inf) at step {t} "
                                  f"of task {task_id}: its weights or outputs are broken; evaluate a healthy "
                                  "checkpoint or re-export the policy from one")
        if record and live[0]:
            trace["observations"].append(obs_arr[0].copy())
            trace["subgoals"].append(out["subgoals"][0])
            trace["actions"].append(out["actions"][0])
        for j, i in enumerate(idx):
            ob, _, terminated, truncated, info = envs[i].step(out["actions"][j])
            obs_arr[i] = ob
            if terminated or truncated:
                live[i] = False
                success[i] = bool(info["success"])
        steps += len(idx)
        t += 1
    result: dict[str, Any] = {"successes": success, "env_steps": steps, "goal": goal_arr[0]}
    if record:
        trace["observations"].append(obs_arr[0].copy())
        result["trace"] = {k: np.asarray(v) for k, v in trace.items()}
    return result


def evaluate(agent_or_act, env_name: str, tasks: list[int] | None = None, episodes: int = 50, seed: int = 0,
             temperature: float = 0.0, batched: bool = True, record: bool = False,
             show_progress: bool = True, threads: int = 0) -> dict[str, Any]:
    """OGBench evaluation: per-task and overall success rates (and episode-0 traces with `record`).
    `threads`: torch CPU threads, N or 0 to follow the machine's load (`coghp_core.threads`)."""
    tasks = tasks or list(range(1, NUM_TASKS + 1))
    act = agent_or_act if callable(agent_or_act) else agent_act_fn(agent_or_act, temperature, seed)
    act = governed(act, governor_for(threads))
    envs = [make_quiet_env(env_name) for _ in range(episodes)]
    per_task: dict[int, dict[str, Any]] = {}
    traces = {}
    t0 = time.perf_counter()
    total_steps = 0
    try:
        for task_id in tqdm(tasks, desc=f"eval {env_name}", disable=not show_progress, unit="task"):
            res = run_task(envs, act, task_id, seed=episode_seed(seed, task_id, 0), batched=batched, record=record)
            per_task[task_id] = {"success": float(res["successes"].mean()), "episodes": episodes}
            total_steps += res["env_steps"]
            if record:
                traces[task_id] = dict(res["trace"], goal=res["goal"])
    finally:
        for env in envs:
            env.close()
    wall = time.perf_counter() - t0
    overall = float(np.mean([v["success"] for v in per_task.values()]))
    out = {"env_name": env_name, "tasks": per_task, "overall": overall,
           "episodes_per_task": episodes, "seed": seed, "temperature": temperature, "wall_time_s": round(wall, 2),
           "env_steps": total_steps, "episodes_per_s": round(len(tasks) * episodes / wall, 3)}
    if record:
        out["traces"] = traces
    return out


def format_table(result: dict[str, Any]) -> str:
    lines = [f"{result['env_name']}  ({result['episodes_per_task']} episodes per task, "
             f"temperature {result['temperature']})",
             "task  success"]
    lines += [f"{t:>4}  {v['success'] * 100:6.1f} %" for t, v in result["tasks"].items()]
    lines.append(f" all  {result['overall'] * 100:6.1f} %")
    return "\n".join(lines)


def parse_tasks(text: str | None) -> list[int] | None:
    if not text:
        return None
    try:
        tasks = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(f"--tasks expects comma-separated task ids like 1,2,5, got {text!r}") from None
    bad = [t for t in tasks if not 1 <= t <= NUM_TASKS]
    if bad:
        raise ConfigError(f"task ids must be 1..{NUM_TASKS}, got {bad}")
    return tasks


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_path", metavar="RUN_OR_POLICY",
                   help="run directory, its checkpoint.pt, a policy directory made by coghp export, or a shipped "
                        "policy's name (e.g. pointmaze-medium-navigate)")
    p.add_argument("--episodes", type=int, default=50, help="episodes per task (OGBench's paper protocol: 50)")
    p.add_argument("--tasks", help="comma-separated evaluation task ids (default: 1,2,3,4,5)")
    p.add_argument("--seed", type=int, default=0,
                   help="base seed of the episodes' resets (episode k of task t: seed + 1000 t + k)")
    p.add_argument("--temperature", type=float, default=0.0, help="0: deterministic (Gaussian means)")
    p.add_argument("--unbatched", action="store_true", help="one policy call per episode per step (for timing)")
    p.add_argument("--json", dest="json_out", help="write the results as JSON here")
    p.add_argument("--env", dest="env_name", help="evaluate on another env than the one trained on")
    p.add_argument("--threads", type=int, default=0, help=THREADS_HELP)
    p.add_argument("--backend", choices=BACKENDS, default="torch",
                   help="an exported policy's inference backend (default: %(default)s, the reference): onnx or "
                        "onnx-int8 evaluate the graph a robot would run (python -m coghp_core.onnx_backend "
                        "POLICY_DIR [--int8] writes it)")
    p.add_argument("--subgoal-noise", type=float, default=0.0, metavar="SIGMA",
                   help="add N(0, SIGMA^2) to every generated subgoal latent (hierarchical agents, from a run; "
                        "the paper's -noise ablation)")


def check_json_target(path: Path) -> None:
    """Refuse a --json target that cannot be written before spending minutes evaluating."""
    if path.is_dir():
        raise ConfigError(f"--json {path} is a directory: pass a file name, e.g. {path / 'eval.json'}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"--json {path}: folder {parent} does not exist; create it or choose another path")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"--json {path}: folder {parent} is not writable; choose another path")


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {args.episodes}")
    if args.json_out:
        check_json_target(Path(args.json_out))
    check_threads(args.threads)  # before minutes of loading and evaluating
    source = load_evaluable(args.run_path, args.temperature, args.seed, args.subgoal_noise, args.env_name,
                            args.backend)
    env_name = args.env_name or source.env_name
    result = evaluate(source.act, env_name, tasks=parse_tasks(args.tasks), episodes=args.episodes, seed=args.seed,
                      temperature=args.temperature, batched=not args.unbatched, threads=args.threads)
    result["step"] = source.step
    if args.backend != "torch":
        result["backend"] = args.backend
    if args.subgoal_noise:
        result["subgoal_noise"] = args.subgoal_noise
    print(format_table(result))
    print(f"{result['episodes_per_s']} episodes/s, {result['wall_time_s']} s")
    if args.json_out:
        write_json(Path(args.json_out), result)
        print(f"wrote {args.json_out}")
    return 0
