"""The frozen expert: the SAC actor's deterministic action tanh(mean), as OGBench's data
generation runs it (temperature 0).

On disk: `expert.safetensors` (actor weights) + `expert.json` (shapes, how it was trained, its
measured quality). `ExpertPolicy.save` writes both atomically from a trained `SAC`.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from coghp_core.errors import CheckpointError
from coghp_core.expert.sac import TanhGaussianActor

WEIGHTS, META = "expert.safetensors", "expert.json"
FORMAT_VERSION = 1


class ExpertPolicy:
    def __init__(self, actor: TanhGaussianActor, meta: dict[str, Any]):
        self.actor, self.meta = actor.eval(), meta
        self.obs_dim, self.action_dim = int(meta["obs_dim"]), int(meta["action_dim"])

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """(..., obs_dim) -> (..., action_dim) deterministic actions in [-1, 1] (float32)."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape[-1] != self.obs_dim:
            raise ValueError(f"expert expects observations of size {self.obs_dim}, got {x.shape[-1]}")
        return self.actor.mode(torch.from_numpy(x)).numpy()

    @staticmethod
    def save(directory: str | Path, sac, meta: dict[str, Any]) -> None:
        from safetensors.torch import save

        from coghp_core.checkpoint import atomic_write_bytes, write_json

        d = Path(directory)
        tensors = {k: v.detach().clone().contiguous() for k, v in sac.actor.state_dict().items()}
        atomic_write_bytes(d / WEIGHTS, lambda f: f.write(save(tensors)))
        write_json(d / META, dict(meta, obs_dim=sac.obs_dim, action_dim=sac.action_dim,
                                  hidden_dims=list(sac.cfg.actor_hidden_dims), format_version=FORMAT_VERSION))

    @classmethod
    def load(cls, directory: str | Path) -> "ExpertPolicy":
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        d = Path(directory)
        hint = "pass a directory written by `coghp expert train` (e.g. experts/ant)"
        if not (d / META).is_file() or not (d / WEIGHTS).is_file():
            raise CheckpointError(f"no expert at {d} ({META} and {WEIGHTS} expected): {hint}")
        try:
            meta = json.loads((d / META).read_text())
            if meta.get("format_version") != FORMAT_VERSION:
                raise CheckpointError(f"expert at {d} has format {meta.get('format_version')}, "
                                      f"this coghp reads {FORMAT_VERSION}")
            actor = TanhGaussianActor(int(meta["obs_dim"]), int(meta["action_dim"]), tuple(meta["hidden_dims"]), 1.0)
            actor.load_state_dict(load_file(str(d / WEIGHTS)))
        except CheckpointError:
            raise
        except (json.JSONDecodeError, SafetensorError, KeyError, ValueError, TypeError, RuntimeError) as exc:
            msg = str(exc).splitlines()[0][:200] if str(exc) else ""
            raise CheckpointError(f"expert at {d} is corrupt or does not match its {META} "
                                  f"({type(exc).__name__}: {msg}): {hint}") from None
        return cls(actor, meta)
