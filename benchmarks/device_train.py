"""Turn a few minutes of a lent accelerator into a run directory the CPU machine can evaluate and ship.

Trains `coghp train` on --device for --minutes of wall-clock time, then stops it the way Ctrl-C
does (the checkpoint is written at the step reached: `coghp train --resume OUT` continues it
exactly there, `coghp train --resume OUT --device cpu` on the CPU machine), and writes
OUT/device_train.json: device, minutes, steps reached, updates/s over this session. The dataset
is generated first when DATASET_DIR lacks it, on all the machine's cores (the lent
machine starts bare; antmaze data need --expert).

    .venv/bin/python benchmarks/device_train.py --env pointmaze-medium-navigate-v0 --minutes 5 \
        --device cuda --out $OUT/pointmaze-medium [--resume] [-- --set lr=1e-4 ...]

Everything after `--` goes to `coghp train` unchanged. With --resume an existing OUT continues.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def coghp(*args: str) -> list[str]:
    return [sys.executable, "-m", "coghp_core.cli", *args]


def ensure_dataset(env: str, dataset_dir: Path, expert: str | None) -> None:
    if (dataset_dir / f"{env}.npz").exists():
        return
    # The lent machine's cores collect side by side: another sample of the same procedure than the
    # single-stream files of `coghp datagen` here (its --workers), not the same bytes.
    cmd = coghp("datagen", "--env", env, "--out", str(dataset_dir), "--workers", str(os.cpu_count() or 1),
                *(["--expert", expert] if expert else []))
    print("generating the dataset:", " ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True)


def last_step(run: Path) -> int:
    try:
        rows = list(csv.DictReader((run / "metrics.csv").open()))
    except FileNotFoundError:
        return 0
    return int(rows[-1]["step"]) if rows else 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", required=True, help="dataset / environment name")
    p.add_argument("--minutes", type=float, required=True, help="wall-clock training time before the stop")
    p.add_argument("--out", required=True, help="run directory to write (and bring back)")
    p.add_argument("--device", default="cuda", help="torch device for training")
    p.add_argument("--preset", default="paper", help="coghp train --preset")
    p.add_argument("--steps", type=int, default=1_000_000, help="coghp train --steps (the run's total budget)")
    p.add_argument("--dataset-dir", default="data", help="where ENV.npz is, or is generated")
    p.add_argument("--expert", default=None, help="locomotion expert for antmaze datasets (experts/ant)")
    p.add_argument("--resume", action="store_true", help="continue OUT instead of starting it")
    args = p.parse_args(argv)

    out = Path(args.out)
    if args.resume:
        cmd = coghp("train", "--resume", str(out), "--steps", str(args.steps), *extra)
    else:
        ensure_dataset(args.env, Path(args.dataset_dir), args.expert)
        cmd = coghp("train", "--env", args.env, "--dataset-dir", args.dataset_dir, "--preset", args.preset,
                    "--steps", str(args.steps), "--device", args.device, "--out", str(out), *extra)
    start_step = last_step(out) if args.resume else 0
    print("training:", " ".join(cmd[2:]), flush=True)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        proc.wait(timeout=args.minutes * 60)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # train finishes its update, checkpoints, exits 130
        proc.wait()
    seconds = time.monotonic() - t0
    if proc.returncode not in (0, 130):
        print(f"device_train: coghp train exited {proc.returncode}", file=sys.stderr)
        return proc.returncode
    steps = last_step(out)
    device = args.device
    try:
        import torch

        if device.startswith("cuda") and torch.cuda.is_available():
            device = f"{device} ({torch.cuda.get_device_name(torch.device(device))})"
    except ImportError:
        pass
    summary = {"env": args.env, "device": device, "minutes": round(seconds / 60, 2), "start_step": start_step,
               "steps": steps, "updates_per_s_incl_startup": round((steps - start_step) / seconds, 2),
               "command": " ".join(cmd[2:])}
    (out / "device_train.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
