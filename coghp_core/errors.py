"""User-facing errors: each carries a one-line message that names the problem and the fix."""


class CoGHPError(Exception):
    """Base class; the CLI prints the message alone (no traceback) and exits with status 2."""


class DatasetError(CoGHPError):
    """A dataset is missing, truncated or malformed."""


class CheckpointError(CoGHPError):
    """A checkpoint or exported policy is missing, corrupt or incompatible."""


class ConfigError(CoGHPError):
    """An unknown preset, config key or value."""
