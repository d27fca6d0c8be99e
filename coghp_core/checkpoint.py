"""Checkpoints: atomic writes, and loads that never execute code (`torch.load(weights_only=True)`),
check every stored CRC (torch itself skips them, so a flipped byte would change Adam state silently)
and refuse NaN or inf weights."""
from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import torch

from coghp_core.errors import CheckpointError

FORMAT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"
BEST_NAME = "best.pt"  # the checkpoint of the best periodic evaluation, same format
REQUIRED_KEYS = ("format_version", "agent", "env_name", "config", "obs_dim", "action_dim", "state", "step")


def atomic_write_bytes(path: Path, write) -> None:
    """Call `write(file_object)` on a temporary file next to `path`, then rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.chmod(tmp, 0o644)  # mkstemp makes 0600; results and policies are meant to be shared
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, lambda f: f.write(text.encode()))


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Serialised in memory first, so a full disk is an OSError (ENOSPC) from the write, not a torch error.
    Temporary files of earlier writes that a kill -9 left behind go first (a run has one writer: its lock)."""
    for stale in path.parent.glob(f".{path.name}.*.tmp"):
        stale.unlink(missing_ok=True)
    buf = io.BytesIO()
    torch.save(dict(payload, format_version=FORMAT_VERSION), buf)
    atomic_write_bytes(path, lambda f: f.write(buf.getbuffer()))


def non_finite_tensor(tree: Any, prefix: str = "") -> str | None:
    """The dotted name of the first floating tensor in a nested dict/list holding NaN or inf, or None."""
    if isinstance(tree, torch.Tensor):
        return (prefix or "tensor") if tree.is_floating_point() and not bool(torch.isfinite(tree).all()) else None
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, (list, tuple)) else ()
    for key, value in items:
        found = non_finite_tensor(value, f"{prefix}.{key}" if prefix else str(key))
        if found:
            return found
    return None


def resolve_checkpoint(path: str | Path) -> Path:
    """A run directory or a checkpoint file -> the checkpoint file."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_NAME
    if not p.exists():
        raise CheckpointError(f"no checkpoint at {p}: pass a run directory made by `coghp train` or its "
                              f"{CHECKPOINT_NAME}")
    return p


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    p = resolve_checkpoint(path)
    damaged = f"{p} is damaged (a stored CRC does not match): resume from another run or retrain"
    try:
        data = p.read_bytes()
        if zipfile.ZipFile(io.BytesIO(data)).testzip() is not None:
            raise CheckpointError(damaged)
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except CheckpointError:
        raise
    except zipfile.BadZipFile as exc:  # ... or a CRC error raised while reading a member
        raise CheckpointError(damaged if "CRC" in str(exc) else f"{p} is not a readable checkpoint (BadZipFile); "
                              "it may be truncated or corrupt: resume from another run or retrain") from None
    except Exception as exc:  # truncated zip, pickle with code, random bytes...
        raise CheckpointError(f"{p} is not a readable checkpoint ({type(exc).__name__}); "
                              "it may be truncated or corrupt: resume from another run or retrain") from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"{p} does not hold a coghp checkpoint (found {type(payload).__name__})")
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"{p} is missing {', '.join(missing)}: not a coghp checkpoint")
    if payload["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"{p} has checkpoint format {payload['format_version']}, "
                              f"this coghp reads {FORMAT_VERSION}")
    check_fields(payload, p)
    bad = non_finite_tensor(payload["state"])
    if bad:
        raise CheckpointError(f"{p} holds NaN or inf values ({bad}): the run diverged; retrain it (e.g. a lower lr)")
    return payload


def check_fields(payload: dict[str, Any], p: Path) -> None:
    """The payload's fields have their types (a hand-edited file gets one line, not a traceback later)."""
    def natural(value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= 0

    problems = [name for name, ok in (
        ("agent", isinstance(payload["agent"], str)), ("env_name", isinstance(payload["env_name"], str)),
        ("config", isinstance(payload["config"], dict)), ("state", isinstance(payload["state"], dict)),
        ("step", natural(payload["step"])), ("obs_dim", natural(payload["obs_dim"]) and payload["obs_dim"] > 0),
        ("action_dim", natural(payload["action_dim"]) and payload["action_dim"] > 0),
    ) if not ok]
    if problems:
        raise CheckpointError(f"{p} has a malformed {problems[0]} ({payload[problems[0]]!r:.40}): "
                              "it was edited or damaged; resume from another checkpoint or retrain")


def build_agent(payload: dict[str, Any], device: str = "cpu", with_optimizers: bool = True):
    """Recreate the agent stored in a loaded checkpoint (weights checked against the config)."""
    from coghp_core.agents import get_agent

    agent_cls, cfg_cls = get_agent(payload["agent"])
    cfg = cfg_cls.from_dict(payload["config"])
    agent = agent_cls(payload["obs_dim"], payload["action_dim"], cfg, device=device)
    try:
        agent.load_state_dict(payload["state"], with_optimizers=with_optimizers)
    except (RuntimeError, KeyError, ValueError, TypeError) as exc:  # TypeError: e.g. a state's step edited to a list
        first = str(exc).strip().splitlines()[0][:200]
        raise CheckpointError(f"checkpoint weights do not match its config ({first}); "
                              "the file is inconsistent") from None
    return agent
