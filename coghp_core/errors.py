"""User-facing errors: each carries a one-line message that names the problem and the fix."""


class CoGHPError(Exception):
    """Base class; the CLI prints the message alone (no traceback) and exits with status 2."""


class DatasetError(CoGHPError):
    """A dataset is missing, truncated or malformed."""


class CheckpointError(CoGHPError):
    """A checkpoint or exported policy is missing, corrupt or incompatible."""


class ConfigError(CoGHPError):
    """An unknown preset, config key or value."""


class RunError(CoGHPError):
    """A run directory is missing, damaged, in use, or would be overwritten."""


class TrainingDiverged(CoGHPError):
    """A loss or parameter became NaN or inf; the last good checkpoint is kept."""


class Interrupted(KeyboardInterrupt):
    """A signal stopped a command after it saved its state; the CLI exits with 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
