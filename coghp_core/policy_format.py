"""The exported-policy format, written and read here only: POLICY_DIR/policy.json + weights.safetensors.

policy.json holds what a controller needs besides the weights (env name, dimensions, H, k,
feature_dim, action bounds, the goal template and x/y indices for navigation goals, the agent's
config) and the SHA-256 of weights.safetensors, so bit rot or a partial copy is caught on load.
`write_policy` builds the whole directory in a temporary sibling and renames it into place, so a
failed export (disk full, Ctrl-C) leaves the previous policy as it was; `read_policy` checks every
field (types, dimensions, bounds, indices, the checksum, finite weights) with one-line
`CheckpointError`s. `coghp_core.runtime.Policy` turns what it reads into a controller.

POLICY_DIR/warm_start.safetensors (optional, checksum `warm_start_sha256`) holds, in bf16, every
network tensor of the trained agent that weights.safetensors lacks (the value, its target, the
critics), so that `coghp train --warm-start POLICY_DIR` rebuilds the whole agent
(`coghp_core.export.warm_start_agent`); acting needs none of it.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import tempfile
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from coghp_core.checkpoint import atomic_write_bytes, atomic_write_text, non_finite_tensor, write_json
from coghp_core.config import coerce
from coghp_core.errors import CheckpointError, ConfigError

FORMAT_VERSION = 2  # 2: weights_sha256 added
WEIGHTS_NAME = "weights.safetensors"
META_NAME = "policy.json"
CARD_NAME = "README.md"
WARM_NAME = "warm_start.safetensors"


@dataclass(frozen=True)
class PolicyMeta:
    format_version: int
    agent: str
    env_name: str
    obs_dim: int
    goal_dim: int  # goals are full states: goal_dim == obs_dim
    action_dim: int
    num_subgoals: int  # subgoals `act` returns (CoGHP: H, HIQL: 1, flat agents: 0)
    subgoal_steps: int  # k
    feature_dim: int  # width of each subgoal latent
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    goal_template: tuple[float, ...]  # a full goal state; navigation targets replace its x, y
    xy_indices: tuple[int, ...] | None  # where x and y sit in a goal (navigation), else None
    config: dict[str, Any]  # the agent's config (`to_dict()`)
    weights_sha256: str = ""  # filled in by `write_policy`
    normalization: str = "none"
    subgoal_order: str = "far_to_near"
    training_step: int = 0
    training_commit: str = "unknown"
    exported_at: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)  # preset, update scheme, commands (see export)
    warm_start_sha256: str = ""  # of warm_start.safetensors; empty: the policy has none


def is_policy_dir(path: str | Path) -> bool:
    return (Path(path) / META_NAME).is_file()


def check_meta(meta: PolicyMeta, where: str) -> None:
    """Every cross-field rule of the format; `where` names the file in the one-line error."""
    def bad(problem: str) -> CheckpointError:
        return CheckpointError(f"{where}: {problem}; re-export the policy with `coghp export RUN --out DIR`")

    if meta.format_version != FORMAT_VERSION:
        raise CheckpointError(f"{where} has policy format {meta.format_version}, this coghp reads {FORMAT_VERSION}: "
                              "re-export the policy with `coghp export RUN --out DIR`")
    if not meta.env_name:
        raise bad("env_name is empty")
    if meta.obs_dim < 1 or meta.action_dim < 1:
        raise bad(f"obs_dim and action_dim must be positive, got {meta.obs_dim} and {meta.action_dim}")
    if meta.goal_dim != meta.obs_dim:
        raise bad(f"goal_dim {meta.goal_dim} differs from obs_dim {meta.obs_dim} (goals are full states)")
    if min(meta.num_subgoals, meta.subgoal_steps, meta.feature_dim) < 0:
        raise bad("num_subgoals, subgoal_steps and feature_dim must not be negative")
    for name in ("action_low", "action_high"):
        bounds = getattr(meta, name)
        if len(bounds) != meta.action_dim:
            raise bad(f"{name} has {len(bounds)} values, action_dim is {meta.action_dim}")
        if not all(math.isfinite(b) for b in bounds):
            raise bad(f"{name} holds a non-finite value")
    if any(lo >= hi for lo, hi in zip(meta.action_low, meta.action_high)):
        raise bad("action_low must be below action_high in every dimension (bounds swapped?)")
    if len(meta.goal_template) != meta.goal_dim:
        raise bad(f"goal_template has {len(meta.goal_template)} values, goal_dim is {meta.goal_dim}")
    if not all(math.isfinite(v) for v in meta.goal_template):
        raise bad("goal_template holds a non-finite value")
    xy = meta.xy_indices
    if xy is not None and (len(xy) != 2 or xy[0] == xy[1] or not all(0 <= i < meta.goal_dim for i in xy)):
        raise bad(f"xy_indices must be two different indices in 0..{meta.goal_dim - 1}, got {list(xy)}")


def meta_from_json(raw: Any, where: str) -> PolicyMeta:
    """policy.json's parsed content -> a checked PolicyMeta (typed by the dataclass fields)."""
    if not isinstance(raw, dict):
        raise CheckpointError(f"{where} holds {type(raw).__name__}, not a policy description; re-export the policy")
    if raw.get("format_version") != FORMAT_VERSION:  # first, so an old policy gets "re-export", not "lacks ..."
        raise CheckpointError(f"{where} has policy format {raw.get('format_version')}, this coghp reads "
                              f"{FORMAT_VERSION}: re-export the policy with `coghp export RUN --out DIR`")
    hints = typing.get_type_hints(PolicyMeta)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(PolicyMeta):
        if f.name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise CheckpointError(f"{where} lacks {f.name}; re-export the policy with this coghp version")
            continue
        value = raw[f.name]
        if f.name in ("config", "provenance"):
            if not isinstance(value, dict):
                raise CheckpointError(f"{where}: {f.name} must be an object, got {value!r:.60}; re-export the policy")
            values[f.name] = value
            continue
        try:
            values[f.name] = coerce(f.name, value, hints[f.name])
        except ConfigError as exc:
            raise CheckpointError(f"{where}: {exc}; re-export the policy") from None
    meta = PolicyMeta(**values)
    check_meta(meta, where)
    return meta


def read_meta(path: str | Path) -> PolicyMeta:
    """The checked policy.json of a policy directory (no weights read)."""
    p = Path(path)
    meta_path = p / META_NAME
    if not meta_path.is_file() or not (p / WEIGHTS_NAME).is_file():
        raise CheckpointError(f"{p} is not an exported policy (needs {META_NAME} and {WEIGHTS_NAME}); "
                              "make one with: coghp export RUN --out DIR")
    try:
        raw = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{meta_path} is not valid JSON ({getattr(exc, 'msg', exc)}); "
                              "re-export the policy") from None
    except RecursionError:  # nesting deeper than Python's stack: not a policy.json this project wrote
        raise CheckpointError(f"{meta_path} is nested too deeply to be a policy description; re-export the "
                              "policy") from None
    return meta_from_json(raw, str(meta_path))


def read_policy(path: str | Path) -> tuple[PolicyMeta, dict[str, torch.Tensor]]:
    """(meta, weights) of a policy directory, after the checksum and a finiteness check."""
    meta = read_meta(path)
    state = _checked_tensors(Path(path) / WEIGHTS_NAME, meta.weights_sha256,
                             "weights ({bad}): the run diverged; retrain it")
    return meta, state


def _checked_tensors(file: Path, sha256: str, non_finite: str) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file whose SHA-256 is `sha256`; one-line CheckpointErrors otherwise."""
    from safetensors import SafetensorError
    from safetensors.torch import load as safetensors_load

    data = file.read_bytes()
    if hashlib.sha256(data).hexdigest() != sha256:
        raise CheckpointError(f"{file} does not match the SHA-256 recorded in {META_NAME} (damaged or "
                              "partly copied): copy the policy again or re-export it")
    try:
        tensors = safetensors_load(data)
    except (SafetensorError, ValueError) as exc:
        raise CheckpointError(f"{file} is corrupt or truncated ({exc}); re-export the policy") from None
    bad = non_finite_tensor(tensors)
    if bad:
        raise CheckpointError(f"{file} holds NaN or inf " + non_finite.format(bad=bad))
    return tensors


def read_warm_start(path: str | Path) -> tuple[PolicyMeta, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """(meta, acting weights, warm-start tensors in fp32) of a policy directory exported with them."""
    meta, state = read_policy(path)
    warm_path = Path(path) / WARM_NAME
    if not meta.warm_start_sha256 or not warm_path.is_file():
        raise CheckpointError(f"{path} has no {WARM_NAME} (exported before warm starts existed): export its run "
                              "again with `coghp export RUN --out DIR`, or train from scratch")
    warm = _checked_tensors(warm_path, meta.warm_start_sha256, "values ({bad}): re-export the policy from its run")
    return meta, state, {k: v.float() if v.is_floating_point() else v for k, v in warm.items()}


def write_policy(out: str | Path, meta: PolicyMeta, state: dict[str, torch.Tensor], card: str | None = None,
                 warm: dict[str, torch.Tensor] | None = None) -> Path:
    """Write a complete policy directory at `out` (replacing one there) or raise, leaving `out` as it was.
    `warm` (optional): the warm-start tensors, stored in bf16 as WARM_NAME.

    Files in an existing `out` that the export does not write (notes, plots) are carried over."""
    from safetensors.torch import save as safetensors_save

    out = Path(out)
    bad = non_finite_tensor(state) or (non_finite_tensor(warm) if warm else None)
    if bad:
        raise CheckpointError(f"refusing to export NaN or inf weights ({bad}): the run diverged; retrain it")
    if out.exists() and not out.is_dir():
        raise CheckpointError(f"{out} is a file: pass --out a directory")
    if out.is_dir() and any(out.iterdir()) and not is_policy_dir(out):
        raise CheckpointError(f"{out} exists and is not a policy directory: pass --out a new or empty directory")
    weights = safetensors_save(state)
    warm_bytes = None if warm is None else safetensors_save(
        {k: v.to(torch.bfloat16) if v.is_floating_point() else v for k, v in warm.items()})
    meta = dataclasses.replace(meta, weights_sha256=hashlib.sha256(weights).hexdigest(),
                               warm_start_sha256=hashlib.sha256(warm_bytes).hexdigest() if warm_bytes else "")
    check_meta(meta, f"the policy for {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp makes 0700; policies are meant to be shared
        atomic_write_bytes(tmp / WEIGHTS_NAME, lambda f: f.write(weights))
        if warm_bytes is not None:
            atomic_write_bytes(tmp / WARM_NAME, lambda f: f.write(warm_bytes))
        write_json(tmp / META_NAME, dataclasses.asdict(meta))
        if card is not None:
            atomic_write_text(tmp / CARD_NAME, card)
        if out.is_dir():
            for item in out.iterdir():
                if item.name != WARM_NAME and not (tmp / item.name).exists():  # an old snapshot is not this one
                    (shutil.copytree if item.is_dir() else shutil.copy2)(item, tmp / item.name)
            # Two renames: a crash between them leaves the old policy in .NAME.old-PID beside `out`.
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            os.rename(out, old)
            os.rename(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
