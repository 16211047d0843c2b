"""Row segments: consecutive rows that belong together (one vehicle, one leader), numbered and
located by numpy arithmetic instead of per-row Python; shared by pairing and trace extraction."""

from __future__ import annotations

import functools
import operator

import numpy as np
import polars as pl

ID_SPAN = 1 << 32  # key = recording segment * ID_SPAN + vehicle id (ids below 2**32)


ROW_INDEX = np.uint32 if pl.get_index_type() == pl.UInt32 else np.uint64  # polars' row index type


def new_segment(*columns: str) -> pl.Expr:
    """True on each row where one of `columns` differs from the row before (nulls count as
    values, the first row is always True): the rows that start a segment."""
    return functools.reduce(
        operator.or_, (pl.col(c).ne_missing(pl.col(c).shift(1)) for c in columns)
    )


def segment_ids(new: pl.Series, first: int = 0) -> pl.Series:
    """first, first, first + 1, ...: the index of the segment that each row belongs to, a segment
    starting at every True of `new` (whose first value must be True). The same as
    new.cum_sum() - 1 + first, built faster by repeating each segment's index (numpy)."""
    starts = new.arg_true().to_numpy()
    if new.len() and (starts.size == 0 or starts[0] != 0):
        raise ValueError("the first row must start a segment")
    lengths = np.diff(starts, append=new.len())
    return pl.Series(np.repeat(np.arange(first, first + starts.size, dtype=np.int64), lengths))


def vehicle_starts(df: pl.DataFrame, id_col: str) -> tuple[pl.Series, pl.DataFrame] | None:
    """Flags of each vehicle's first row, and those rows as `row` and `key` (recording segment *
    ID_SPAN + id); None unless the rows come grouped by recording with ids ascending in each
    (highD's layout), when a vehicle's rows are exactly one segment. One adjacent-row pass over
    the rows; the checks look at the first rows only."""
    new = df.select(new_segment("recording_id", id_col)).to_series()
    rows = new.arg_true().cast(pl.Int64)
    first = df.select("recording_id", pl.col(id_col).alias("id"))[rows].with_columns(
        row=rows, rec_new=new_segment("recording_id")
    )
    ok = first.select(
        (pl.col("id").min() >= 0)
        & (pl.col("id").max() < ID_SPAN)
        & (pl.col("rec_new") | (pl.col("id").diff() > 0)).all()
    ).item()
    recordings = first.filter("rec_new")["recording_id"]
    if not (ok and recordings.n_unique() == recordings.len()):
        return None
    return new, first.select(
        "row", key=(pl.col("rec_new").cum_sum().cast(pl.Int64) - 1) * ID_SPAN + pl.col("id")
    )
