"""A training run's directory: which files make a run, one writer at a time, and the logs it appends.

A run is RUN/config.json, checkpoint.pt, best.pt, metrics.csv, eval.csv and TensorBoard event files. Only
those count: a folder that holds other files (a bench cell's log) is still free for a new run.
`RunLock` is an advisory `flock` on RUN/.lock that records the holder's pid; the kernel drops it
when the holder dies (even by kill -9), so a stale lock never blocks a resume.
"""
from __future__ import annotations

import csv
import fcntl
import io
import os
from pathlib import Path

from coghp_core.checkpoint import atomic_write_text
from coghp_core.errors import RunError

RUN_FILES = ("config.json", "checkpoint.pt", "best.pt", "metrics.csv", "eval.csv")
EVENTS_GLOB = "events.out.tfevents.*"
LOCK_NAME = ".lock"


def run_files(run: Path) -> list[Path]:
    """The files of a training run present in `run` (none: the folder is free for a new run)."""
    if not run.is_dir():
        return []
    return [run / n for n in RUN_FILES if (run / n).exists()] + sorted(run.glob(EVENTS_GLOB))


def clear_run(run: Path) -> None:
    """Remove a run's files (for --overwrite), leaving anything else in the folder."""
    for path in run_files(run):
        path.unlink()


class RunLock:
    """Exclusive lock on a run directory for one `coghp train`; a second writer gets a one-line RunError.

    `path` names another lock file (a bench cell locks a file beside its run directory, which a fresh
    cell deletes) and `holder` the kind of process in the message.
    """

    def __init__(self, run: Path, path: Path | None = None, holder: str = "coghp train"):
        self.run, self.path, self.holder, self._file = run, path or run / LOCK_NAME, holder, None

    def __enter__(self) -> "RunLock":
        f = open(self.path, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            pid = f.read().strip() or "unknown"
            f.close()
            raise RunError(f"{self.run} is in use by another {self.holder} (pid {pid}); wait for it to end "
                           "or pass another --out") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        self._file = f
        return self

    def __exit__(self, *exc) -> None:
        self._file.truncate(0)  # a lock file left behind names no holder (the file itself stays: see flock(2))
        self._file.flush()
        fcntl.flock(self._file, fcntl.LOCK_UN)
        self._file.close()


class MetricsLog:
    """A CSV log with a fixed header (the first row's keys), appended and flushed row by row, so that
    `tail -f` and plots see every row at once. On resume, rows past the checkpoint's step are dropped
    (training recomputes them), and a half-written last line (a kill mid-write) is dropped too."""

    def __init__(self, path: Path, resume_step: int | None):
        self.path, self.fields, self._file = path, None, None
        self.last_step: float | None = None  # the step of the last row kept on resume
        if resume_step is not None and path.exists():
            self.fields, rows = read_log(path)
            kept = [r for r in rows if float(r[0]) <= resume_step]
            self.last_step = float(kept[-1][0]) if kept else None
            buf = io.StringIO()
            csv.writer(buf).writerows([self.fields, *kept])
            atomic_write_text(path, buf.getvalue())
            self._file = path.open("a", newline="")

    def append(self, row: dict[str, float]) -> None:
        if self._file is None:
            self.fields = self.fields or list(row)
            self._file = self.path.open("w", newline="")
            csv.writer(self._file).writerow(self.fields)
        csv.writer(self._file).writerow([row.get(k, "") for k in self.fields])
        self._file.flush()

    def flush(self) -> None:
        """Make the rows durable (fsync): called before each checkpoint, so no row is ever behind one."""
        if self._file is not None:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def read_log(path: Path) -> tuple[list[str], list[list[str]]]:
    """(header, complete rows) of a MetricsLog file; a damaged one is a one-line RunError."""
    def bad(problem: str) -> RunError:
        return RunError(f"{path} is damaged ({problem}): delete the damaged lines, or start over with --overwrite")

    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise bad("not text") from None
    lines = text.split("\n")
    if not text.endswith("\n"):
        lines = lines[:-1]  # a row cut short by a kill: training recomputes it
    rows = list(csv.reader([ln for ln in lines if ln]))
    if not rows or not rows[0] or rows[0][0] != "step":
        raise bad("its header does not start with 'step'")
    header, body = rows[0], rows[1:]
    for i, row in enumerate(body, start=2):
        try:
            float(row[0])
        except (ValueError, IndexError):
            raise bad(f"line {i} has no step") from None
        if len(row) != len(header):
            raise bad(f"line {i} has {len(row)} values for {len(header)} columns")
    return header, body
