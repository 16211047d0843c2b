"""Typed errors of the library layer (run folders, models, options), on the same base as the
data adapters' errors so the CLI reports every user-caused problem the same way."""

from __future__ import annotations

from data_adapters.errors import InputError, OptionError

__all__ = [
    "InputError",
    "ModelFileError",
    "OptionError",
    "RunError",
    "RunFileError",
    "StaleRunError",
]


class RunError(InputError):
    """A run folder is missing, or lacks a table that an earlier command should have written."""


class RunFileError(RunError):
    """A run file is unreadable: a truncated or non-Parquet table, an invalid manifest.json, or a
    `--out` that is a file where a folder belongs."""


class StaleRunError(RunError):
    """A table a command needs is stale: an input of the step that wrote it changed since, or it
    is not what the manifest recorded (a command stopped before recording it, or an edit)."""


class ModelFileError(InputError):
    """A model or checkpoint file is missing, corrupt, or not one of ours."""
