"""The error hierarchy of underhand.

Every error the library raises on purpose derives from :class:`UnderhandError`. The CLI
catches that root class in one place, prints one line and exits with
:attr:`UnderhandError.exit_code`; anything else is a bug and shows its traceback.

Messages name the file, topic or field and state what was expected and what was found.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "CalibrationError",
    "DetectionError",
    "EstimationError",
    "HandDescriptionError",
    "InputFormatError",
    "LogReadError",
    "LogSchemaError",
    "LogWriteError",
    "MotionModelError",
    "OutputPathError",
    "PlanningError",
    "UnderhandError",
    "UsageError",
]


class UnderhandError(Exception):
    """Root of every error underhand raises on purpose.

    Args:
        message: One line that says what was wrong, naming the field or topic.
        path: The file the error is about, if any. It is prefixed to the message.
    """

    #: Exit code for the CLI: 2 for bad usage or input, 1 for a failed run.
    exit_code: int = 2

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.message = message
        self.path = str(path) if path is not None else None
        super().__init__(f"{self.path}: {message}" if self.path else message)


class UsageError(UnderhandError):
    """A command-line argument is invalid (e.g. ``--particles 0``)."""


class HandDescriptionError(UnderhandError):
    """A hand description is unknown or malformed; the message names the key."""


class LogReadError(UnderhandError):
    """An input MCAP file is missing, unreadable, truncated or corrupt."""


class LogSchemaError(UnderhandError):
    """An MCAP file lacks a required topic, or a message does not fit its schema."""


class LogWriteError(UnderhandError):
    """An output file cannot be written (a failed run: the disk filled, a write failed)."""

    exit_code = 1


class OutputPathError(LogWriteError):
    """An output path is refused before the run: it is an input, exists without ``--force``,
    is a directory, or its directory is missing or not writable (bad usage: exit 2)."""

    exit_code = 2


class InputFormatError(UnderhandError):
    """A text input (pose log, motor CSV, waypoint file) is malformed."""


class CalibrationError(UnderhandError):
    """A camera calibration or extrinsic file is malformed."""


class DetectionError(UnderhandError):
    """Tag detection cannot run (unknown family, unreadable video, ...)."""


class MotionModelError(UnderhandError):
    """The motion model cannot be evaluated for the given input."""

    exit_code = 1


class EstimationError(UnderhandError):
    """The estimator cannot run on the given session."""

    exit_code = 1


class PlanningError(UnderhandError):
    """The planner cannot produce a plan (e.g. unknown letter)."""
