"""One error root for everything a user can cause.

Library code raises these with a message that carries the failing values; the
``nid`` launcher turns them into a single ``error: ...`` line and exit code 1. Any
other exception is a bug and keeps its traceback.
"""

from __future__ import annotations


class NidError(Exception):
    """Base class of all errors caused by input, configuration or environment."""


class ConfigError(NidError):
    """A config file or ``--set`` override is malformed or names an unknown key."""


class DatasetError(NidError):
    """A dataset folder is missing, of unknown layout, or holds unreadable frames."""


class ArtifactError(NidError):
    """An artifact is missing, foreign, of an unsupported version, or cannot be written."""


class ModelError(NidError):
    """A model file is not ONNX or does not have the outputs the segmenter needs."""


class EvaluationError(NidError):
    """Inputs to ``nid evaluate`` give no metric: nothing matches, too few poses to align."""


class ShapeError(NidError, ValueError):
    """An array has the wrong shape; the message names the actual and expected shape."""


class Interrupted(NidError):
    """A run stopped by SIGINT or SIGTERM at a clean point; the message says how to go on.

    ``exit_code`` is the shell's for the signal (130 for SIGINT, 143 for SIGTERM).
    """

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


class StopNow(KeyboardInterrupt):
    """A second SIGINT/SIGTERM while a stage was stopping cleanly: it stops at once. A
    KeyboardInterrupt, so that every atomic write on the way out discards its temporary
    file; the message says what was left, ``exit_code`` is the signal's (130, 143)."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code
