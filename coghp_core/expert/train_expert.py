"""`coghp expert`: train OGBench's ant locomotion expert with online SAC, or evaluate one.

OGBench's recipe (data_gen_scripts/commands.sh, main_sac.py): `online-ant-xy-v0` for 400 000
environment steps, uniform random actions for the first 10 000, then one SAC update per step
(batch 256). Evaluation runs the deterministic actor (tanh of the mean) and reports the speed
along the commanded direction. Training checkpoints everything (networks, optimiser, replay
buffer, simulator and RNG states), so Ctrl-C and `--resume` continue the very same run.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from coghp_core.checkpoint import atomic_write_bytes, write_json
from coghp_core.errors import CheckpointError, ConfigError
from coghp_core.expert.locomotion import ROBOTS, get_env_state, make_xy_env, set_env_state
from coghp_core.expert.policy import ExpertPolicy
from coghp_core.expert.replay import ReplayBuffer
from coghp_core.expert.sac import SAC, SACConfig
from coghp_core.rundir import MetricsLog
from coghp_core.train import StopFlag

CHECKPOINT = "expert-checkpoint.pt"
BUFFER_SIZE = 1_000_000  # OGBench's; fixed, so that a resumed run may extend --steps
EVAL_SEED = 10_000  # evaluation episodes use seeds EVAL_SEED + episode, apart from training
EVAL_KEYS = ("eval_return", "eval_speed", "eval_length", "eval_fall_rate")  # metrics.csv columns, every row


def evaluate_expert(act, robot: str, episodes: int, seed: int = EVAL_SEED) -> dict[str, float]:
    """Deterministic episodes on the directional task. `act` maps an observation to an action.
    speed = mean displacement per second along the commanded direction; numpy's global RNG (the
    task's direction source) is restored afterwards so evaluation never perturbs training."""
    saved, threads = np.random.get_state(), torch.get_num_threads()
    torch.set_num_threads(1)  # batch-1 forwards: more threads only add synchronisation
    env = make_xy_env(robot)
    dt = env.unwrapped.dt
    rewards, lengths, falls = [], [], 0
    try:
        for ep in range(episodes):
            np.random.seed(seed + ep)
            ob, _ = env.reset(seed=seed + ep)
            done, total, n = False, 0.0, 0
            while not done:
                ob, r, terminated, truncated, _ = env.step(act(ob))
                total, n, done = total + r, n + 1, terminated or truncated
            falls += int(terminated)
            rewards.append(total)
            lengths.append(n)
    finally:
        env.close()
        np.random.set_state(saved)
        torch.set_num_threads(threads)
    return {"eval_return": float(np.mean(rewards)), "eval_speed": float(np.sum(rewards) / (np.sum(lengths) * dt)),
            "eval_length": float(np.mean(lengths)), "eval_fall_rate": falls / episodes}


class ExpertRun:
    """One SAC training run on a robot's directional task; `state()`/`restore()` make it resumable."""

    def __init__(self, robot: str, seed: int, steps: int, seed_steps: int, cfg: SACConfig):
        self.robot, self.seed, self.steps, self.seed_steps, self.cfg = robot, seed, steps, seed_steps, cfg
        self.env = make_xy_env(robot)
        obs_dim = self.env.observation_space.shape[0]
        action_dim = self.env.action_space.shape[0]
        self.sac = SAC(obs_dim, action_dim, cfg, seed)
        self.buffer = ReplayBuffer(obs_dim, action_dim, BUFFER_SIZE, seed)
        self.rng = np.random.default_rng(seed)  # random actions of the seed phase
        np.random.seed(seed)
        self.ob, _ = self.env.reset(seed=seed)
        self.i = 0  # environment steps taken
        self.ep_return, self.ep_len, self.last_returns = 0.0, 0, []

    def _action(self) -> np.ndarray:
        if self.i + 1 < self.seed_steps:
            return self.rng.uniform(-1.0, 1.0, self.sac.action_dim).astype(np.float32)
        obs = torch.from_numpy(np.asarray(self.ob, dtype=np.float32))
        return self.sac.act(obs).numpy()

    def step(self) -> dict[str, torch.Tensor] | None:
        """One environment step, then one update once the buffer holds `seed_steps` transitions."""
        action = self._action()
        next_ob, reward, terminated, truncated, _ = self.env.step(action)
        reward = float(reward)  # numpy scalars would not load with weights_only=True
        self.buffer.add(self.ob, action, reward, float(not terminated), next_ob)
        self.ob, self.i = next_ob, self.i + 1
        self.ep_return, self.ep_len = self.ep_return + reward, self.ep_len + 1
        if terminated or truncated:
            self.last_returns = (self.last_returns + [self.ep_return])[-10:]
            self.ep_return, self.ep_len = 0.0, 0
            self.ob, _ = self.env.reset()
        if self.buffer.size < self.seed_steps:
            return None
        return self.sac.update(self.buffer.sample(self.cfg.batch_size))

    def state(self) -> dict[str, Any]:
        return {"robot": self.robot, "seed": self.seed, "steps": self.steps, "seed_steps": self.seed_steps,
                "config": self.cfg.to_dict(), "sac": self.sac.training_state(), "buffer": self.buffer.state_dict(),
                "env": get_env_state(self.env), "ob": np.asarray(self.ob).tolist(), "rng": self.rng.bit_generator.state,
                "i": self.i, "ep_return": self.ep_return, "ep_len": self.ep_len, "last_returns": self.last_returns}

    @classmethod
    def restore(cls, state: dict[str, Any], steps: int | None = None) -> "ExpertRun":
        run = cls(state["robot"], state["seed"], steps or state["steps"], state["seed_steps"],
                  SACConfig.from_dict(state["config"]))
        run.sac.load_training_state(state["sac"])
        run.buffer.load_state_dict(state["buffer"])
        set_env_state(run.env, state["env"])
        run.ob = np.asarray(state["ob"], dtype=np.float64)
        run.rng.bit_generator.state = state["rng"]
        run.i, run.ep_return, run.ep_len = int(state["i"]), float(state["ep_return"]), int(state["ep_len"])
        run.last_returns = list(state["last_returns"])
        return run


def save_run(out: Path, run: ExpertRun) -> None:
    atomic_write_bytes(out / CHECKPOINT, lambda f: torch.save(run.state(), f))


def load_run(out: Path, steps: int | None = None) -> ExpertRun:
    p = out / CHECKPOINT
    if not p.is_file():
        raise CheckpointError(f"no {CHECKPOINT} in {out}: start a run with `coghp expert train --out {out}`")
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
        return ExpertRun.restore(state, steps)
    except CheckpointError:
        raise
    except Exception as exc:
        raise CheckpointError(f"{p} is not a readable expert checkpoint ({type(exc).__name__}); it may be "
                              "truncated or corrupt: start again with a new --out") from None


def train_expert(out: Path, robot: str = "ant", steps: int = 400_000, seed: int = 0, seed_steps: int = 10_000,
                 eval_every: int = 50_000, eval_episodes: int = 10, ckpt_every: int = 20_000, log_every: int = 5_000,
                 resume: bool = False, show_progress: bool = True, cfg: SACConfig | None = None) -> ExpertRun:
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        run = load_run(out, steps)
    else:
        if (out / CHECKPOINT).exists():
            raise ConfigError(f"{out} already holds an expert run: pass --resume to continue it, or another --out")
        run = ExpertRun(robot, seed, steps, seed_steps, cfg or SACConfig())
        write_json(out / "config.json", {"robot": robot, "seed": seed, "steps": steps, "seed_steps": seed_steps,
                                         "sac": run.sac.cfg.to_dict()})
    log = MetricsLog(out / "metrics.csv", run.i if resume else None)
    bar = tqdm(total=run.steps, initial=run.i, desc=f"SAC {run.robot}", disable=not show_progress,
               dynamic_ncols=True, smoothing=0.05)
    t0, info = time.time(), None
    with StopFlag() as stop:
        while run.i < run.steps and not stop.stop:
            info = run.step() or info
            bar.update(1)
            i = run.i
            if i % 1000 == 0 and run.last_returns:
                bar.set_postfix(ret=f"{np.mean(run.last_returns):.1f}")
            evaluated = _eval_and_save(out, run, eval_episodes) if i % eval_every == 0 or i == run.steps else {}
            if (i % log_every == 0 or evaluated) and info is not None:
                row = {"step": i, "time": time.time() - t0,
                       "train_return": float(np.mean(run.last_returns)) if run.last_returns else float("nan")}
                row.update({k: float(v) for k, v in info.items()})
                row.update({k: evaluated.get(k, float("nan")) for k in EVAL_KEYS})  # fixed csv header
                log.append(row)
                log.flush()
            if i % ckpt_every == 0 or i == run.steps:
                save_run(out, run)
        if stop.stop:
            save_run(out, run)
            bar.write(f"stopped at step {run.i}; continue with `coghp expert train --out {out} --resume`")
    bar.close()
    return run


def _eval_and_save(out: Path, run: ExpertRun, episodes: int) -> dict[str, float]:
    """Evaluate the current actor and write it as the expert (`expert.json` records the result)."""
    actor = run.sac.actor

    def act(ob):
        with torch.inference_mode():
            return actor.mode(torch.from_numpy(np.asarray(ob, dtype=np.float32))).numpy()

    metrics = evaluate_expert(act, run.robot, episodes)
    ExpertPolicy.save(out / "expert", run.sac, {
        "robot": run.robot, "env": ROBOTS[run.robot][0], "wrapper": "GymXYWrapper(resample_interval=100)",
        "train_steps": run.i, "seed": run.seed, "sac": run.sac.cfg.to_dict(), "eval_episodes": episodes,
        **metrics})
    tqdm.write(f"step {run.i}: eval speed {metrics['eval_speed']:.3f} m/s along the command, return "
               f"{metrics['eval_return']:.1f}, falls {metrics['eval_fall_rate']:.0%}")
    return metrics


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="expert_command", metavar="ACTION", required=True)
    t = sub.add_parser("train", help="train a locomotion expert with SAC (OGBench's recipe)",
                       formatter_class=p.formatter_class)
    t.add_argument("--robot", default="ant", choices=sorted(ROBOTS), help="which robot to train")
    t.add_argument("--steps", type=int, default=400_000, help="environment steps (OGBench: 400 000)")
    t.add_argument("--out", type=Path, default=Path("runs/expert-ant"),
                   help="run directory; the expert itself is written to OUT/expert at every evaluation")
    t.add_argument("--seed", type=int, default=0, help="seeds the networks, the replay sampling and the env")
    t.add_argument("--seed-steps", type=int, default=10_000, help="initial uniform-random steps")
    t.add_argument("--eval-every", type=int, default=50_000,
                   help="evaluate (speed along the command, fall rate) and write OUT/expert every N steps")
    t.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    t.add_argument("--ckpt-every", type=int, default=20_000, help="save the full training state every N steps")
    t.add_argument("--threads", type=int, default=1, help="torch threads (small networks: 1 is fastest)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    e = sub.add_parser("eval", help="evaluate an expert directory on its directional task",
                       formatter_class=p.formatter_class)
    e.add_argument("expert", type=Path, help="a directory with expert.json (e.g. experts/ant or RUN/expert)")
    e.add_argument("--episodes", type=int, default=10, help="evaluation episodes")


def run(args: argparse.Namespace) -> int:
    if args.expert_command == "eval":
        expert = ExpertPolicy.load(args.expert)
        m = evaluate_expert(expert.act, expert.meta["robot"], args.episodes)
        print(f"{args.expert}: speed {m['eval_speed']:.3f} m/s along the command, return {m['eval_return']:.1f}, "
              f"episode length {m['eval_length']:.0f}, falls {m['eval_fall_rate']:.0%} ({args.episodes} episodes)")
        return 0
    if args.steps <= args.seed_steps:
        raise ConfigError(f"--steps ({args.steps}) must exceed --seed-steps ({args.seed_steps})")
    torch.set_num_threads(max(1, args.threads))
    run = train_expert(args.out, args.robot, args.steps, args.seed, args.seed_steps, args.eval_every,
                       args.eval_episodes, args.ckpt_every, resume=args.resume)
    expert = args.out / "expert"
    if (expert / "expert.json").exists():
        meta = ExpertPolicy.load(expert).meta
        print(f"expert from step {meta['train_steps']} in {expert} (speed {meta['eval_speed']:.3f} m/s)"
              + ("" if run.i >= run.steps else f"; training stopped at step {run.i}"))
    return 0
