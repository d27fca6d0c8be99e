"""Running a suite's cells: one process per step (`coghp train`, then `coghp eval --json`), at most
--jobs at a time locally or as Ray tasks; finished cells are skipped, interrupted ones resume."""
from __future__ import annotations

import contextlib
import csv
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from coghp_core.bench.suite import Cell, Suite, cells, finished, slug, train_key
from coghp_core.checkpoint import write_json
from coghp_core.errors import ConfigError, RunError
from coghp_core.rundir import RunLock

CELL_LOCK_SUFFIX = ".cell.lock"


def coghp_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "coghp_core.cli", *args]


def cell_commands(cell: Cell, out: Path, device: str = "cpu") -> list[list[str]]:
    """The processes that produce this cell's result (training resumes when its checkpoint is there).

    Training runs on `device`, evaluation on the CPU. The device is no part of the cell's spec: a
    cell trained on a GPU is the same experiment, and one interrupted there resumes on `device`."""
    s, run = cell.suite, cell.run_dir(out)
    cmds = []
    if cell.trains:
        marker = run / "train_key.txt"
        resumable = ((run / "checkpoint.pt").exists() and marker.exists()
                     and marker.read_text().strip() == train_key(cell))
        if resumable:
            cmds.append(coghp_cmd("train", "--resume", str(run), "--steps", str(s.steps), "--threads", str(s.threads),
                                  "--device", device))
        else:
            m = cell.method
            cmd = coghp_cmd("train", "--env", cell.env, "--agent", m.agent, "--preset", m.preset,
                            "--steps", str(s.steps),
                            "--seed", str(cell.seed), "--dataset-dir", s.dataset_dir, "--out", str(run),
                            "--threads", str(s.threads), "--log-every", str(s.log_every),
                            "--ckpt-every", str(s.ckpt_every), "--device", device)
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
        cmds.append(coghp_cmd("eval", str(cell.run_dir(out)), "--subgoal-noise", str(cell.method.eval_subgoal_noise),
                              "--episodes", str(s.eval_episodes), "--seed", str(cell.seed),
                              "--json", str(cell.result_path(out).with_suffix(".eval.json")),
                              "--threads", str(s.threads)))
    return cmds


class CellBusy(RunError):
    """Another bench process is running this cell."""


def run_cell(cell: Cell, out: Path, device: str = "cpu") -> dict[str, Any]:
    """Run a cell's processes; returns its result (also written to its result file).

    The cell is locked for the whole time (a file beside its run directory, since a fresh cell clears
    that directory): a second `coghp bench` on the same suite skips it instead of wiping a live run.
    """
    run = cell.run_dir(out)
    run.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(RunLock(run, path=run.with_name(run.name + CELL_LOCK_SUFFIX), holder="coghp bench"))
        except RunError as exc:
            raise CellBusy(str(exc)) from None
        done = finished(cell, out)  # by another bench process since this one listed its cells
        return done if done is not None else _run_cell_locked(cell, out, run, device)


def _run_cell_locked(cell: Cell, out: Path, run: Path, device: str) -> dict[str, Any]:
    cmds = cell_commands(cell, out, device)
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
              "wall_time_s": round(time.perf_counter() - t0, 1), "device": device}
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

def run_grid(suite: Suite, out: Path, jobs: int = 1, ray_address: str | None = None, device: str = "cpu",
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
            if isinstance(res, CellBusy):
                echo(f"skipped {c.env} {c.method.label} seed {c.seed}: {res}")
            elif isinstance(res, Exception):
                errors.append(str(res))
                echo(f"FAILED {c.env} {c.method.label} seed {c.seed}: {res}")
            else:
                done.append(c)
                echo(f"done {c.env} {c.method.label} seed {c.seed}: {100 * res['overall']:.1f} % "
                     f"({res['wall_time_s']} s)")

        if ray_address:
            for c, res in zip(batch, _run_ray(batch, out, ray_address, device)):
                report(c, res)
        else:
            _run_local(batch, out, jobs, report, device)
    return done, errors


def _safe_run(cell: Cell, out: Path, device: str = "cpu"):
    try:
        return run_cell(cell, out, device)
    except Exception as exc:  # one failed cell must not stop the grid
        return exc


def _run_local(batch: list[Cell], out: Path, jobs: int, report, device: str) -> None:
    """Run cells in at most `jobs` processes at a time, reporting each as it finishes."""
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(_safe_run, c, out, device): c for c in batch}
        for fut in as_completed(futures):
            report(futures[fut], fut.result())


def cell_cpus(suite: Suite) -> int:
    """CPUs a Ray cell reserves: the suite's torch threads; `threads = 0` (training follows the load) reserves one,
    so that a cluster runs as many cells at once as it has CPUs, not every cell (num_cpus=0 would)."""
    return max(1, int(suite.threads))


def _run_ray(batch: list[Cell], out: Path, address: str, device: str = "cpu") -> list:
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray: pip install -r requirements-ray.txt") from None
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=cell_cpus(batch[0].suite))(_safe_run)
    return ray.get([remote.remote(c, out, device) for c in batch])
