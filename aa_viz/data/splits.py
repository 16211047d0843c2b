"""Train / validation / test splits, by trace (no trace crosses splits) or by row, deterministic in
the seed; one `splits.parquet` per run that the regressors, calibrations and agents all share."""

from __future__ import annotations

import numpy as np
import polars as pl

from aa_viz.errors import OptionError
from aa_viz.runs import Run

SPLITS = ("train", "val", "test")
DEFAULT_FRACTIONS = (0.65, 0.15, 0.20)
"""train / validation / test shares (paper Sec. IV-C)."""


def _labels(n: int, fractions: tuple[float, float, float], seed: int) -> np.ndarray:
    """Split names for n items in a seeded random order, in the given shares (rounded down, rest
    test)."""
    if len(fractions) != 3 or min(fractions) < 0 or abs(sum(fractions) - 1.0) > 1e-6:
        raise OptionError(
            f"split fractions {tuple(fractions)}",
            "must be three non-negative shares summing to 1",
            "give e.g. 0.65,0.15,0.2",
        )
    n_train, n_val = int(n * fractions[0]), int(n * fractions[1])
    names = np.array(["test"] * n, dtype=object)
    order = np.random.default_rng(seed).permutation(n)
    names[order[:n_train]] = "train"
    names[order[n_train : n_train + n_val]] = "val"
    return names


def split_traces(
    trace_ids,
    fractions: tuple[float, float, float] = DEFAULT_FRACTIONS,
    seed: int = 0,
) -> pl.DataFrame:
    """(trace_id, split) for the distinct trace ids, sorted: a seeded permutation of the sorted ids
    cut at the shares, so the result depends only on the set of ids and the seed."""
    ids = pl.Series("trace_id", list(trace_ids), dtype=pl.String).unique().sort()
    return pl.DataFrame({"trace_id": ids, "split": _labels(len(ids), fractions, seed).tolist()})


def split_rows(
    rows: pl.DataFrame,
    fractions: tuple[float, float, float] = DEFAULT_FRACTIONS,
    seed: int = 0,
) -> pl.DataFrame:
    """`rows` sorted by (trace_id, step) with a `split` column from a seeded permutation of the rows
    (the row-split option: neighbouring samples of one trace may land in different splits)."""
    rows = rows.sort("trace_id", "step")
    return rows.with_columns(split=pl.Series(_labels(rows.height, fractions, seed).tolist()))


def with_split(
    rows: pl.DataFrame,
    splits: pl.DataFrame,
    by: str = "trace",
    fractions: tuple[float, float, float] = DEFAULT_FRACTIONS,
    seed: int = 0,
) -> pl.DataFrame:
    """`rows` with a `split` column: from the run's trace splits (by="trace") or by row
    (by="row")."""
    if by == "trace":
        return rows.drop("split", strict=False).join(
            splits.select("trace_id", "split"), on="trace_id", how="inner"
        )
    if by == "row":
        return split_rows(rows.drop("split", strict=False), fractions, seed)
    raise OptionError(f"split_by {by!r}", "is not a split mode", "use 'trace' or 'row'")


MIN_TRACES = {"train": 3, "val": 1, "test": 1}
"""Fewest traces per split that a style's closed-loop evaluation and agents use. When fewer traces
of a split carry the style's label, the split's traces with the largest share of that style's tags
fill up to this number, so every style has traces to drive (our choice; the paper's highD has
plenty of each)."""


def style_trace_ids(
    splits: pl.DataFrame, trace_styles: pl.DataFrame, style: str
) -> dict[str, list[str]]:
    """Trace ids per split for `style`: its labelled traces (largest share first), topped up by the
    traces with the largest share of the style where a split has fewer than MIN_TRACES."""
    shares = trace_styles.select("trace_id", "label", pl.col(f"share_{style}").alias("share"))
    table = (
        splits.select("trace_id", "split")
        .join(shares, on="trace_id", how="inner")
        .with_columns(mine=pl.col("label") == style)
    )
    ranked = table.sort(
        ["split", "mine", "share", "trace_id"],
        descending=[False, True, True, False],
        nulls_last=True,
    )
    counts = ranked.group_by("split").agg(pl.col("mine").fill_null(False).sum().alias("n_mine"))
    picked = (
        ranked.join(counts, on="split")
        .with_columns(rank=pl.int_range(pl.len()).over("split"))
        .filter(
            pl.col("rank")
            < pl.max_horizontal(
                pl.col("n_mine"), pl.col("split").replace_strict(MIN_TRACES, default=1)
            )
        )
    )
    return {
        split: picked.filter(pl.col("split") == split)["trace_id"].to_list() for split in SPLITS
    }


def ensure_splits(
    run: Run, seed: int = 0, fractions: tuple[float, float, float] = DEFAULT_FRACTIONS
) -> pl.DataFrame:
    """The run's `splits.parquet`; written from the traces of `following` when it does not exist
    yet."""
    if run.has("splits"):
        return run.read("splits")
    ids = (
        run.scan("following", "the train/val/test split")
        .select("trace_id")
        .unique()
        .collect()["trace_id"]
    )
    splits = split_traces(ids, fractions, seed)
    run.write_table("splits", splits)
    return splits
