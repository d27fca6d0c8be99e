"""Generate a small pointmaze dataset, train CoGHP briefly, evaluate it, draw its subgoal chains and export it.

A few minutes on a laptop CPU; the numbers it prints come from a deliberately tiny budget (a few
hundred updates), so expect low success: it shows the whole pipeline working and what the method
draws (OUT/run/plots: the curves and one rollout per task with its decoded subgoal chains, as
`coghp plot` makes them), not the method's final performance (see benchmarks/results/ for real runs).
The evaluation goes to OUT/run/eval.json, which the curves and the exported policy's card show.
"""
from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from coghp_core.threads import THREADS_HELP

ENV = "pointmaze-medium-navigate-v0"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/quickstart", help="folder for the dataset, the run and the policy")
    p.add_argument("--episodes", type=int, default=100, help="training episodes to generate (OGBench: 1000)")
    p.add_argument("--steps", type=int, default=300, help="CoGHP updates")
    p.add_argument("--eval-episodes", type=int, default=4, help="evaluation episodes per task")
    p.add_argument("--seed", type=int, default=0, help="seeds the dataset, the training run and the evaluation")
    p.add_argument("--threads", type=int, default=0, help=THREADS_HELP)
    p.add_argument("--every", type=int, default=50, help="draw the subgoal chain every N steps of each rollout")


def next_commands(threads: int = 0) -> list[str]:
    """The full-size pipeline after the quickstart (README's "Getting started" step 3)."""
    from coghp_core.suggest import pipeline_commands

    return pipeline_commands(ENV, "data", "runs/medium", "policies/medium", threads=threads)


def run(args: argparse.Namespace) -> int:
    from coghp_core.checkpoint import build_agent, load_checkpoint, write_json
    from coghp_core.data.dataset import dataset_path
    from coghp_core.data.generate import generate
    from coghp_core.evaluate import evaluate, format_table
    from coghp_core.export import export
    from coghp_core.plots import plot_run
    from coghp_core.threads import check_threads
    from coghp_core.train import TrainSpec, resolve_precision, train

    check_threads(args.threads)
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
    payload = load_checkpoint(run_dir)
    result = evaluate(build_agent(payload, with_optimizers=False), ENV, episodes=args.eval_episodes, seed=args.seed,
                      threads=args.threads)
    result["step"] = int(payload["step"])  # what export's card and the curves match the evaluation by
    write_json(run_dir / "eval.json", result)
    print(format_table(result))
    print("[4/4] drawing the subgoal chains and exporting")
    for path in plot_run(run_dir, run_dir / "plots", [1, 2, 3, 4, 5], args.every, args.threads):
        print(f"  wrote {path}")
    policy = export(run_dir, out / "policy")
    print(f"done: run in {run_dir}, policy in {policy} (a {args.steps}-update budget: reduced on purpose)")
    print(f"watch it act in the ROS 2 loop: coghp demo --policy {shlex.quote(str(policy))}")
    print("next, the full-size pipeline:", *next_commands(args.threads), sep="\n  ")
    return 0
