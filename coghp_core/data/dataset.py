"""Load OGBench datasets from local files, after checking them, so that a missing or damaged file is a
one-line `DatasetError` that says how to regenerate it instead of a download attempt or a traceback."""
from __future__ import annotations

import shlex
import zipfile
import zlib
from pathlib import Path
from typing import Any, Callable

import gymnasium
import numpy as np
import ogbench

from coghp_core.data.procedures import PROCEDURES, SUPPORTED
from coghp_core.env_names import parse_env_name
from coghp_core.errors import ConfigError, DatasetError

REQUIRED_KEYS = ("observations", "actions", "terminals")
OPTIONAL_KEYS = ("qpos", "qvel", "button_states")
# What a damaged archive raises somewhere inside zipfile / zlib / numpy while being read.
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError)


def dataset_file_name(env_name: str) -> str:
    """The file stem OGBench reads for a dataset name (single-task and oracle-rep variants share files)."""
    return parse_env_name(env_name).dataset_stem


def dataset_path(env_name: str, dataset_dir: str | Path, val: bool = False) -> Path:
    """Path of the train (or, with `val`, validation) file that OGBench loads for `env_name`."""
    stem = dataset_file_name(env_name)
    return Path(dataset_dir).expanduser() / f"{stem}{'-val' if val else ''}.npz"


def datagen_command(env_name: str, dataset_dir: str | Path) -> str:
    """The shell command that (re)creates the files for `env_name` in `dataset_dir`."""
    stem = dataset_file_name(env_name)
    command = f"coghp datagen --env {shlex.quote(stem)} --out {shlex.quote(str(dataset_dir))}"
    if stem in PROCEDURES and PROCEDURES[stem].needs_expert:
        command += " --expert experts/ant"  # antmaze data is walked by the (shipped) ant expert
    return command


def _fix(env_name: str, dataset_dir: str | Path, verb: str = "regenerate") -> str:
    stem = dataset_file_name(env_name)
    if stem in SUPPORTED:
        return f"{verb} it with `{datagen_command(env_name, dataset_dir)}`"
    return (f"`coghp datagen` cannot make {stem} (it supports {', '.join(SUPPORTED)}); "
            f"put OGBench's {stem}.npz and {stem}-val.npz in {dataset_dir}")


def validate_file(path: Path, fix: str = "regenerate it") -> int:
    """Check one OGBench npz file thoroughly; returns its number of steps, raises DatasetError otherwise."""

    def bad(problem: str) -> DatasetError:
        return DatasetError(f"dataset file {path} {problem}; {fix}")

    try:
        archive = np.load(path, allow_pickle=False)
    except _READ_ERRORS as exc:
        raise bad(f"is not a readable npz archive ({type(exc).__name__}: {exc})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise bad("is a single .npy array, not an npz archive")
    with archive:
        missing = [key for key in REQUIRED_KEYS if key not in archive.files]
        if missing:
            raise bad(f"has no key {', '.join(repr(k) for k in missing)} (it has {', '.join(archive.files) or 'none'})")
        length = None
        for key in REQUIRED_KEYS + tuple(k for k in OPTIONAL_KEYS if k in archive.files):
            # Read one array at a time so a large file is never held twice in memory.
            try:
                array = archive[key]
            except _READ_ERRORS as exc:
                raise bad(f"is damaged: key {key!r} cannot be read ({type(exc).__name__}: {exc})") from None
            _check_array(key, array, bad)
            if length is None:
                length = len(array)
                if length == 0:
                    raise bad("has no steps (key 'observations' is empty)")
            elif len(array) != length:
                raise bad(f"has inconsistent lengths: key {key!r} has {len(array)} rows, 'observations' {length}")
    return int(length)


def _check_array(key: str, array: np.ndarray, bad: Callable[[str], DatasetError]) -> None:
    if array.dtype == object:
        raise bad(f"key {key!r} holds Python objects, not numbers")
    expected_ndim = {"observations": (2, 4), "terminals": (1,), "qpos": (2,), "qvel": (2,), "button_states": (2,)}
    # Continuous actions are (N, dim); discrete ones (powderworld) are (N,) integers.
    expected_ndim["actions"] = (1, 2) if np.issubdtype(array.dtype, np.integer) else (2,)
    if array.ndim not in expected_ndim[key]:
        wanted = " or ".join(str(n) for n in expected_ndim[key])
        raise bad(f"key {key!r} has {array.ndim} dimensions {array.shape}, expected {wanted}")
    if np.issubdtype(array.dtype, np.floating) and not np.isfinite(array).all():
        count = int(array.size - np.count_nonzero(np.isfinite(array)))
        raise bad(f"key {key!r} has {count} non-finite values (NaN or inf)")
    if key == "terminals":
        if not np.isin(array, (0, 1)).all():
            raise bad("key 'terminals' has values other than 0 and 1")
        if not array.any():
            raise bad("key 'terminals' marks no episode end")
        if not array[-1]:
            # OGBench pairs each state with the next one; an unterminated last episode misaligns them.
            raise bad("key 'terminals' does not mark the last step as an episode end (file cut short?)")


def check_files(env_name: str, dataset_dir: str | Path) -> tuple[Path, Path]:
    """Check that both files for `env_name` exist and are valid; returns (train, val) paths."""
    fix = _fix(env_name, dataset_dir)
    paths = dataset_path(env_name, dataset_dir), dataset_path(env_name, dataset_dir, val=True)
    for path in paths:
        if not path.is_file():
            raise DatasetError(f"dataset file {path} not found (no download here); "
                               f"{_fix(env_name, dataset_dir, verb='generate')}")
    for path in paths:
        validate_file(path, fix)
    return paths


def load(env_name: str, dataset_dir: str | Path, **kwargs: Any) -> tuple[gymnasium.Env, dict, dict]:
    """(env, train_dataset, val_dataset) through `ogbench.make_env_and_datasets`, after `check_files`.

    Datasets are OGBench's regular (non-compact) dicts with `next_observations` unless `kwargs`
    says `compact_dataset=True`; other `kwargs` go to ogbench (e.g. `add_info`) and the env.
    """
    paths = check_files(env_name, dataset_dir)
    options: dict[str, Any] = {"compact_dataset": False, **kwargs}
    try:
        env, train, val = ogbench.make_env_and_datasets(env_name, dataset_dir=str(Path(dataset_dir).expanduser()),
                                                        **options)
    except gymnasium.error.Error as exc:
        raise ConfigError(f"cannot make the environment for {env_name!r}: {exc}") from None
    for path, data in zip(paths, (train, val)):
        check_against_env(env, data, path, _fix(env_name, dataset_dir))
    return env, train, val


# No OGBench state comes near this (maze coordinates are tens, velocities tens, pixels 0..255): a
# value beyond it is a damaged file, and it would drive every loss to inf.
FAR = 1e6


def check_against_env(env: gymnasium.Env, data: dict[str, np.ndarray], path: Path, fix: str) -> None:
    """The dataset's observations and actions fit the env: same sizes, values inside its ranges."""
    def bad(problem: str) -> DatasetError:
        return DatasetError(f"dataset file {path} {problem}; {fix}")

    for key, space in (("observations", env.observation_space), ("actions", env.action_space)):
        if not isinstance(space, gymnasium.spaces.Box) or key not in data:
            continue
        array = data[key]
        if array.shape[1:] != space.shape:
            raise bad(f"has {key} of shape {array.shape[1:]}, but {env.spec.id if env.spec else 'the env'} "
                      f"has {space.shape}: it was made for another environment")
        low = np.where(np.isfinite(space.low), space.low, -FAR)
        high = np.where(np.isfinite(space.high), space.high, FAR)
        slack = 1e-3 * (high - low)  # float rounding at the bounds is not damage
        outside = (array < low - slack) | (array > high + slack)
        if outside.any():
            row, col = np.argwhere(outside)[0]
            raise bad(f"key {key!r} holds {array[row, col]:.6g} at step {row}, far outside the env's range "
                      f"[{low[col]:.6g}, {high[col]:.6g}] (value {col})")


