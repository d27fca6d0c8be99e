"""Train an agent on a locally generated OGBench dataset.

Writes RUN/config.json, RUN/metrics.csv (losses every --log-every steps), RUN/checkpoint.pt
(atomically, every --ckpt-every steps and at the end) and, with --eval-every, RUN/eval.csv.
Ctrl-C stops after the current update and saves a checkpoint; `coghp train --resume RUN`
continues exactly (same batches, optimiser state and step count) as if never stopped.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from coghp_core import presets
from coghp_core.agents import AGENTS, get_agent
from coghp_core.checkpoint import (CHECKPOINT_NAME, atomic_write_text, build_agent, load_checkpoint,
                                   save_checkpoint, write_json)
from coghp_core.data.sampling import GoalSampler, GoalSampling
from coghp_core.errors import ConfigError


@dataclass
class TrainSpec:
    env_name: str
    agent: str = "coghp"
    preset: str = "paper"
    steps: int = 1_000_000
    seed: int = 0
    dataset_dir: str = "data"
    out: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    log_every: int = 100
    ckpt_every: int = 5000
    eval_every: int = 0
    eval_episodes: int = 10
    threads: int = 0  # 0: torch's default
    device: str = "cpu"
    precision: str = "auto"  # for agents with a `precision` field (CoGHP): auto | fp32 | bf16


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """['num_subgoals=2', 'backbone=transformer'] -> {'num_subgoals': 2, 'backbone': 'transformer'}."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = value
    return out


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


PRECISIONS = ("auto", "fp32", "bf16")


def fast_bf16(device: str) -> bool:
    """Whether bf16 matmuls are fast here: a CUDA GPU with bf16, or a CPU with AMX tiles (where they
    run 5-7x faster than fp32; with AVX-512 BF16 alone the gain is small)."""
    if torch.device(device).type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(torch.cpu.get_capabilities().get("amx_tile", False))


def resolve_precision(requested: str, device: str) -> str:
    if requested not in PRECISIONS:
        raise ConfigError(f"--precision {requested!r} is not one of {', '.join(PRECISIONS)}")
    if requested != "auto":
        return requested
    return "bf16" if fast_bf16(device) else "fp32"


def make_config(spec: TrainSpec):
    _, cfg_cls = get_agent(spec.agent)
    values = cfg_cls().to_dict()
    values.update(presets.resolve(spec.agent, spec.env_name, spec.preset))
    if "precision" in values:
        set_value = spec.overrides.get("precision")
        if set_value is not None and spec.precision not in ("auto", set_value):
            raise ConfigError(f"--precision {spec.precision} and --set precision={set_value} disagree; give one")
        values["precision"] = set_value or resolve_precision(spec.precision, spec.device)
    elif spec.precision == "bf16":
        raise ConfigError(f"{spec.agent} trains in fp32 only; --precision bf16 applies to coghp")
    else:
        resolve_precision(spec.precision, spec.device)  # validates the name
    values.update(spec.overrides)
    return cfg_cls.from_dict(values)


def sampler_for(cfg, dataset: dict[str, np.ndarray]) -> GoalSampler:
    if hasattr(cfg, "make_sampler"):  # agents with extra goal rules (HIQL's low-level goals)
        return cfg.make_sampler(dataset)
    return GoalSampler(dataset, GoalSampling(
        discount=cfg.discount, value_p_curgoal=cfg.value_p_curgoal, value_p_trajgoal=cfg.value_p_trajgoal,
        value_p_randomgoal=cfg.value_p_randomgoal, num_subgoals=getattr(cfg, "num_subgoals", 0),
        subgoal_steps=getattr(cfg, "subgoal_steps", 1)))


class MetricsLog:
    """metrics.csv with a fixed header; on resume, rows past the checkpoint's step are dropped."""

    def __init__(self, path: Path, resume_step: int | None):
        self.path, self.fields, self.rows = path, None, []
        if resume_step is not None and path.exists():
            with path.open() as f:
                reader = csv.DictReader(f)
                self.fields = reader.fieldnames
                self.rows = [r for r in reader if int(float(r["step"])) <= resume_step]
        self.flush()

    def append(self, row: dict[str, float]) -> None:
        if self.fields is None:
            self.fields = list(row)
        self.rows.append({k: row.get(k, "") for k in self.fields})

    def flush(self) -> None:
        if self.fields is None:
            return
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.fields)
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())


class StopFlag:
    """Turns SIGINT/SIGTERM into a flag checked between updates, so no update is cut in half."""

    def __init__(self):
        self.stop = False
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.stop:  # second Ctrl-C: give up at once
            raise KeyboardInterrupt
        self.stop = True

    def __exit__(self, *exc):
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def train(spec: TrainSpec, resume: str | None = None, show_progress: bool = True) -> Path:
    from coghp_core.data.dataset import load as load_dataset

    if resume:
        run = Path(resume)
        saved = json.loads((run / "config.json").read_text())
        steps = spec.steps if spec.steps != TrainSpec.steps else saved["spec"]["steps"]
        threads = spec.threads or saved["spec"].get("threads", 0)  # the run's own thread count unless overridden
        spec = TrainSpec(**dict(saved["spec"], steps=steps, threads=threads))
        payload = load_checkpoint(run / CHECKPOINT_NAME)
        agent = build_agent(payload, spec.device)
        cfg = agent.cfg
        np_rng = np.random.default_rng()
        np_rng.bit_generator.state = payload["np_rng"]
        torch.set_rng_state(payload["torch_rng"])
        elapsed = float(payload.get("wall_time", 0.0))
    else:
        cfg = make_config(spec)
        run = Path(spec.out or f"runs/{spec.env_name}-{spec.agent}-s{spec.seed}")
        run.mkdir(parents=True, exist_ok=True)
        agent = None
        elapsed = 0.0
    if spec.threads:
        torch.set_num_threads(spec.threads)
    _, train_ds, _ = load_dataset(spec.env_name, spec.dataset_dir)
    obs_dim, action_dim = train_ds["observations"].shape[1], train_ds["actions"].shape[1]
    if agent is None:
        agent_cls, _ = get_agent(spec.agent)
        agent = agent_cls(obs_dim, action_dim, cfg, device=spec.device, seed=spec.seed)
        np_rng = np.random.default_rng(spec.seed)
        write_json(run / "config.json", {"spec": spec.__dict__, "config": cfg.to_dict(), "obs_dim": obs_dim,
                                         "action_dim": action_dim, "commit": git_commit(),
                                         "dataset_size": int(len(train_ds["observations"]))})
    sampler = sampler_for(cfg, train_ds)
    metrics = MetricsLog(run / "metrics.csv", agent.step if resume else None)

    def checkpoint() -> None:
        save_checkpoint(run / CHECKPOINT_NAME, {
            "agent": spec.agent, "env_name": spec.env_name, "config": cfg.to_dict(), "obs_dim": obs_dim,
            "action_dim": action_dim, "state": agent.state_dict(), "step": agent.step,
            "np_rng": np_rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "wall_time": elapsed})
        metrics.flush()

    precision = f" [{cfg.precision}]" if hasattr(cfg, "precision") else ""
    bar = tqdm(total=spec.steps, initial=agent.step, desc=f"train {spec.agent} {spec.env_name}{precision}",
               disable=not show_progress, dynamic_ncols=True, unit="step")
    t_last, steps_last = time.perf_counter(), agent.step
    with StopFlag() as flag:
        while agent.step < spec.steps and not flag.stop:
            t0 = time.perf_counter()
            info = agent.update(sampler.sample(cfg.batch_size, np_rng))
            elapsed += time.perf_counter() - t0
            bar.update(1)
            if agent.step % spec.log_every == 0 or agent.step == spec.steps:
                info = {k: float(v) for k, v in info.items()}
                now = time.perf_counter()
                rate = (agent.step - steps_last) / max(now - t_last, 1e-9)
                t_last, steps_last = now, agent.step
                metrics.append({"step": agent.step, "train_time": round(elapsed, 3), "updates_per_s": round(rate, 2),
                                **{k: round(v, 6) for k, v in info.items()}})
                bar.set_postfix({k.split("/")[0][:3] + "_" + k.split("/")[1][:4]: f"{v:.3g}"
                                 for k, v in info.items() if k.endswith("loss")})
            if spec.eval_every and agent.step % spec.eval_every == 0:
                run_periodic_eval(agent, spec, run)
            if agent.step % spec.ckpt_every == 0:
                checkpoint()
    checkpoint()
    bar.close()
    if flag.stop:
        print(f"stopped at step {agent.step}; checkpoint saved. Continue with: coghp train --resume {run}")
    return run


def run_periodic_eval(agent, spec: TrainSpec, run: Path) -> None:
    from coghp_core.evaluate import evaluate

    result = evaluate(agent, spec.env_name, episodes=spec.eval_episodes, seed=spec.seed, show_progress=False)
    path = run / "eval.csv"
    new = not path.exists()
    with path.open("a") as f:
        if new:
            f.write("step,overall," + ",".join(f"task{t}" for t in result["tasks"]) + "\n")
        f.write(f"{agent.step},{result['overall']:.4f}," + ",".join(f"{v['success']:.4f}" for v in result["tasks"].values()) + "\n")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", dest="env_name", help="OGBench dataset name, e.g. pointmaze-medium-navigate-v0")
    p.add_argument("--agent", default="coghp", choices=list(AGENTS), metavar="AGENT",
                   help=f"agent to train: {', '.join(AGENTS)}")
    p.add_argument("--preset", default="paper", help=f"hyperparameter preset: {', '.join(presets.PRESETS)} or none")
    p.add_argument("--steps", type=int, default=TrainSpec.steps, help="total gradient steps (the paper uses 1M)")
    p.add_argument("--seed", type=int, default=0, help="seeds the networks' initialisation and the batch sampling")
    p.add_argument("--dataset-dir", default="data", help="folder with ENV.npz and ENV-val.npz (made by coghp datagen)")
    p.add_argument("--out", help="run directory (default: runs/ENV-AGENT-sSEED)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set num_subgoals=2 --set backbone=transformer")
    p.add_argument("--resume", metavar="RUN", help="continue the run in RUN exactly where its checkpoint stopped")
    p.add_argument("--log-every", type=int, default=100, help="append the losses to RUN/metrics.csv every N steps")
    p.add_argument("--ckpt-every", type=int, default=5000, help="save RUN/checkpoint.pt every N steps (and at the end)")
    p.add_argument("--eval-every", type=int, default=0, help="evaluate every N steps into RUN/eval.csv (0: off)")
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per task for periodic evaluation")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (cuda needs a CUDA build of torch)")
    p.add_argument("--precision", default="auto", choices=PRECISIONS,
                   help="CoGHP update precision: bf16 autocast (losses and advantages in fp32) or fp32; "
                        "auto picks bf16 on CPUs with AMX and on CUDA GPUs with bf16, else fp32. "
                        "Acting and evaluation are always fp32.")
    p.add_argument("--print-config", action="store_true", help="print the resolved config as JSON and exit")


def run(args: argparse.Namespace) -> int:
    if not args.resume and not args.env_name:
        raise ConfigError("--env is required (or --resume RUN)")
    spec = TrainSpec(env_name=args.env_name or "", agent=args.agent, preset=args.preset, steps=args.steps,
                     seed=args.seed, dataset_dir=args.dataset_dir, out=args.out,
                     overrides=parse_overrides(args.overrides), log_every=args.log_every, ckpt_every=args.ckpt_every,
                     eval_every=args.eval_every, eval_episodes=args.eval_episodes, threads=args.threads,
                     device=args.device, precision=args.precision)
    if args.print_config:
        print(json.dumps(make_config(spec).to_dict(), indent=2))
        return 0
    out = train(spec, resume=args.resume)
    print(f"run saved in {out}")
    return 0
