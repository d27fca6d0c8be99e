"""Run a benchmark suite: a grid of (env x method x seed), one process per cell, and the paper's tables.

    coghp bench --suite benchmarks/suites/reduced-pointmaze-medium.toml --jobs 1 --out benchmarks/results/NAME

A suite is a TOML file (see benchmarks/suites/). Each method is an agent with a preset and config
overrides; a method with `from = "LABEL"` trains nothing and re-evaluates LABEL's runs with
Gaussian noise of std `eval_subgoal_noise` added to every generated subgoal latent (CoGHP and
HIQL; the paper's "-noise" ablation).

Each cell runs `coghp train` (with periodic evaluation for the learning curves) and then
`coghp eval --json` in its own process, at most --jobs at a time (or as Ray tasks with --ray
ADDRESS; the workers must see the same file system and repository). A cell is finished when its
`result.json` holds the cell's exact spec; finished cells are skipped, and an interrupted cell
resumes from its checkpoint (`coghp train --resume`). Cells train in fp32 unless the method's
overrides set `precision` (not `coghp train`'s machine-dependent auto), so results do not depend
on the CPU that ran them. After the grid, OUT/results.md (rows:
datasets, columns: methods, mean +- std over seeds of the success rate in %), OUT/results.csv,
OUT/cells.csv and OUT/curves_<env>.png are (re)written from whatever cells are finished.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import re
import shlex
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coghp_core.checkpoint import atomic_write_text, write_json
from coghp_core.errors import ConfigError

RESULT_NAME = "result.json"
# Success rates (%) from the CoGHP paper's main table (8 seeds, 1 M steps, 50 episodes per task).
PAPER_RESULTS = {
    "pointmaze-medium-navigate-v0": dict(gcbc=9, gcivl=63, gciql=53, qrl=82, crl=29, hiql=79, coghp=99),
    "pointmaze-large-navigate-v0": dict(gcbc=29, gcivl=45, gciql=34, qrl=86, crl=39, hiql=58, coghp=91),
    "pointmaze-giant-navigate-v0": dict(gcbc=1, gcivl=0, gciql=0, qrl=68, crl=27, hiql=46, coghp=79),
    "cube-single-noisy-v0": dict(gcbc=8, gcivl=71, gciql=99, qrl=25, crl=38, hiql=41, coghp=97),
    "cube-double-noisy-v0": dict(gcbc=1, gcivl=14, gciql=23, qrl=3, crl=2, hiql=2, coghp=54),
    "scene-play-v0": dict(gcbc=5, gcivl=42, gciql=51, qrl=5, crl=19, hiql=38, coghp=78),
}
_SUITE_KEYS = {"name", "note", "dataset_dir", "envs", "seeds", "steps", "eval_episodes", "curve_every",
               "curve_episodes", "threads", "overrides", "methods", "log_every", "ckpt_every"}
_METHOD_KEYS = {"label", "agent", "preset", "overrides", "from", "eval_subgoal_noise"}


# ---- suite and cells ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Method:
    label: str
    agent: str = "coghp"
    preset: str = "paper"
    overrides: dict[str, Any] = field(default_factory=dict)
    source: str | None = None  # label of the method whose runs this one re-evaluates
    eval_subgoal_noise: float = 0.0


@dataclass
class Suite:
    name: str
    envs: list[str]
    seeds: list[int]
    steps: int
    methods: list[Method]
    note: str = ""
    dataset_dir: str = "data"
    eval_episodes: int = 50
    curve_every: int = 0
    curve_episodes: int = 10
    threads: int = 1
    log_every: int = 100
    ckpt_every: int = 5000
    path: str = ""


def load_suite(path: str | Path) -> Suite:
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"no suite file at {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    unknown = sorted(set(raw) - _SUITE_KEYS)
    if unknown:
        raise ConfigError(f"{p}: unknown suite keys {', '.join(unknown)}")
    for key in ("name", "envs", "seeds", "steps", "methods"):
        if key not in raw:
            raise ConfigError(f"{p}: missing required key {key!r}")
    common = raw.get("overrides", {})
    methods = []
    for m in raw["methods"]:
        bad = sorted(set(m) - _METHOD_KEYS)
        if bad or "label" not in m:
            raise ConfigError(f"{p}: method {m.get('label', '?')!r} has unknown keys {bad} or no label")
        methods.append(Method(label=m["label"], agent=m.get("agent", "coghp"), preset=m.get("preset", "paper"),
                              overrides={**common, **m.get("overrides", {})}, source=m.get("from"),
                              eval_subgoal_noise=float(m.get("eval_subgoal_noise", 0.0))))
    labels = [m.label for m in methods]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{p}: method labels must be unique, got {labels}")
    by_label = {m.label: m for m in methods}
    for m in methods:
        if m.source is not None:
            src = by_label.get(m.source)
            if src is None or src.source is not None:
                raise ConfigError(f"{p}: method {m.label!r} re-evaluates {m.source!r}, which is not a training method")
            if m.eval_subgoal_noise and src.agent not in ("coghp", "hiql"):
                raise ConfigError(f"{p}: subgoal noise needs a hierarchical agent (coghp, hiql), {m.source!r} is {src.agent}")
    suite = Suite(name=raw["name"], envs=list(raw["envs"]), seeds=[int(s) for s in raw["seeds"]],
                  steps=int(raw["steps"]), methods=methods, path=str(p),
                  **{k: raw[k] for k in ("note", "dataset_dir", "eval_episodes", "curve_every", "curve_episodes",
                                          "threads", "log_every", "ckpt_every") if k in raw})
    return suite


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_")


@dataclass(frozen=True)
class Cell:
    env: str
    method: Method
    seed: int
    suite: Suite

    @property
    def trains(self) -> bool:
        return self.method.source is None

    @property
    def run_method(self) -> Method:
        """The method whose training run this cell uses."""
        if self.trains:
            return self.method
        return next(m for m in self.suite.methods if m.label == self.method.source)

    def run_dir(self, out: Path) -> Path:
        return out / "runs" / self.env / slug(self.run_method.label) / f"seed{self.seed}"

    def result_path(self, out: Path) -> Path:
        name = RESULT_NAME if self.trains else f"result-{slug(self.method.label)}.json"
        return self.run_dir(out) / name

    def train_spec(self) -> dict[str, Any]:
        s, m = self.suite, self.run_method
        return {"env": self.env, "agent": m.agent, "preset": m.preset, "overrides": m.overrides, "seed": self.seed,
                "steps": s.steps, "dataset_dir": s.dataset_dir, "curve_every": s.curve_every,
                "curve_episodes": s.curve_episodes}

    def spec(self) -> dict[str, Any]:
        """Everything that decides this cell's result; a finished cell must match it exactly."""
        return {**self.train_spec(), "label": self.method.label, "eval_episodes": self.suite.eval_episodes,
                "eval_subgoal_noise": self.method.eval_subgoal_noise}

    def key(self) -> str:
        return hashlib.sha256(json.dumps(self.spec(), sort_keys=True).encode()).hexdigest()[:16]


def cells(suite: Suite) -> list[Cell]:
    """Seed-major order, so a grid cut short still has every method on the first seeds."""
    return [Cell(env, m, seed, suite) for env in suite.envs for seed in suite.seeds for m in suite.methods]


def finished(cell: Cell, out: Path) -> dict[str, Any] | None:
    p = cell.result_path(out)
    if not p.exists():
        return None
    try:
        res = json.loads(p.read_text())
    except json.JSONDecodeError:
        return None
    return res if res.get("cell_key") == cell.key() else None


# ---- running one cell -----------------------------------------------------------------------------

def coghp_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "coghp_core.cli", *args]


def cell_commands(cell: Cell, out: Path) -> list[list[str]]:
    """The processes that produce this cell's result (training resumes when its checkpoint is there)."""
    s, run = cell.suite, cell.run_dir(out)
    cmds = []
    if cell.trains:
        marker = run / "train_key.txt"
        resumable = (run / "checkpoint.pt").exists() and marker.exists() and marker.read_text().strip() == train_key(cell)
        if resumable:
            cmds.append(coghp_cmd("train", "--resume", str(run), "--steps", str(s.steps), "--threads", str(s.threads)))
        else:
            m = cell.method
            cmd = coghp_cmd("train", "--env", cell.env, "--agent", m.agent, "--preset", m.preset, "--steps", str(s.steps),
                            "--seed", str(cell.seed), "--dataset-dir", s.dataset_dir, "--out", str(run),
                            "--threads", str(s.threads), "--log-every", str(s.log_every),
                            "--ckpt-every", str(s.ckpt_every))
            if s.curve_every:
                cmd += ["--eval-every", str(s.curve_every), "--eval-episodes", str(s.curve_episodes)]
            for k, v in m.overrides.items():
                cmd += ["--set", f"{k}={json.dumps(v)}"]
            if "precision" not in m.overrides:  # fp32 unless the suite says: results must not depend on the CPU
                cmd += ["--precision", "fp32"]
            cmds.append(cmd)
        eval_json = run / "eval.json"
        cmds.append(coghp_cmd("eval", str(run), "--episodes", str(s.eval_episodes), "--seed", str(cell.seed),
                              "--json", str(eval_json), "--threads", str(s.threads)))
    else:
        cmds.append([sys.executable, "-m", "coghp_core.bench", "noisy-eval", str(cell.run_dir(out)),
                     "--subgoal-noise", str(cell.method.eval_subgoal_noise), "--episodes", str(s.eval_episodes),
                     "--seed", str(cell.seed), "--json", str(cell.result_path(out).with_suffix(".eval.json")),
                     "--threads", str(s.threads)])
    return cmds


def train_key(cell: Cell) -> str:
    return hashlib.sha256(json.dumps(cell.train_spec(), sort_keys=True).encode()).hexdigest()[:16]


def run_cell(cell: Cell, out: Path) -> dict[str, Any]:
    """Run a cell's processes; returns its result (also written to its result file)."""
    run = cell.run_dir(out)
    cmds = cell_commands(cell, out)
    if cell.trains and "--resume" not in cmds[0]:  # a fresh run: nothing stale may remain
        _clear_run(run)
        run.mkdir(parents=True)
        (run / "train_key.txt").write_text(train_key(cell) + "\n")
    run.mkdir(parents=True, exist_ok=True)
    log_path = run / ("log.txt" if cell.trains else f"log-{slug(cell.method.label)}.txt")
    t0 = time.perf_counter()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with log_path.open("a") as log:
        for cmd in cmds:
            log.write(f"$ {shlex.join(cmd)}\n")
            log.flush()
            proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
            if proc.returncode != 0:
                raise RuntimeError(f"{cell.env} {cell.method.label} seed {cell.seed}: `{shlex.join(cmd[1:4])} ...` "
                                   f"exited {proc.returncode}; see {log_path}")
    eval_json = run / "eval.json" if cell.trains else cell.result_path(out).with_suffix(".eval.json")
    ev = json.loads(eval_json.read_text())
    result = {"cell_key": cell.key(), "spec": cell.spec(), "overall": ev["overall"],
              "tasks": {str(k): v["success"] for k, v in ev["tasks"].items()}, "step": ev.get("step"),
              "wall_time_s": round(time.perf_counter() - t0, 1)}
    if cell.trains and (run / "metrics.csv").exists():
        result["train_time_s"] = _last_train_time(run / "metrics.csv")
    write_json(cell.result_path(out), result)
    return result


def _clear_run(run: Path) -> None:
    """Remove a stale or partial training run that cannot be resumed."""
    import shutil

    if run.exists():
        shutil.rmtree(run)


def _last_train_time(path: Path) -> float | None:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["train_time"]) if rows and rows[-1].get("train_time") else None


# ---- the grid -------------------------------------------------------------------------------------

def run_grid(suite: Suite, out: Path, jobs: int = 1, ray_address: str | None = None,
             echo=lambda msg: print(msg, flush=True)) -> tuple[list[Cell], list[str]]:
    """Run every unfinished cell. Training cells first, then the re-evaluation cells that need them."""
    todo = [c for c in cells(suite) if finished(c, out) is None]
    skipped = len(cells(suite)) - len(todo)
    echo(f"{suite.name}: {len(cells(suite))} cells, {skipped} finished, {len(todo)} to run")
    errors: list[str] = []
    done: list[Cell] = []
    for phase in (True, False):
        batch = [c for c in todo if c.trains == phase]
        if not phase:  # a re-evaluation needs its source cell finished
            ready = [c for c in batch if finished(Cell(c.env, c.run_method, c.seed, suite), out) is not None]
            for c in [c for c in batch if c not in ready]:
                errors.append(f"{c.env} {c.method.label} seed {c.seed}: its source {c.method.source!r} did not finish")
            batch = ready
        if not batch:
            continue
        def report(c: Cell, res) -> None:
            if isinstance(res, Exception):
                errors.append(str(res))
                echo(f"FAILED {c.env} {c.method.label} seed {c.seed}: {res}")
            else:
                done.append(c)
                echo(f"done {c.env} {c.method.label} seed {c.seed}: {100 * res['overall']:.1f} % ({res['wall_time_s']} s)")

        if ray_address:
            for c, res in zip(batch, _run_ray(batch, out, ray_address)):
                report(c, res)
        else:
            _run_local(batch, out, jobs, report)
    return done, errors


def _safe_run(cell: Cell, out: Path):
    try:
        return run_cell(cell, out)
    except Exception as exc:  # one failed cell must not stop the grid
        return exc


def _run_local(batch: list[Cell], out: Path, jobs: int, report) -> None:
    """Run cells in at most `jobs` processes at a time, reporting each as it finishes."""
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(_safe_run, c, out): c for c in batch}
        for fut in as_completed(futures):
            report(futures[fut], fut.result())


def _run_ray(batch: list[Cell], out: Path, address: str) -> list:
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray: pip install -r requirements-ray.txt") from None
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=batch[0].suite.threads)(_safe_run)
    return ray.get([remote.remote(c, out) for c in batch])


# ---- tables and curves ----------------------------------------------------------------------------

def collect(suite: Suite, out: Path) -> dict[tuple[str, str], list[tuple[int, dict[str, Any]]]]:
    """(env, label) -> [(seed, result)] for finished cells."""
    table: dict[tuple[str, str], list] = {}
    for c in cells(suite):
        res = finished(c, out)
        if res is not None:
            table.setdefault((c.env, c.method.label), []).append((c.seed, res))
    return table


def mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single seed)."""
    arr = np.asarray(values, dtype=float)
    return float(arr.mean()), float(arr.std(ddof=1)) if len(arr) > 1 else 0.0


def format_tables(suite: Suite, out: Path, command: str | None = None) -> tuple[str, str, str]:
    """(markdown, results CSV, per-cell CSV)."""
    table = collect(suite, out)
    labels = [m.label for m in suite.methods]
    lines = [f"# {suite.name}", ""]
    if suite.note:
        lines += [suite.note.strip(), ""]
    lines += [f"Success rate (%), mean ± std over seeds (sample std; n = seeds finished). {suite.steps} training steps, "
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
            lines.append("| " + env + " | " + " | ".join(str(PAPER_RESULTS[env].get(a, "–")) for a in agent_of.values()) + " |")
    cell_buf = io.StringIO()
    cell_csv = csv.writer(cell_buf)
    cell_csv.writerow(["env", "method", "seed", "step", "overall", "task1", "task2", "task3", "task4", "task5",
                       "train_time_s", "wall_time_s"])
    for (env, label), got in table.items():
        for seed, r in sorted(got):
            tasks = [r["tasks"].get(str(t), "") for t in range(1, 6)]
            cell_csv.writerow([env, label, seed, r.get("step"), r["overall"], *tasks, r.get("train_time_s", ""),
                               r.get("wall_time_s", "")])
    return "\n".join(lines) + "\n", res_buf.getvalue(), cell_buf.getvalue()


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
            mu, sd = ys.mean(0), ys.std(0)
            (line,) = ax.plot(common, mu, "-o", ms=3, label=f"{m.label} (n={len(curves)})")
            ax.fill_between(common, np.clip(mu - sd, 0, 100), np.clip(mu + sd, 0, 100), color=line.get_color(), alpha=0.2)
            drawn = True
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xlabel("training step")
        ax.set_ylabel("success (%)")
        ax.set_ylim(-3, 103)
        ax.set_title(f"{env} ({suite.curve_episodes} episodes/task per point)", fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out / f"curves_{slug(env)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def write_reports(suite: Suite, out: Path, command: str | None = None) -> list[Path]:
    md, res, per_cell = format_tables(suite, out, command)
    atomic_write_text(out / "results.md", md)
    atomic_write_text(out / "results.csv", res)
    atomic_write_text(out / "cells.csv", per_cell)
    return [out / "results.md", out / "results.csv", out / "cells.csv", *plot_curves(suite, out)]


# ---- subgoal noise at evaluation ------------------------------------------------------------------

def noisy_subgoal_act_fn(agent, sigma: float, seed: int = 0):
    """numpy act function adding N(0, sigma^2) to every generated subgoal latent before it is used.

    CoGHP: each noisy z_i is what later generation steps and the action step see. HIQL: the
    low-level actor sees the noisy latent.
    """
    import torch

    gen = torch.Generator(device=agent.device).manual_seed(seed)
    dev = agent.device

    def noise(z):
        return z + sigma * torch.randn(z.shape, generator=gen, dtype=z.dtype, device=z.device)

    @torch.inference_mode()
    def coghp_act(obs, goals):
        pol, h = agent.policy, agent.cfg.num_subgoals
        # fp32 whatever the training precision, like CoGHPAgent.act.
        e_o, e_g = pol.embed(obs, goals, agent.value)
        filled = e_o.new_zeros(obs.shape[0], 0, e_o.shape[-1])
        for j in range(h):
            z = noise(pol.subgoal_head(pol.backbone(pol.tokens(e_o, e_g, filled))[:, 2 + j]))
            filled = torch.cat([filled, z.unsqueeze(1)], dim=1)
        action = pol.action_head(pol.backbone(pol.tokens(e_o, e_g, filled))[:, 2 + h])
        return {"actions": action.clamp(-1, 1)}

    def act(obs: np.ndarray, goals: np.ndarray) -> dict[str, np.ndarray]:
        o = torch.as_tensor(obs, dtype=torch.float32, device=dev)
        g = torch.as_tensor(goals, dtype=torch.float32, device=dev)
        if agent.name == "hiql":
            res = agent.act(o, g, 0.0, gen, subgoal_noise=sigma)
        elif agent.name == "coghp":
            res = coghp_act(o, g)
        else:
            raise ConfigError(f"subgoal noise needs a hierarchical agent (coghp, hiql), got {agent.name}")
        return {k: v.cpu().numpy() for k, v in res.items()}

    return act


def noisy_eval_main(argv: list[str]) -> int:
    """`python -m coghp_core.bench noisy-eval RUN --subgoal-noise S ...`: evaluate with noisy subgoals."""
    import torch

    from coghp_core.checkpoint import build_agent, load_checkpoint
    from coghp_core.evaluate import evaluate, format_table

    p = argparse.ArgumentParser(prog="python -m coghp_core.bench noisy-eval")
    p.add_argument("run_path")
    p.add_argument("--subgoal-noise", type=float, required=True)
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", dest="json_out", required=True)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    payload = load_checkpoint(args.run_path)
    agent = build_agent(payload, with_optimizers=False)
    result = evaluate(noisy_subgoal_act_fn(agent, args.subgoal_noise, args.seed), payload["env_name"],
                      episodes=args.episodes, seed=args.seed, show_progress=False)
    result.update(step=int(payload["step"]), subgoal_noise=args.subgoal_noise)
    print(format_table(result))
    write_json(Path(args.json_out), result)
    return 0


# ---- CLI ------------------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--suite", required=True, help="suite TOML file (see benchmarks/suites/)")
    p.add_argument("--out", help="results folder (default: benchmarks/results/SUITE_NAME)")
    p.add_argument("--jobs", type=int, default=1, help="cells run at the same time (local processes)")
    p.add_argument("--ray", dest="ray_address", metavar="ADDRESS",
                   help="run cells as Ray tasks on this cluster ('auto', 'ray://host:10001', or 'local')")
    p.add_argument("--report-only", action="store_true", help="only rewrite the tables and curves from finished cells")
    p.add_argument("--dry-run", action="store_true", help="print the cells and their commands, run nothing")


def run(args: argparse.Namespace) -> int:
    suite = load_suite(args.suite)
    out = Path(args.out or f"benchmarks/results/{slug(suite.name)}")
    out.mkdir(parents=True, exist_ok=True)
    command = "coghp bench " + shlex.join(sys.argv[2:]) if len(sys.argv) > 2 and sys.argv[1] == "bench" else None
    if args.dry_run:
        for c in cells(suite):
            state = "finished" if finished(c, out) else "to run"
            print(f"[{state}] {c.env} {c.method.label} seed {c.seed}")
            if not finished(c, out):
                for cmd in cell_commands(c, out):
                    print("   ", shlex.join(cmd))
        return 0
    errors: list[str] = []
    if args.report_only and (out / "suite.json").exists():  # keep the command that ran the grid
        command = json.loads((out / "suite.json").read_text()).get("command") or command
    if not args.report_only:
        write_json(out / "suite.json", {"suite": asdict(suite), "command": command})
        _, errors = run_grid(suite, out, args.jobs, args.ray_address)
    for path in write_reports(suite, out, command):
        print(f"wrote {path}")
    print((out / "results.md").read_text())
    if errors:
        print(f"{len(errors)} cell(s) failed:", *errors, sep="\n  ", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "noisy-eval":
        sys.exit(noisy_eval_main(sys.argv[2:]))
    sys.exit("usage: python -m coghp_core.bench noisy-eval RUN --subgoal-noise S --json OUT (or: coghp bench --suite FILE)")
