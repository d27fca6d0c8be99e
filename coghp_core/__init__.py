"""coghp_core: offline OGBench data, CoGHP and baseline agents in PyTorch, training, evaluation, export."""

from coghp_core.shipped import shipped_policies

__version__ = "0.1.0"
__all__ = ["shipped_policies", "__version__"]
