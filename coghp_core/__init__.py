"""coghp_core: offline OGBench data, CoGHP and baseline agents in PyTorch, training, evaluation, export."""

__version__ = "0.1.0"
