"""Training speed of the whole `coghp train` CLI against the authors' JAX CoGHP `update`, in one run.

Ours: `coghp train` on pointmaze-medium-navigate (default threads, sampling, logging and a checkpoint
every 500 updates included), updates/s read from its metrics.csv after the first 100 updates (the
thread governor's probes). Theirs: their agent's jitted `update` on batches of the same shape (B 256,
their default config = the pointmaze preset), after compilation. The two sides alternate, `--rounds`
times each. `--busy` keeps the other core busy with a second `coghp train --threads 1` during every
timing (the case the compute plan runs: two trainings side by side).

Their code never enters this project: fetch their repository into a temporary folder and give a
Python that has jax, flax, distrax, optax and ml_collections (a separate venv):

    .venv/bin/python benchmarks/vs_authors_jax.py --authors-dir /tmp/authors/impls \\
        --jax-python /tmp/jaxenv/bin/python --dataset-dir data [--busy]
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from coghp_core.machine import cpu_summary

ENV = "pointmaze-medium-navigate-v0"
REPO = Path(__file__).resolve().parents[1]
COGHP = [sys.executable, "-m", "coghp_core.cli"]
SKIP = 100  # updates at the start left out: the thread governor probes thread counts there

# Runs under --jax-python with argv [authors_dir, updates]; prints one JSON line.
JAX_TIMING = r"""
import json, sys, time
import numpy as np
import distrax, flax  # their package expects these imported before its own modules
sys.path.insert(0, sys.argv[1])
import jax, jax.numpy as jnp
from agents.coghp import CoGHPAgent, get_config
n = int(sys.argv[2]); cfg = get_config(); b, d, a, h = 256, 2, 2, cfg['num_subgoals']
rng = np.random.default_rng(0)
def batch():
    f = lambda *s: rng.normal(size=s).astype(np.float32) * 5
    return {k: jnp.asarray(v) for k, v in dict(
        observations=f(b, d), next_observations=f(b, d), value_goals=f(b, d),
        rewards=-(rng.random(b) > 0.2).astype(np.float32), masks=(rng.random(b) > 0.2).astype(np.float32),
        actions=np.clip(f(b, a), -1, 1), high_actor_goals=f(b, d), high_actor_targets=f(b, h, d)).items()}
batches = [batch() for _ in range(8)]
agent = CoGHPAgent.create(0, np.asarray(batches[0]['observations']), np.asarray(batches[0]['actions']), cfg)
t = time.perf_counter()
for i in range(6):
    agent, info = agent.update(batches[i % 8])
jax.block_until_ready(info)
warm = time.perf_counter() - t
t = time.perf_counter()
for i in range(n):
    agent, info = agent.update(batches[i % 8])
jax.block_until_ready(info)
dt = time.perf_counter() - t
print(json.dumps(dict(updates=n, seconds=dt, updates_per_s=n / dt, compile_and_warmup_s=warm)))
"""


def cli_rate(metrics_csv: Path, log_every: int) -> tuple[float, int]:
    """(updates/s after the first SKIP updates, last thread count) from a `coghp train` metrics.csv."""
    rows = [r for r in csv.DictReader(metrics_csv.open()) if int(r["step"]) > SKIP]
    if not rows:
        raise SystemExit(f"{metrics_csv} has no rows after step {SKIP}: train longer (--steps)")
    seconds = sum(log_every / float(r["updates_per_s"]) for r in rows)
    return log_every * len(rows) / seconds, int(rows[-1]["threads"])


def time_ours(dataset_dir: str, steps: int, preset: str, threads: int, precision: str) -> dict:
    log_every = 50
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        proc = subprocess.run([*COGHP, "train", "--env", ENV, "--dataset-dir", dataset_dir, "--out", str(run),
                               "--steps", str(steps), "--preset", preset, "--threads", str(threads), "--log-every",
                               str(log_every), "--ckpt-every", "500", "--eval-every", "0", "--precision", precision,
                               "--no-tensorboard"],
                              cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"coghp train failed: {proc.stderr.strip()[-400:]}")
        rate, last_threads = cli_rate(run / "metrics.csv", log_every)
        trained_in = json.loads((run / "config.json").read_text())["config"]["precision"]
    return dict(side="ours", preset=preset, threads=threads, last_threads=last_threads, precision=precision,
                trained_in=trained_in, updates_per_s=rate)


def time_theirs(jax_python: str, authors_dir: str, updates: int) -> dict:
    proc = subprocess.run([jax_python, "-c", JAX_TIMING, authors_dir, str(updates)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"the authors' agent did not run under {jax_python}: {proc.stderr.strip()[-400:]}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    return dict(side="theirs", preset="their default (pointmaze)", threads="XLA", **result)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--authors-dir", required=True, help="the `impls` folder of their repository (a temporary copy)")
    p.add_argument("--jax-python", required=True, help="a Python with jax, flax, distrax, optax, ml_collections")
    p.add_argument("--dataset-dir", default="data", help=f"holds {ENV}.npz (coghp datagen)")
    p.add_argument("--steps", type=int, default=700, help="updates per `coghp train` timing (the first 100 skipped)")
    p.add_argument("--jax-updates", type=int, default=400, help="timed updates per JAX timing")
    p.add_argument("--presets", default="paper,authors", help="our presets to time, comma-separated")
    p.add_argument("--precisions", default="auto",
                   help="our --precision values to time, comma-separated (auto: what the default run picks)")
    p.add_argument("--rounds", type=int, default=1, help="alternations of the two sides")
    p.add_argument("--busy", action="store_true", help="a second `coghp train --threads 1` runs throughout")
    p.add_argument("--out", type=Path, help="append the results as JSON lines here")
    args = p.parse_args()
    if not Path(args.authors_dir, "agents", "coghp.py").exists():
        raise SystemExit(f"{args.authors_dir}/agents/coghp.py not found: pass their repository's impls folder")
    if not Path(args.dataset_dir, f"{ENV}.npz").exists():
        raise SystemExit(f"no {ENV}.npz in {args.dataset_dir}: run `coghp datagen --env {ENV} --out DIR` first")
    load = None
    load_dir = tempfile.TemporaryDirectory()  # the load run's checkpoints go away with it
    if args.busy:
        load = subprocess.Popen([*COGHP, "train", "--env", ENV, "--dataset-dir", args.dataset_dir, "--out",
                                 f"{load_dir.name}/load", "--steps", "1000000", "--threads", "1", "--eval-every", "0",
                                 "--no-tensorboard"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(20)  # past its start-up, into steady updates
    results = []
    try:
        for _ in range(args.rounds):
            for preset in args.presets.split(","):
                for precision in args.precisions.split(","):
                    results.append(time_ours(args.dataset_dir, args.steps, preset, 0, precision))
            results.append(time_theirs(args.jax_python, args.authors_dir, args.jax_updates))
    finally:
        if load is not None:
            load.terminate()
            load.wait()
        load_dir.cleanup()
    stamp = dict(cpu=cpu_summary(), busy=args.busy,
                 time=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), load_1min=os.getloadavg()[0])
    theirs = statistics.median(r["updates_per_s"] for r in results if r["side"] == "theirs")
    print(f"Machine: {stamp['cpu']}, {'busy' if args.busy else 'quiet'}, load {stamp['load_1min']:.2f}, "
          f"{stamp['time']}\n")
    print("| side | preset | precision | threads | updates/s | vs theirs |\n| --- | --- | --- | --- | --- | --- |")
    for r in results:
        r.update(stamp)
        threads = f"{r['threads']} (ended on {r['last_threads']})" if r["side"] == "ours" else r["threads"]
        precision = f"{r['precision']} ({r['trained_in']})" if r["side"] == "ours" else "fp32"
        print(f"| {r['side']} | {r['preset']} | {precision} | {threads} | {r['updates_per_s']:.2f} | "
              f"{r['updates_per_s'] / theirs:.2f}x |")
    if args.out:
        with args.out.open("a") as f:
            for r in results:
                f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    main()
