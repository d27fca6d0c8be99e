"""Run a benchmark suite: a grid of (env x method x seed), one process per cell, and the paper's tables.

    coghp bench --suite benchmarks/suites/reduced-pointmaze-medium.toml --jobs 1 --out benchmarks/results/NAME

A suite is a TOML file (see benchmarks/suites/). Each method is an agent with a preset and config
overrides; a method with `from = "LABEL"` trains nothing and re-evaluates LABEL's runs with
Gaussian noise of std `eval_subgoal_noise` added to every generated subgoal latent (hierarchical
agents: coghp, coghp-separate, coghp-oracle, hiql; `coghp eval --subgoal-noise`, the paper's "-noise" ablation).

Each cell runs `coghp train` (with periodic evaluation for the learning curves) and then
`coghp eval --json` in its own process, at most --jobs at a time (or as Ray tasks with --ray
ADDRESS; the workers must see the same file system and repository). A cell is finished when its
`result.json` holds the cell's exact spec; finished cells are skipped, and an interrupted cell
resumes from its checkpoint (`coghp train --resume`); a larger `steps` resumes the runs to the new
budget, a smaller one is refused by `coghp train`, and a run directory with a checkpoint is never
deleted. Ctrl-C or SIGTERM stops the running cells at their next update with a checkpoint and
starts no other (exit 130 or 143); a bench killed outright (kill -9) takes its cells' processes with it,
the training ones at their next update with a checkpoint (Linux). Each cell is locked while it runs, so a
second `coghp bench` on the same suite (another core freed up) skips the cells the first is running.
Cells train in fp32 unless the method's overrides set `precision` (not `coghp train`'s
machine-dependent auto), so results do not depend on the CPU that ran them. After the grid,
OUT/results.md (rows: datasets, columns: methods, mean +- std over seeds of the success rate in %), OUT/results.csv,
OUT/cells.csv and OUT/curves_<env>.png are (re)written from whatever cells are finished.

Modules: `suite` (the TOML file, its cells and when one is finished), `grid` (running cells locally
or on Ray) and `report` (tables and curves); this one is the `coghp bench` command.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import asdict
from pathlib import Path

from coghp_core.bench.grid import cell_commands, cell_cpus, run_cell, run_grid
from coghp_core.bench.report import PAPER_RESULTS, format_tables, write_reports
from coghp_core.bench.suite import Cell, Method, Suite, cells, finished, load_suite, slug
from coghp_core.checkpoint import write_json

# The package's API: coghp_core.bench.suite (what runs), .grid (running it), .report (tables and curves).
__all__ = ["Cell", "Method", "PAPER_RESULTS", "Suite", "add_arguments", "bench_command", "cell_commands", "cell_cpus",
           "cells", "finished", "format_tables", "load_suite", "run", "run_cell", "run_grid", "write_reports"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--suite", required=True, help="suite TOML file (see benchmarks/suites/)")
    p.add_argument("--out", help="results folder (default: benchmarks/results/SUITE_NAME)")
    p.add_argument("--jobs", type=int, default=1, help="cells run at the same time (local processes)")
    p.add_argument("--ray", dest="ray_address", metavar="ADDRESS",
                   help="run cells as Ray tasks on this cluster ('auto', 'ray://host:10001', or 'local')")
    p.add_argument("--device", default="cpu",
                   help="torch device the cells train on: cuda on a GPU machine, where the cells share it (e.g. "
                        "--jobs 6 on one GPU); evaluation runs on the CPU. Recorded in each result.json")
    p.add_argument("--report-only", action="store_true", help="only rewrite the tables and curves from finished cells")
    p.add_argument("--dry-run", action="store_true", help="print the cells and their commands, run nothing")


def bench_command(args: argparse.Namespace) -> str:
    """The `coghp bench` command line that reproduces this grid (recorded in OUT/suite.json and results.md)."""
    words = ["coghp", "bench", "--suite", args.suite]
    if args.out:
        words += ["--out", args.out]
    if args.jobs != 1:
        words += ["--jobs", str(args.jobs)]
    if args.ray_address:
        words += ["--ray", args.ray_address]
    if args.device != "cpu":
        words += ["--device", args.device]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    suite = load_suite(args.suite)
    out = Path(args.out or f"benchmarks/results/{slug(suite.name)}")
    out.mkdir(parents=True, exist_ok=True)
    command = bench_command(args)
    if args.dry_run:
        for c in cells(suite):
            state = "finished" if finished(c, out) else "to run"
            print(f"[{state}] {c.env} {c.method.label} seed {c.seed}")
            if not finished(c, out):
                for cmd in cell_commands(c, out, args.device):
                    print("   ", shlex.join(cmd))
        return 0
    errors: list[str] = []
    if args.report_only and (out / "suite.json").exists():  # keep the command that ran the grid
        command = json.loads((out / "suite.json").read_text()).get("command") or command
    if not args.report_only:
        write_json(out / "suite.json", {"suite": asdict(suite), "command": command})
        _, errors = run_grid(suite, out, args.jobs, args.ray_address, args.device)
    for path in write_reports(suite, out, command):
        print(f"wrote {path}")
    print((out / "results.md").read_text())
    if errors:
        print(f"{len(errors)} cell(s) failed:", *errors, sep="\n  ", file=sys.stderr)
        return 1
    return 0
