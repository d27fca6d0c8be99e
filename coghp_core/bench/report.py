"""A suite's report from its finished cells: OUT/results.md (rows: datasets, columns: methods,
mean +- std over seeds of the success rate in %), OUT/results.csv, OUT/cells.csv and the learning
curves OUT/curves_<env>.png, next to the paper's numbers."""
from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from coghp_core.bench.suite import Cell, Suite, cells, finished, slug
from coghp_core.checkpoint import atomic_write_text

# Success rates (%) from the CoGHP paper's main table (8 seeds, 1 M steps, 50 episodes per task).
PAPER_RESULTS = {
    "pointmaze-medium-navigate-v0": dict(gcbc=9, gcivl=63, gciql=53, qrl=82, crl=29, hiql=79, coghp=99),
    "pointmaze-large-navigate-v0": dict(gcbc=29, gcivl=45, gciql=34, qrl=86, crl=39, hiql=58, coghp=91),
    "pointmaze-giant-navigate-v0": dict(gcbc=1, gcivl=0, gciql=0, qrl=68, crl=27, hiql=46, coghp=79),
    "cube-single-noisy-v0": dict(gcbc=8, gcivl=71, gciql=99, qrl=25, crl=38, hiql=41, coghp=97),
    "cube-double-noisy-v0": dict(gcbc=1, gcivl=14, gciql=23, qrl=3, crl=2, hiql=2, coghp=54),
    "scene-play-v0": dict(gcbc=5, gcivl=42, gciql=51, qrl=5, crl=19, hiql=38, coghp=78),
}


def collect(suite: Suite, out: Path) -> dict[tuple[str, str], list[tuple[int, dict[str, Any]]]]:
    """(env, label) -> [(seed, result)] for finished cells."""
    table: dict[tuple[str, str], list] = {}
    for c in cells(suite):
        res = finished(c, out)
        if res is not None:
            table.setdefault((c.env, c.method.label), []).append((c.seed, res))
    return table


def mean_std(values) -> tuple[Any, Any]:
    """Mean and sample standard deviation over seeds (axis 0; std 0 for a single seed): the numbers of
    both the tables (one value per seed) and the curves' bands (one row per seed)."""
    arr = np.asarray(values, dtype=float)
    mean = arr.mean(axis=0)
    return mean, arr.std(axis=0, ddof=1) if len(arr) > 1 else np.zeros_like(mean)


def format_tables(suite: Suite, out: Path, command: str | None = None) -> tuple[str, str, str]:
    """(markdown, results CSV, per-cell CSV)."""
    table = collect(suite, out)
    labels = [m.label for m in suite.methods]
    lines = [f"# {suite.name}", ""]
    if suite.note:
        lines += [suite.note.strip(), ""]
    lines += [f"Success rate (%), mean ± std over seeds (sample std; n = seeds finished). "
              f"{suite.steps} training steps, "
              f"{suite.eval_episodes} evaluation episodes per task × 5 tasks, seeds {suite.seeds}.", ""]
    if command:
        lines += ["Command:", "", f"    {command}", ""]
    lines += ["| Dataset | " + " | ".join(labels) + " |", "| --- |" + " --- |" * len(labels)]
    res_buf = io.StringIO()
    res_csv = csv.writer(res_buf)
    res_csv.writerow(["env", "method", "agent", "preset", "n_seeds", "mean", "std", "per_seed"])
    for env in suite.envs:
        row = [env]
        for m in suite.methods:
            got = table.get((env, m.label), [])
            if not got:
                row.append("–")
                continue
            vals = [100 * r["overall"] for _, r in got]
            mu, sd = mean_std(vals)
            row.append(f"{mu:.0f} ± {sd:.0f}" + (f" (n={len(vals)})" if len(vals) != len(suite.seeds) else ""))
            src = next(x for x in suite.methods if x.label == (m.source or m.label))
            res_csv.writerow([env, m.label, src.agent, src.preset, len(vals), f"{mu:.2f}", f"{sd:.2f}",
                              " ".join(f"{v:.1f}" for v in vals)])
        lines.append("| " + " | ".join(row) + " |")
    paper_rows = [env for env in suite.envs if env in PAPER_RESULTS]
    agent_of = {m.label: m.agent for m in suite.methods if m.source is None and m.preset in ("paper", "authors")}
    if paper_rows and agent_of:
        lines += ["", "For reference, the paper's numbers (8 seeds, 1 M steps, 50 episodes per task):", "",
                  "| Dataset | " + " | ".join(agent_of) + " |", "| --- |" + " --- |" * len(agent_of)]
        for env in paper_rows:
            paper = [str(PAPER_RESULTS[env].get(a, "–")) for a in agent_of.values()]
            lines.append("| " + env + " | " + " | ".join(paper) + " |")
    cell_buf = io.StringIO()
    cell_csv = csv.writer(cell_buf)
    cell_csv.writerow(["env", "method", "seed", "step", "overall", "task1", "task2", "task3", "task4", "task5",
                       "train_time_s", "wall_time_s", "updates_per_s", "device"])
    cell_rows = []
    for (env, label), got in table.items():
        for seed, r in sorted(got):
            tasks = [r["tasks"].get(str(t), "") for t in range(1, 6)]
            rate = updates_per_s(r)
            cell_csv.writerow([env, label, seed, r.get("step"), r["overall"], *tasks, r.get("train_time_s", ""),
                               r.get("wall_time_s", ""), "" if rate is None else f"{rate:.2f}",
                               r.get("device", "cpu")])  # results from before the device was recorded: CPU
            cell_rows.append(f"| {env} | {label} | {seed} | {100 * r['overall']:.1f} | "
                              + " | ".join("–" if t == "" else f"{100 * t:.0f}" for t in tasks)
                              + f" | {r.get('wall_time_s', '–')} | {'–' if rate is None else f'{rate:.2f}'} |")
    if cell_rows:
        lines += ["", "Per cell (success in %; updates/s = steps over the training time in metrics.csv):", "",
                  "| Dataset | Method | Seed | Overall | Task 1 | Task 2 | Task 3 | Task 4 | Task 5 | Wall time (s) "
                  "| Updates/s |", "| --- |" + " --- |" * 10, *cell_rows]
    return "\n".join(lines) + "\n", res_buf.getvalue(), cell_buf.getvalue()


def updates_per_s(result: dict[str, Any]) -> float | None:
    """A training cell's mean rate; None for re-evaluation cells (no training time) or an untimed run."""
    step, seconds = result.get("step"), result.get("train_time_s")
    return step / seconds if step and seconds else None


def read_curve(run: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(steps, overall success) from a run's eval.csv (last row wins for repeated steps after a resume)."""
    path = run / "eval.csv"
    if not path.exists():
        return None
    with path.open() as f:
        rows = {int(r["step"]): float(r["overall"]) for r in csv.DictReader(f)}
    if not rows:
        return None
    steps = np.array(sorted(rows))
    return steps, np.array([rows[s] for s in steps])


def plot_curves(suite: Suite, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for env in suite.envs:
        fig, ax = plt.subplots(figsize=(6, 4))
        drawn = False
        for m in suite.methods:
            if m.source is not None:
                continue
            done = [Cell(env, m, s, suite) for s in suite.seeds if finished(Cell(env, m, s, suite), out) is not None]
            curves = [read_curve(c.run_dir(out)) for c in done]  # finished cells only
            curves = [c for c in curves if c is not None]
            if not curves:
                continue
            common = sorted(set.intersection(*[set(c[0].tolist()) for c in curves]))
            if not common:
                continue
            ys = np.array([[dict(zip(c[0].tolist(), c[1].tolist()))[s] for s in common] for c in curves]) * 100
            mu, sd = mean_std(ys)
            (line,) = ax.plot(common, mu, "-o", ms=3, label=f"{m.label} (n={len(curves)})")
            ax.fill_between(common, np.clip(mu - sd, 0, 100), np.clip(mu + sd, 0, 100), color=line.get_color(),
                            alpha=0.2)
            drawn = True
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xlabel("gradient step")
        ax.set_ylabel("success rate (%), mean ± std over seeds")
        ax.set_ylim(-3, 103)
        ax.set_title(f"{suite.name}: success during training on {env}\n"
                     f"({suite.curve_episodes} episodes per task x 5 tasks per point)", fontsize=9)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)  # off the curves
        ax.grid(alpha=0.3)
        path = out / f"curves_{slug(env)}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths


def write_reports(suite: Suite, out: Path, command: str | None = None) -> list[Path]:
    md, res, per_cell = format_tables(suite, out, command)
    atomic_write_text(out / "results.md", md)
    atomic_write_text(out / "results.csv", res)
    atomic_write_text(out / "cells.csv", per_cell)
    return [out / "results.md", out / "results.csv", out / "cells.csv", *plot_curves(suite, out)]
