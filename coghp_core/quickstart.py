"""Generate a small pointmaze dataset, train CoGHP briefly, evaluate, plot and export it.

A few minutes on a laptop CPU; the numbers it prints come from a deliberately tiny budget (a few
hundred updates), so expect low success: it shows the whole pipeline working, not the method's
final performance (see benchmarks/results/ for real runs).
"""
from __future__ import annotations

import argparse
from pathlib import Path

ENV = "pointmaze-medium-navigate-v0"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/quickstart", help="folder for the dataset, the run and the policy")
    p.add_argument("--episodes", type=int, default=100, help="training episodes to generate (OGBench: 1000)")
    p.add_argument("--steps", type=int, default=300, help="CoGHP updates")
    p.add_argument("--eval-episodes", type=int, default=4, help="evaluation episodes per task")


def run(args: argparse.Namespace) -> int:
    from coghp_core.data.dataset import dataset_path
    from coghp_core.data.generate import generate
    from coghp_core.evaluate import evaluate, format_table
    from coghp_core.checkpoint import build_agent, load_checkpoint
    from coghp_core.export import export
    from coghp_core.plots import plot_curves
    from coghp_core.train import TrainSpec, resolve_precision, train

    out = Path(args.out)
    data = out / "data"
    if not dataset_path(ENV, data).exists():
        print(f"[1/4] generating {ENV} ({args.episodes} episodes) with OGBench's oracle procedure")
        generate(ENV, data, episodes=args.episodes, seed=0)
    spec = TrainSpec(env_name=ENV, steps=args.steps, dataset_dir=str(data), out=str(out / "run"), log_every=25,
                     ckpt_every=100)
    print(f"[2/4] training CoGHP (paper preset, {resolve_precision(spec.precision, spec.device)}) for {args.steps} updates")
    run_dir = train(spec)
    print(f"[3/4] evaluating ({args.eval_episodes} episodes x 5 tasks, temperature 0)")
    agent = build_agent(load_checkpoint(run_dir), with_optimizers=False)
    result = evaluate(agent, ENV, episodes=args.eval_episodes)
    print(format_table(result))
    print("[4/4] plotting and exporting")
    plot_curves(run_dir, run_dir)
    policy = export(run_dir, out / "policy")
    print(f"done: run in {run_dir}, policy in {policy} (a {args.steps}-update budget: reduced on purpose)")
    return 0
