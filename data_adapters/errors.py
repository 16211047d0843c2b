"""Typed errors for bad input: each names the file, column, row or option and says how to fix it.
The CLI prints them on one line and exits with code 2."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import polars as pl


class InputError(Exception):
    """Base of every error a user can cause. `where` names the file/column/row/option; `fix` says
    what to do."""

    def __init__(self, where: str, problem: str, fix: str) -> None:
        self.where = where
        self.problem = problem
        self.fix = fix
        super().__init__(f"{where}: {problem}. Fix: {fix}")

    def __reduce__(self):  # pickles with its three fields (errors cross process pools)
        return type(self), (self.where, self.problem, self.fix)


class MissingFileError(InputError):
    """A file or folder that is needed does not exist (or a companion file is missing)."""


class MissingColumnError(InputError):
    """A required column is absent (missing or misspelt)."""


class DtypeError(InputError):
    """A column holds values that do not parse as its documented type."""


class InvalidValueError(InputError):
    """A value is NaN, infinite, negative where it must not be, or otherwise out of range."""


class TimeOrderError(InputError):
    """Time (or frame) goes backwards within one vehicle or pair."""


class DuplicateKeyError(InputError):
    """The same key (e.g. vehicle id and frame) appears more than once."""


class EmptySelectionError(InputError):
    """Nothing is left after selection or filtering."""


class OptionError(InputError):
    """A command-line option or config value is invalid."""


def raise_first(
    frame: pl.DataFrame,
    bad: pl.Expr | pl.Series,
    error: Callable[[dict[str, Any]], InputError],
) -> None:
    """Raise `error(row)` for the first row of `frame` (a dict of its values) where `bad` holds;
    return when no row does. Shared by the readers that name a bad row's file, column and line."""
    mask = frame.select(bad).to_series()
    if mask.any():
        raise error(frame.filter(mask).row(0, named=True))
