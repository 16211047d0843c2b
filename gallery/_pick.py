"""Choosing the one trace per style that a driver-wise figure shows: the longest test trace of the
style that every wanted controller drove, so each figure is reproducible from the run's tables."""

from __future__ import annotations

import polars as pl

from aa_viz.config import STYLES


def trace_per_style(rollouts: pl.DataFrame, controllers: tuple[str, ...]) -> dict[str, str]:
    """{style: trace_id}: per style, the longest trace with rollouts of all `controllers` (ties:
    smallest id)."""
    have = (
        rollouts.filter(pl.col("controller").is_in(controllers))
        .group_by("style", "trace_id")
        .agg(pl.col("controller").n_unique().alias("n_ctrl"), pl.col("step").max().alias("steps"))
        .filter(pl.col("n_ctrl") == len(controllers))
        .sort(["style", "steps", "trace_id"], descending=[False, True, False])
        .group_by("style", maintain_order=True)
        .first()
    )
    picked = dict(zip(have["style"].to_list(), have["trace_id"].to_list(), strict=True))
    return {s: picked[s] for s in STYLES if s in picked}
