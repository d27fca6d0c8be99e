"""Sampled numpy batches to float32 tensors on the training device."""
from __future__ import annotations

import numpy as np
import torch


def to_device(batch: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    """On CUDA the arrays go through pinned memory with non-blocking copies: a copy from pageable
    memory blocks the host until the GPU has run every queued kernel, a synchronisation per update
    that would stop the host from queueing the next update while the GPU works on this one."""
    if device.type != "cuda":
        return {k: torch.as_tensor(v, dtype=torch.float32, device=device) for k, v in batch.items()}
    return {k: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32)).pin_memory().to(device, non_blocking=True)
            for k, v in batch.items()}
