"""Train and evaluate OGBench's own JAX HIQL on a dataset from `coghp datagen` (calibration reference).

Not part of the product: it drives OGBench's published agent (their `impls/`, which must be on
PYTHONPATH, with jax, flax, distrax and ml_collections installed in a separate environment) on the
same `.npz` file our agents train on, and evaluates it with OGBench's own `evaluate`, so a gap
between their HIQL and ours can be told apart from seed spread.

    git clone https://github.com/seohongpark/ogbench /tmp/ogb   # or any local checkout
    python3 -m venv /tmp/jaxvenv && /tmp/jaxvenv/bin/pip install jax flax optax distrax ml_collections \
        absl-py tqdm ogbench==1.2.2 mujoco==4.0.1
    PYTHONPATH=/tmp/ogb/impls /tmp/jaxvenv/bin/python benchmarks/reference/ogbench_hiql.py \
        --dataset-dir data --seed 1 --steps 25000 --out /tmp/jax-hiql/seed1

Hyperparameters: OGBench's HIQL defaults with their pointmaze command (`high_alpha = low_alpha = 3`,
`impls/hyperparameters.sh`) and batch 256, as in DESIGN.md's calibration. Writes OUT/result.json
(per-task and overall success, wall time, updates/s), OUT/train.csv and OUT/params.npz (the trained parameters, which
`benchmarks/reference/hiql_from_jax.py` turns into a run this project's `coghp eval` and
`benchmarks/branch_diagnostic.py` read).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import time
from pathlib import Path

import flax
import jax
import numpy as np
import ogbench
from agents.hiql import HIQLAgent, get_config
from utils.datasets import Dataset, HGCDataset
from utils.evaluation import evaluate


def flat_params(agent: HIQLAgent) -> dict[str, np.ndarray]:
    """The network's parameters as plain arrays under Flax's paths, for `hiql_from_jax.py` (which needs no JAX)."""
    flat = flax.traverse_util.flatten_dict(flax.serialization.to_state_dict(agent.network.params), sep="/")
    return {k: np.asarray(v) for k, v in flat.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="pointmaze-medium-navigate-v0")
    p.add_argument("--dataset-dir", required=True, help="folder holding ENV.npz and ENV-val.npz")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=25000)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--log-every", type=int, default=1000)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    config = get_config()
    config.batch_size = args.batch_size
    config.high_alpha = 3.0
    config.low_alpha = 3.0
    dataset_dir = os.path.abspath(args.dataset_dir)
    if not os.path.exists(os.path.join(dataset_dir, f"{args.env}.npz")):
        raise SystemExit(f"no {args.env}.npz in {dataset_dir}: "
                         f"run `coghp datagen --env {args.env} --out {dataset_dir}`")
    # The file exists, so ogbench loads it and downloads nothing.
    env, train, _ = ogbench.make_env_and_datasets(args.env, dataset_dir=dataset_dir, compact_dataset=True)
    env.reset()
    dataset = HGCDataset(Dataset.create(**train), config)

    random.seed(args.seed)
    np.random.seed(args.seed)
    example = dataset.sample(1)
    agent = HIQLAgent.create(args.seed, example["observations"], example["actions"], config)

    rows = []
    t0 = time.time()
    for step in range(1, args.steps + 1):
        agent, info = agent.update(dataset.sample(config.batch_size))
        if step % args.log_every == 0:
            row = {"step": step, "time_s": round(time.time() - t0, 1)}
            row.update({k: float(v) for k, v in info.items()})
            rows.append(row)
            print(f"step {step} {row['time_s']} s value/value_loss {row.get('value/value_loss', float('nan')):.4f}",
                  flush=True)
    train_s = time.time() - t0

    if rows:
        with open(args.out / "train.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    np.savez(args.out / "params.npz", **flat_params(agent))

    agent_cpu = jax.device_put(agent, device=jax.devices("cpu")[0])
    tasks = {}
    t1 = time.time()
    for task_id, task in enumerate(env.unwrapped.task_infos, start=1):
        stats, _, _ = evaluate(agent=agent_cpu, env=env, task_id=task_id, config=config,
                               num_eval_episodes=args.eval_episodes, num_video_episodes=0, eval_temperature=0)
        tasks[task["task_name"]] = float(stats["success"])
        print(f"{task['task_name']}: {100 * stats['success']:.0f} %", flush=True)
    result = {"env": args.env, "seed": args.seed, "steps": args.steps, "batch_size": args.batch_size,
              "eval_episodes": args.eval_episodes, "success": float(np.mean(list(tasks.values()))),
              "tasks": tasks, "train_s": round(train_s, 1), "updates_per_s": round(args.steps / train_s, 2),
              "eval_s": round(time.time() - t1, 1), "jax": jax.__version__, "flax": flax.__version__}
    (args.out / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
