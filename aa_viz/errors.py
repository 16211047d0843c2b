"""Typed errors of the library layer (run folders, models, options), on the same base as the
data adapters' errors so the CLI reports every user-caused problem the same way."""

from __future__ import annotations

from data_adapters.errors import InputError, OptionError

__all__ = ["InputError", "ModelFileError", "OptionError", "RunError"]


class RunError(InputError):
    """A run folder is missing, or lacks a table that an earlier command should have written."""


class ModelFileError(InputError):
    """A model or checkpoint file is missing, corrupt, or not one of ours."""
