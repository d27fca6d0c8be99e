"""Generate a small pointmaze dataset, train CoGHP briefly, evaluate it, draw its subgoal chains and export it.

A few minutes on a laptop CPU; the numbers it prints come from a deliberately tiny budget (a few
hundred updates), so expect low success: it shows the whole pipeline working and what the method
draws (OUT/run/plots: the curves and one rollout per task with its decoded subgoal chains, as
`coghp plot` makes them), not the method's final performance (see benchmarks/results/ for real runs).
"""
from __future__ import annotations

import argparse
import shlex
from pathlib import Path

ENV = "pointmaze-medium-navigate-v0"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/quickstart", help="folder for the dataset, the run and the policy")
    p.add_argument("--episodes", type=int, default=100, help="training episodes to generate (OGBench: 1000)")
    p.add_argument("--steps", type=int, default=300, help="CoGHP updates")
    p.add_argument("--eval-episodes", type=int, default=4, help="evaluation episodes per task")
    p.add_argument("--seed", type=int, default=0, help="seeds the dataset, the training run and the evaluation")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (0: torch's default; 1 is fastest for these small networks)")
    p.add_argument("--every", type=int, default=50, help="draw the subgoal chain every N steps of each rollout")


def next_commands(out: Path, policy: Path) -> list[str]:
    """The full-size pipeline after the quickstart, with this quickstart's folders."""
    q = shlex.quote
    data = q(str(out / "data"))
    return [f"coghp datagen --env {ENV} --out {data}     # OGBench's full size: 1000 episodes",
            f"coghp train --env {ENV} --dataset-dir {data} --steps 25000 --eval-every 5000 --out runs/medium",
            "tensorboard --logdir runs     # the curves, live while a run trains",
            "coghp eval runs/medium --episodes 50 --json runs/medium/eval.json",
            "coghp plot runs/medium",
            "coghp export runs/medium --out policies/medium",
            f"coghp demo --policy {q(str(policy))}     # this quickstart's policy in the ROS 2 loop"]


def run(args: argparse.Namespace) -> int:
    import torch

    from coghp_core.checkpoint import build_agent, load_checkpoint
    from coghp_core.data.dataset import dataset_path
    from coghp_core.data.generate import generate
    from coghp_core.evaluate import evaluate, format_table
    from coghp_core.export import export
    from coghp_core.plots import plot_run
    from coghp_core.train import TrainSpec, resolve_precision, train

    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    data = out / "data"
    if not dataset_path(ENV, data).exists():
        print(f"[1/4] generating {ENV} ({args.episodes} episodes) with OGBench's oracle procedure")
        generate(ENV, data, episodes=args.episodes, seed=args.seed)
    spec = TrainSpec(env_name=ENV, steps=args.steps, seed=args.seed, dataset_dir=str(data), out=str(out / "run"),
                     log_every=25, ckpt_every=100, threads=args.threads)
    precision = resolve_precision(spec.precision, spec.train_device)
    print(f"[2/4] training CoGHP (paper preset, {precision}) for {args.steps} updates")
    run_dir = train(spec, overwrite=True)  # a quickstart again starts its demo run over
    print(f"[3/4] evaluating ({args.eval_episodes} episodes x 5 tasks, temperature 0)")
    agent = build_agent(load_checkpoint(run_dir), with_optimizers=False)
    print(format_table(evaluate(agent, ENV, episodes=args.eval_episodes, seed=args.seed)))
    print("[4/4] drawing the subgoal chains and exporting")
    for path in plot_run(run_dir, run_dir / "plots", [1, 2, 3, 4, 5], args.every):
        print(f"  wrote {path}")
    policy = export(run_dir, out / "policy")
    print(f"done: run in {run_dir}, policy in {policy} (a {args.steps}-update budget: reduced on purpose)")
    print("next, the full-size pipeline:", *next_commands(out, policy), sep="\n  ")
    return 0
