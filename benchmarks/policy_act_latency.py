"""Batch-1 action latency of the runtime backends: torch `Policy.act`, and onnxruntime `OnnxPolicy.act` on
the fp32 graph and on its int8 twin.

One thread each (torch.set_num_threads(1); onnxruntime intra_op_num_threads=1), the same
observation/goal pairs, with the subgoal chain decoded (what policy_node does for a visualising
subscriber). The backends run in alternating blocks of calls, so that a change in the machine's
load during the run lands on all. Each policy's graphs are exported to a temporary directory
(`export_onnx` checks them against `Policy.act` first); the largest difference from torch on the
timed inputs is reported next to the timings.

    .venv/bin/python benchmarks/policy_act_latency.py [--policy POLICY_DIR ...] [--periods 0,2] [--out results.md]

Each policy is timed back to back and at a controller's cadence (`--periods`, ms between calls):
back to back the weights stay in the caches, paced they may be evicted between calls.

Target (issue 33, on a quiet machine, fastest backend): p99 <= 1 ms.
"""
from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime
import torch

from coghp_core.machine import cpu_summary
from coghp_core.onnx_backend import OnnxPolicy, deviation, export_onnx, probe_inputs
from coghp_core.runtime import Policy

POLICIES = Path(__file__).resolve().parents[1] / "policies"


def load_average() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def time_backends(backends: dict[str, object], pairs: list, samples: int, block: int, warmup: int,
                  rewarm: int = 0, period: float = 0.0) -> dict[str, np.ndarray]:
    """Per backend, `samples` call times in seconds, measured in alternating blocks of `block` calls.

    Each block starts with `rewarm` untimed calls: the first calls after the other backend ran pay for
    its cache footprint (measured: they were every one of onnxruntime's slowest 1 %), which a
    controller acting through one backend never does. `period` > 0 paces the timed calls at that
    interval (sleeping in between), as a controller answering a sensor stream does; back to back
    (0), the weights stay in the caches between calls, which they need not at a controller's cadence."""
    for policy in backends.values():
        for i in range(warmup):
            policy.act(*pairs[i % len(pairs)])
    times: dict[str, list[float]] = {name: [] for name in backends}
    clock = time.perf_counter
    for start in range(0, samples, block):
        for name, policy in backends.items():
            act, out = policy.act, times[name]
            for i in range(start, start + rewarm):
                act(*pairs[i % len(pairs)])
            due = clock()
            for i in range(start, min(start + block, samples)):
                obs, goal = pairs[i % len(pairs)]
                if period:
                    due += period
                    time.sleep(max(0.0, due - clock()))
                t0 = clock()
                act(obs, goal)
                out.append(clock() - t0)
    return {name: np.asarray(t) for name, t in times.items()}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", action="append", metavar="POLICY_DIR",
                   help="an exported CoGHP policy (repeatable; default: every policy in policies/)")
    p.add_argument("--samples", type=int, default=3000, help="timed calls per backend and policy")
    p.add_argument("--block", type=int, default=100, help="calls per block before switching backend")
    p.add_argument("--warmup", type=int, default=300, help="untimed calls per backend first")
    p.add_argument("--rewarm", type=int, default=10,
                   help="untimed calls at the start of every block (after the other backend ran)")
    p.add_argument("--periods", type=lambda v: [float(x) for x in v.split(",")], default=[0.0, 2.0],
                   metavar="MS,MS", help="call cadences to time, in ms between calls: 0 = back to back, 2 = a "
                   "500 Hz controller (default: 0,2)")
    p.add_argument("--out", metavar="FILE", help="also write the report as Markdown here")
    args = p.parse_args()
    dirs = [Path(d) for d in args.policy] if args.policy else sorted(d for d in POLICIES.iterdir()
                                                                     if (d / "policy.json").is_file())
    before = load_average()
    python = os.path.relpath(sys.executable) if Path(sys.executable).is_relative_to(Path.cwd()) else sys.executable
    header = [f"Command: `{shlex.join([python, *sys.argv])}` "
              f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})  ",
              f"Machine: {cpu_summary()}, {os.cpu_count()} cores, Linux {platform.release()}, "
              f"Python {platform.python_version()}, torch {torch.__version__}, onnxruntime {onnxruntime.__version__}  ",
              "Precision fp32, onnxruntime int8: int8 matrix weights; batch 1; one thread each; subgoals decoded; "
              f"{args.samples} calls per backend in alternating blocks of {args.block} "
              f"after {args.warmup} warm-up calls, each block after {args.rewarm} untimed calls.",
              "", "| policy | calls | backend | p50 | p99 | max | mean | max difference (action / subgoals, rel.) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    print("\n".join(header), flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for d in dirs:
            torch_policy = Policy.load(d, num_threads=1)
            torch.set_num_threads(1)  # whatever Policy.load's thread policy chose
            backends = {"torch": torch_policy}
            for name, int8 in (("onnxruntime", False), ("onnxruntime int8", True)):
                model = export_onnx(torch_policy, Path(tmp) / f"{d.name}{'-int8' if int8 else ''}.onnx", int8=int8)
                backends[name] = OnnxPolicy.load(d, num_threads=1, model=model)
            pairs = probe_inputs(torch_policy.meta, 64, seed=7)
            diff = {"torch": "reference"}
            for name in list(backends)[1:]:
                devs = [deviation(torch_policy.act(o, g), backends[name].act(o, g)) for o, g in pairs]
                diff[name] = f"{max(x['action'] for x in devs):.1e} / {max(x['subgoals'] for x in devs):.1e}"
            for period in args.periods:
                cadence = "back to back" if not period else f"every {period:g} ms"
                timed = time_backends(backends, pairs, args.samples, args.block, args.warmup, args.rewarm,
                                      period * 1e-3)
                for name, t in timed.items():
                    ms = t * 1e3
                    row = (f"| {d.name} | {cadence} | {name} | {np.percentile(ms, 50):.3f} ms | "
                           f"{np.percentile(ms, 99):.3f} ms | {ms.max():.3f} ms | {ms.mean():.3f} ms | "
                           f"{diff[name]} |")
                    rows.append(row)
                    print(row, flush=True)
            report(args.out, header, rows, before, done=d == dirs[-1])  # after each policy: a slow run keeps its rows
    return 0


def report(out: str | None, header: list[str], rows: list[str], before: str, done: bool) -> None:
    footer = ["", f"Load average (1/5/15 min) {before} before, {load_average()} after"
              f"{'' if done else ' the policies above (the run stopped there)'}: anything above ~0.5 on these "
              "2 cores means other work shared them, and the p99 and max columns then measure that work."]
    if done:
        print("\n".join(footer))
    if out:
        tmp = Path(out).with_suffix(".tmp")
        tmp.write_text("\n".join(["# Policy.act latency: torch and onnxruntime (fp32, int8) backends", "",
                                  *header, *rows, *footer, ""]))
        tmp.replace(out)


if __name__ == "__main__":
    raise SystemExit(main())
