"""Row segments: consecutive rows that belong together (one vehicle, one leader), numbered and
located by numpy arithmetic instead of per-row Python; shared by pairing and trace extraction."""

from __future__ import annotations

import numpy as np
import polars as pl

ID_SPAN = 1 << 32  # key = recording run * ID_SPAN + vehicle id (ids below 2**32)


ROW_INDEX = np.uint32 if pl.get_index_type() == pl.UInt32 else np.uint64  # polars' row index type


def segment_ids(new: pl.Series, first: int = 0) -> pl.Series:
    """first, first, first + 1, ...: the index of the run of rows that each row belongs to, a run
    starting at every True of `new` (whose first value must be True). The same as
    new.cum_sum() - 1 + first, built by repeating each run's index (numpy): a few times faster."""
    starts = new.arg_true().to_numpy()
    if new.len() and (starts.size == 0 or starts[0] != 0):
        raise ValueError("the first row must start a run")
    lengths = np.diff(starts, append=new.len())
    return pl.Series(np.repeat(np.arange(first, first + starts.size, dtype=np.int64), lengths))


def vehicle_starts(df: pl.DataFrame, id_col: str) -> tuple[pl.Series, pl.DataFrame] | None:
    """Flags of each vehicle's first row, and those rows as `row` and `key` (recording run * ID_SPAN
    + id); None unless the rows come grouped by recording with ids ascending in each (highD's
    layout), when a vehicle's rows are exactly one run. One adjacent-row pass over the rows;
    the checks run on the first rows only."""
    rec, ids = pl.col("recording_id"), pl.col(id_col)
    new = df.select(rec.ne_missing(rec.shift(1)) | ids.ne_missing(ids.shift(1))).to_series()
    rows = new.arg_true().cast(pl.Int64)
    first = df.select(rec, ids.alias("id"))[rows].with_columns(
        row=rows, rec_new=rec.ne_missing(rec.shift(1))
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
