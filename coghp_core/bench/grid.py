"""Running a suite's cells: one process per step (`coghp train`, then `coghp eval --json`), at most
--jobs at a time locally or as Ray tasks; finished cells are skipped, interrupted ones resume.

SIGINT or SIGTERM during a local grid (Ctrl-C, or a kill of the bench alone) reaches each running
child once (they run in their own sessions, so a terminal's Ctrl-C is not delivered twice, which
would make `coghp train` give up without its checkpoint); the children stop at their next update
with a checkpoint, no further cell or process starts, and the grid raises `Interrupted`. A bench that
dies without its handler (kill -9) takes the children with it: each gets SIGTERM (`parent_death`).
A run directory holding a checkpoint is never deleted: a cell whose training spec changed (other
than its `steps`, which resume extends) refuses with a one-line error instead."""
from __future__ import annotations

import contextlib
import csv
import json
import os
import shlex
import subprocess
import signal
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from coghp_core.bench.suite import Cell, Suite, cells, finished, slug, train_key
from coghp_core.checkpoint import atomic_write_text, write_json
from coghp_core.errors import ConfigError, Interrupted, RunError
from coghp_core.parent_death import child_env
from coghp_core.rundir import RunLock

CELL_LOCK_SUFFIX = ".cell.lock"
TRAIN_KEY_NAME = "train_key.txt"
WALL_SUFFIX = ".wall_s"  # beside a cell's result file: seconds its processes ran in the segments before this one


def coghp_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "coghp_core.cli", *args]


def cell_commands(cell: Cell, out: Path, device: str = "cpu") -> list[list[str]]:
    """The processes that produce this cell's result (training resumes when its checkpoint is there).

    Training runs on `device`, evaluation on the CPU. The device is no part of the cell's spec: a
    cell trained on a GPU is the same experiment, and one interrupted there resumes on `device`."""
    s, run = cell.suite, cell.run_dir(out)
    cmds = []
    if cell.trains:
        if resumable(cell, run):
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


def resumable(cell: Cell, run: Path) -> bool:
    """Whether `run` holds a checkpoint of this cell's training spec, with any budget (train_key.txt holds
    the key; one written with the budget in it is matched against the run's recorded steps)."""
    marker = run / TRAIN_KEY_NAME
    if not (run / "checkpoint.pt").exists() or not marker.exists():
        return False
    key = marker.read_text().strip()
    if key == train_key(cell):
        return True
    try:
        own_steps = int(json.loads((run / "config.json").read_text())["spec"]["steps"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return key == train_key(cell, steps=own_steps)


class CellBusy(RunError):
    """Another bench process is running this cell."""


class CellStopped(RunError):
    """A signal stopped the grid while this cell ran (its run resumes next time)."""


class CellNotStarted(CellStopped):
    """A signal stopped the grid before this queued cell started (nothing of it was made)."""


class GridStop:
    """SIGINT/SIGTERM while a local grid runs: forwarded once to every running child, and no new one starts."""

    def __init__(self):
        self.signum = 0
        self._children: set[subprocess.Popen] = set()
        self._lock = threading.Lock()

    def __enter__(self) -> "GridStop":
        self.signum = 0
        self._old = {}
        if threading.current_thread() is threading.main_thread():  # signal handlers live in the main thread
            self._old = {sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)

    def _handle(self, signum, frame) -> None:
        self.signum = self.signum or signum
        with self._lock:
            for proc in self._children:
                if proc.poll() is None:
                    proc.send_signal(signum)

    def run(self, cmd: list[str], **kwargs) -> int:
        """`subprocess.run(cmd).returncode` in the child's own session, unless a signal came first."""
        # The child asks for SIGTERM at this process's death (a kill -9 the handler never sees). Linux sends
        # it when the forking thread ends: this thread waits for the child, so only the process's death does.
        kwargs["env"] = child_env(kwargs.get("env", os.environ))
        with self._lock:  # no child starts after the handler has signalled the running ones
            if self.signum:
                raise CellStopped("stopped by a signal before its next process")
            proc = subprocess.Popen(cmd, start_new_session=True, **kwargs)
            self._children.add(proc)
        try:
            return proc.wait()
        finally:
            with self._lock:
                self._children.discard(proc)


STOP = GridStop()  # the local grid's; run_grid activates it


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
        if (run / "checkpoint.pt").exists():
            raise RunError(f"{run} holds a checkpoint of another training spec than this suite's "
                           f"{cell.method.label} (only `steps` may change): restore the suite, or move the run away")
        _clear_run(run)
        run.mkdir(parents=True)
    run.mkdir(parents=True, exist_ok=True)
    if cell.trains:
        atomic_write_text(run / TRAIN_KEY_NAME, train_key(cell) + "\n")  # a key written with the budget: now without
    log_path = run / ("log.txt" if cell.trains else f"log-{slug(cell.method.label)}.txt")
    # A cell stopped at a session's end and resumed later reports the time of all its segments, not the last one's.
    wall_path = cell.result_path(out).with_suffix(WALL_SUFFIX)
    t0 = time.perf_counter() - _seconds_before(wall_path)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        with log_path.open("a") as log:
            for cmd in cmds:
                log.write(f"$ {shlex.join(cmd)}\n")
                log.flush()
                returncode = STOP.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
                if STOP.signum:
                    raise CellStopped(f"stopped by a signal (`{shlex.join(cmd[3:5])}` exited {returncode})")
                if returncode != 0:
                    raise RuntimeError(f"{cell.env} {cell.method.label} seed {cell.seed}: "
                                       f"`{shlex.join(cmd[1:4])} ...` exited {returncode}; see {log_path}")
    finally:  # a kill -9 of the bench loses this segment's time (only)
        atomic_write_text(wall_path, f"{time.perf_counter() - t0:.1f}\n")
    eval_json = run / "eval.json" if cell.trains else cell.result_path(out).with_suffix(".eval.json")
    ev = json.loads(eval_json.read_text())
    result = {"cell_key": cell.key(), "spec": cell.spec(), "overall": ev["overall"],
              "tasks": {str(k): v["success"] for k, v in ev["tasks"].items()}, "step": ev.get("step"),
              "wall_time_s": round(time.perf_counter() - t0, 1), "device": device}
    if cell.trains and (run / "metrics.csv").exists():
        result["train_time_s"] = _last_train_time(run / "metrics.csv")
    write_json(cell.result_path(out), result)
    return result


def _seconds_before(wall_path: Path) -> float:
    """The earlier segments' seconds; 0 for a fresh cell, or when the file is unreadable (it only feeds a table)."""
    try:
        return max(float(wall_path.read_text()), 0.0)
    except (OSError, ValueError):
        return 0.0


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
    """Run every unfinished cell. Training cells first, then the re-evaluation cells that need them.
    Raises Interrupted after SIGINT/SIGTERM, once the running cells' processes have stopped."""
    todo = [c for c in cells(suite) if finished(c, out) is None]
    skipped = len(cells(suite)) - len(todo)
    echo(f"{suite.name}: {len(cells(suite))} cells, {skipped} finished, {len(todo)} to run")
    errors: list[str] = []
    done: list[Cell] = []
    stopped: list[Cell] = []  # cells a signal stopped while they ran
    with STOP:
        for phase in (True, False):
            if STOP.signum:
                break
            _run_phase(suite, out, [c for c in todo if c.trains == phase], jobs, ray_address, device, echo, errors,
                       done, stopped)
    if STOP.signum:
        others = len(todo) - len(done) - len(stopped)  # unfinished cells that were not running
        rest = f" and runs the other {others} unfinished {_cells(others)}" if others else ""
        echo(f"stopped by signal {STOP.signum}: {len(stopped)} running {_cells(len(stopped))} checkpointed; the same "
             f"command resumes {'it' if len(stopped) == 1 else 'them'}{rest}")
        raise Interrupted(STOP.signum)
    return done, errors


def _cells(n: int) -> str:
    return "cell" if n == 1 else "cells"


def _run_phase(suite: Suite, out: Path, batch: list[Cell], jobs: int, ray_address: str | None, device: str, echo,
               errors: list[str], done: list[Cell], stopped: list[Cell]) -> None:
    """Run one phase's cells (all training cells, or all re-evaluations), appending to `errors`, `done` and
    `stopped`; a queued cell a signal kept from starting is in none of them."""
    if batch and not batch[0].trains:  # a re-evaluation needs its source cell finished
        ready = [c for c in batch if finished(Cell(c.env, c.run_method, c.seed, suite), out) is not None]
        for c in [c for c in batch if c not in ready]:
            errors.append(f"{c.env} {c.method.label} seed {c.seed}: its source {c.method.source!r} did not finish")
        batch = ready
    if not batch:
        return

    def report(c: Cell, res) -> None:
        if isinstance(res, CellNotStarted):
            return  # the closing line counts it
        if isinstance(res, CellStopped):
            stopped.append(c)
            echo(f"stopped {c.env} {c.method.label} seed {c.seed}")
        elif isinstance(res, CellBusy):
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


def _safe_run(cell: Cell, out: Path, device: str = "cpu"):
    if STOP.signum:  # a queued cell after a signal: not even its folder is made
        return CellNotStarted("stopped by a signal before it started")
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
