"""Loading raw CSV/Parquet cells into checked Float64 columns, shared by the OpenACC and pairs
readers: every unparsable cell, NaN/inf, backwards time or duplicate key becomes a typed error."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from data_adapters.errors import (
    DtypeError,
    DuplicateKeyError,
    InvalidValueError,
    MissingFileError,
    TimeOrderError,
    raise_first,
)

LINE = "_line"
"""Column holding each row's position in its file (CSV line number, or Parquet row number)."""


def read_strings(path: Path, skip_lines: int = 0) -> pl.DataFrame:
    """Every cell of a CSV (header after `skip_lines` lines) or Parquet file, plus its `_line`.

    CSV cells stay String (empty = null) so that `to_float` can name a bad cell; Parquet keeps
    its dtypes. A file that cannot be parsed at all raises DtypeError naming it."""
    if not path.is_file():
        raise MissingFileError(str(path), "no such file", "check the path")
    try:
        if path.suffix.lower() == ".parquet":
            frame = pl.read_parquet(path)
            return frame.with_row_index(LINE, offset=1).with_columns(pl.col(LINE).cast(pl.Int64))
        frame = pl.read_csv(
            path,
            skip_lines=skip_lines,
            infer_schema=False,
            encoding="utf8-lossy",
            truncate_ragged_lines=False,
        )
    except (pl.exceptions.PolarsError, OSError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        line = ragged_line(path, skip_lines) if path.suffix.lower() != ".parquet" else None
        raise DtypeError(
            f"{path}, line {line}" if line else str(path),
            f"cannot be read as a table ({first})",
            "give every row as many comma-separated cells as the header (CSV), or a Parquet file",
        ) from err
    header_line = skip_lines + 1
    return frame.with_row_index(LINE, offset=header_line + 1).with_columns(
        pl.col(LINE).cast(pl.Int64)
    )


def ragged_line(path: Path, skip_lines: int) -> int | None:
    """Number of the first line after the header whose comma count differs from the header's."""
    try:
        lines = pl.read_csv(
            path,
            has_header=False,
            skip_lines=skip_lines,
            separator="\x1f",
            quote_char=None,
            infer_schema=False,
            encoding="utf8-lossy",
            new_columns=["text"],
        )
    except (pl.exceptions.PolarsError, OSError, ValueError):
        return None
    commas = lines.with_row_index(LINE, offset=skip_lines + 1).with_columns(
        pl.col("text").fill_null("").str.count_matches(",", literal=True).alias("n")
    )
    odd = commas.filter(pl.col("n") != commas["n"][0], pl.col(LINE) > skip_lines + 1)
    return int(odd[LINE][0]) if odd.height else None


def to_float(frame: pl.DataFrame, columns: list[str], source: str) -> pl.DataFrame:
    """Cast `columns` to Float64; a cell that is not a number, or is NaN/inf, raises naming it.

    Empty cells stay null (missing). Vectorised: one non-strict cast, then a filter for failures."""
    stripped = [
        pl.col(c).cast(pl.String).str.strip_chars().replace("", None).alias(c)
        if frame.schema[c] == pl.String
        else pl.col(c)
        for c in columns
    ]
    raw = frame.select([pl.col(LINE), *stripped])
    cast = raw.select([pl.col(LINE), *[pl.col(c).cast(pl.Float64, strict=False) for c in columns]])
    for c in columns:
        raise_first(
            raw,
            raw[c].is_not_null() & cast[c].is_null(),
            lambda row, c=c: DtypeError(
                f"{source}, line {row[LINE]}, column {c!r}",
                f"{row[c]!r} is not a number",
                "write numbers with a decimal point (no units or text), or leave the cell empty "
                "for missing",
            ),
        )
        raise_first(
            cast,
            cast[c].is_nan() | cast[c].is_infinite(),
            lambda row, c=c: InvalidValueError(
                f"{source}, line {row[LINE]}, column {c!r}",
                "is NaN or infinite",
                "leave the cell empty for a missing value, or remove the row",
            ),
        )
    return frame.with_columns(cast.select(columns))


def check_increasing(frame: pl.DataFrame, keys: list[str], column: str, source: str) -> None:
    """Raise if `column` repeats (DuplicateKeyError) or decreases (TimeOrderError) within `keys`,
    in file order. `frame` must hold `_line`."""
    step = pl.col(column).diff().over(keys) if keys else pl.col(column).diff()
    diffs = frame.select(pl.col(LINE), pl.col(column), step.alias("_step"))
    raise_first(
        diffs,
        pl.col("_step") == 0,
        lambda row: DuplicateKeyError(
            f"{source}, line {row[LINE]}, column {column!r}",
            f"value {row[column]} repeats the previous row's",
            "remove the duplicated row (one row per time step and pair)",
        ),
    )
    raise_first(
        diffs,
        pl.col("_step") < 0,
        lambda row: TimeOrderError(
            f"{source}, line {row[LINE]}, column {column!r}",
            f"{row[column]} is earlier than the row before it",
            "sort the rows by time (within each pair)",
        ),
    )
