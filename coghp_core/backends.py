"""The backends a policy acts through, without importing torch (policy_node checks parameters before it loads one).

`torch` is the reference; `onnx` and `onnx-int8` run the graphs `coghp export --onnx/--onnx-int8` writes
(`coghp_core.onnx_backend`), which hold no sampler.
"""
from __future__ import annotations

BACKENDS = ("torch", "onnx", "onnx-int8")  # what Policy.load(backend=...), policy_node and coghp eval accept


def acts_at(backend: str, temperature: float) -> bool:
    """Whether `backend` can act at `temperature`: the exported graphs only at 0."""
    return backend == "torch" or temperature <= 0
