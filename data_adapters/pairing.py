"""Leader/follower pairs from a TRACKS table: each follower row joined to its leader's row at the
same frame, by row arithmetic when the layout allows (highD) and by a hash join otherwise."""

from __future__ import annotations

import numpy as np
import polars as pl

from data_adapters.schema import PAIRS, conform
from data_adapters.segments import ID_SPAN, ROW_INDEX, new_segment, vehicle_starts


# --- pairs -------------------------------------------------------------------------------
def pairs_from_tracks(tracks: pl.LazyFrame) -> pl.LazyFrame:
    """PAIRS from a TRACKS table: each follower row joined to its leader's row at the same
    (recording_id, frame). Rows without a leader (or whose leader is absent at that frame) are
    kept with null lead columns, so extraction can count them; src_* columns are carried.

    Collects `tracks`. When every vehicle's rows are contiguous and one per frame (highD's
    layout), the leader's row is found by arithmetic (first row + frame offset) and gathered;
    otherwise, by a hash join."""
    extra = [c for c in tracks.collect_schema().names() if c.startswith("src_")]
    df = (
        tracks.select(
            "recording_id",
            "vehicle_id",
            "leader_id",
            "frame",
            "t",
            *LEAD_COLUMNS,
            "lane_id",
            "vehicle_class",
            *extra,
        )
        .collect()
        .rechunk()
    )  # only what pairs need is computed
    ego = df.select(
        "recording_id",
        pl.col("vehicle_id").alias("follower_id"),
        "leader_id",
        "frame",
        "t",
        *(
            pl.col(src).alias(dst)
            for dst, src in (
                ("ego_x", "x"),
                ("ego_v", "v"),
                ("ego_a", "a"),
                ("ego_length", "length"),
            )
        ),
        "lane_id",
        "vehicle_class",
        *extra,
    )
    lead = _lead_by_row(df)
    if lead is None:
        lead = (
            ego.select("recording_id", "leader_id", "frame")
            .join(
                df.select(
                    "recording_id",
                    "frame",
                    pl.col("vehicle_id").alias("leader_id"),
                    *(pl.col(c).alias(f"lead_{c}") for c in LEAD_COLUMNS),
                ),
                on=["recording_id", "leader_id", "frame"],
                how="left",
                maintain_order="left",
            )
            .select(f"lead_{c}" for c in LEAD_COLUMNS)
        )
    pairs = pl.concat([ego, lead], how="horizontal")
    gap = pl.col("lead_x") - pl.col("ego_x") - (pl.col("ego_length") + pl.col("lead_length")) / 2
    return conform(pairs.with_columns(gap=gap).lazy(), PAIRS)


LEAD_COLUMNS = ("x", "v", "a", "length")  # the leader's TRACKS columns that PAIRS carries as lead_*


def _lead_by_row(df: pl.DataFrame) -> pl.DataFrame | None:
    """lead_* columns by row arithmetic, or None when some vehicle's rows are not one contiguous
    segment with one row per frame (then the arithmetic would point at the wrong rows). Within a
    segment of rows behind one leader id, the leader's row is the follower's row + a constant
    (found once per segment, by binary search among the vehicles' first rows) while both have
    that frame."""
    found = vehicle_starts(df, "vehicle_id")
    if (
        found is None
        or not df.select((pl.lit(found[0]) | (pl.col("frame").diff() == 1)).all()).item()
    ):
        return None
    new, first = found
    first = first.with_columns(
        frame=df["frame"].gather(first["row"]),
        n=pl.concat([first["row"], pl.Series([df.height])]).diff().drop_nulls(),
    )
    seg_rows = df.select(pl.lit(new) | new_segment("leader_id")).to_series().arg_true()
    seg = df.select("leader_id", "frame")[seg_rows].with_columns(row=seg_rows.cast(pl.Int64))
    follower = first["key"].gather(first["row"].search_sorted(seg["row"], side="right") - 1)
    want = (follower // ID_SPAN * ID_SPAN + seg["leader_id"]).fill_null(-1)
    lead = first[first["key"].search_sorted(want).clip(0, first.height - 1)]
    hit = (lead["key"] == want).to_numpy()
    lengths = np.diff(seg_rows.to_numpy(), append=df.height)
    lo, hi, delta = (
        np.repeat(np.where(hit, v.to_numpy(), 0), lengths)
        for v in (
            lead["frame"],
            lead["frame"] + lead["n"],
            lead["row"] - lead["frame"] - seg["row"] + seg["frame"],
        )
    )
    frame = df["frame"].to_numpy()
    valid = (frame >= lo) & (frame < hi)
    lead_cols = df.select(LEAD_COLUMNS)[
        np.where(valid, np.arange(df.height) + delta, 0).astype(ROW_INDEX)
    ]
    return lead_cols.select(
        pl.when(pl.Series(valid)).then(pl.col(c)).alias(f"lead_{c}") for c in LEAD_COLUMNS
    )
