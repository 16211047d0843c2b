"""Per-style statistics of a tagged table (paper Fig. 3, Sec. IV-B): tag counts and shares,
acceleration and headway PDFs and their modes, rows per leaf; and the explorer's row filters."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import polars as pl

from aa_viz.config import STYLES
from aa_viz.errors import OptionError
from aa_viz.styles.classify import TAG_FLAGS, rule_table

DEFAULT_ACCEL_BINS = np.round(-4.05 + 0.1 * np.arange(82), 10)
"""[m/s^2] acceleration PDF bin edges: 0.1 wide, centred on multiples of 0.1 (the paper's modes)."""


DEFAULT_HEADWAY_BINS = np.round(0.1 * np.arange(51), 10)
"""[s] headway PDF bin edges from 0 to 5 s, 0.1 wide."""


@dataclass(frozen=True)
class StyleStats:
    """Per-style statistics of Fig. 3 / Sec. IV-B, as tables (the app, report and CLI read
    these)."""

    summary: pl.DataFrame
    """style, n_tags, share_of_rows, share_double_tagged, share_braking (ego_a < 0),
    share_accelerating (ego_a > 0), accel_mode [m/s^2], headway_mode [s] (bin centres)."""
    accel_pdf: pl.DataFrame
    """style, bin_left, bin_right, bin_center [m/s^2], density [1/(m/s^2)]; integrates to 1 per
    style over the bins (values outside the bins are left out)."""
    headway_pdf: pl.DataFrame
    """style, bin_left, bin_right, bin_center [s], density [1/s]; as accel_pdf."""
    counts_by_rule: pl.DataFrame
    """rule, tags, n_rows, share_of_rows: every leaf of RULES in table order."""


def _bin_edges(edges: Sequence[float], name: str) -> np.ndarray:
    """`edges` as an array; OptionError unless two or more finite, increasing, evenly spaced."""
    out = np.asarray(edges, dtype=np.float64)
    steps = np.diff(out) if out.ndim == 1 and out.size >= 2 else np.array([])
    even = (
        steps.size > 0 and np.all(steps > 0) and np.allclose(steps, steps[0], rtol=1e-6, atol=0.0)
    )
    if not (even and np.all(np.isfinite(out))):
        raise OptionError(
            f"option {name}",
            "must be two or more finite, increasing, evenly spaced bin edges",
            "give edges such as numpy.arange(-4, 4.01, 0.1)",
        )
    return out


def _pdf(tags: pl.LazyFrame, column: str, edges: np.ndarray) -> pl.LazyFrame:
    """Density per style over the even bins [edges[i], edges[i+1]) of `column`, in one group_by."""
    n_bins, width = len(edges) - 1, (edges[-1] - edges[0]) / (len(edges) - 1)
    index = ((pl.col(column) - edges[0]) / width).floor().cast(pl.Int64)
    counts = (
        tags.select(index.alias("bin"), *TAG_FLAGS.values())
        .filter(pl.col("bin").is_between(0, n_bins - 1))
        .group_by("bin")
        .agg(*[pl.col(f).sum().alias(s) for s, f in TAG_FLAGS.items()])
    )
    bins = pl.LazyFrame(
        {
            "bin": np.arange(n_bins, dtype=np.int64),
            "bin_left": edges[:-1],
            "bin_right": edges[1:],
        }
    ).with_columns(bin_center=(pl.col("bin_left") + pl.col("bin_right")) / 2)
    long = (
        bins.join(counts, on="bin", how="left")
        .unpivot(
            index=["bin", "bin_left", "bin_right", "bin_center"],
            on=list(STYLES),
            variable_name="style",
            value_name="count",
        )
        .with_columns(pl.col("count").fill_null(0))
    )
    width = pl.col("bin_right") - pl.col("bin_left")
    density = (pl.col("count") / (pl.col("count").sum().over("style") * width)).fill_nan(0.0)
    return long.select(
        "style", "bin_left", "bin_right", "bin_center", density.alias("density")
    ).sort(
        pl.col("style").replace_strict(list(STYLES), range(3)),
        "bin_left",
    )


def pdf_support(pdf: pl.DataFrame, share: float = 1e-3) -> tuple[float, float] | None:
    """[lo, hi] of the bins whose density exceeds `share` of the table's peak (where the PDFs are
    worth drawing), or None when no bin does (an empty table)."""
    peak = pdf["density"].max()
    support = pdf.filter(pl.col("density") > share * (peak or 0.0))
    if support.is_empty():
        return None
    return float(support["bin_left"].min()), float(support["bin_right"].max())


def _mode(pdf: pl.DataFrame, name: str) -> pl.DataFrame:
    """Per style, the centre of the densest bin (the lowest on ties; null for a style with no
    tags)."""
    return (
        pdf.filter(pl.col("density") > 0)
        .group_by("style")
        .agg(
            pl.col("bin_center")
            .sort_by("density", descending=True, maintain_order=True)
            .first()
            .alias(name)
        )
    )


def _summary(tags: pl.LazyFrame) -> pl.LazyFrame:
    n_flags = pl.sum_horizontal(*[pl.col(f).cast(pl.Int32) for f in TAG_FLAGS.values()])
    rows = []
    for style, flag in TAG_FLAGS.items():
        tagged = pl.col(flag)
        rows.append(
            tags.select(
                style=pl.lit(style),
                n_tags=tagged.sum().cast(pl.Int64),
                share_of_rows=tagged.mean(),
                share_double_tagged=(tagged & (n_flags > 1)).sum() / tagged.sum(),
                share_braking=(tagged & (pl.col("ego_a") < 0)).sum() / tagged.sum(),
                share_accelerating=(tagged & (pl.col("ego_a") > 0)).sum() / tagged.sum(),
            )
        )
    return pl.concat(rows).with_columns(pl.col(pl.Float64).fill_nan(None))


def _counts_by_rule(tags: pl.LazyFrame) -> pl.LazyFrame:
    counts = tags.group_by("rule").agg(n_rows=pl.len().cast(pl.Int64))
    return (
        rule_table()
        .lazy()
        .select("rule", "tags")
        .join(counts, on="rule", how="left", maintain_order="left")
        .with_columns(pl.col("n_rows").fill_null(0))
        .with_columns(share_of_rows=pl.col("n_rows") / pl.col("n_rows").sum())
    )


def style_statistics(
    tags: pl.LazyFrame | pl.DataFrame,
    accel_bins: Sequence[float] = DEFAULT_ACCEL_BINS,
    headway_bins: Sequence[float] = DEFAULT_HEADWAY_BINS,
) -> StyleStats:
    """Tag counts, double tags, braking shares, acceleration / headway PDFs and their modes per
    style, and the rows per leaf, all computed in Polars in one collect."""
    frame = tags.lazy()
    summary, accel_pdf, headway_pdf, by_rule = pl.collect_all(
        [
            _summary(frame),
            _pdf(frame, "ego_a", _bin_edges(accel_bins, "accel_bins")),
            _pdf(frame, "headway", _bin_edges(headway_bins, "headway_bins")),
            _counts_by_rule(frame),
        ]
    )
    summary = summary.join(
        _mode(accel_pdf, "accel_mode"), on="style", how="left", maintain_order="left"
    ).join(_mode(headway_pdf, "headway_mode"), on="style", how="left", maintain_order="left")
    return StyleStats(summary, accel_pdf, headway_pdf, by_rule)


# --- filtering for the app --------------------------------------------------------------------
def filter_tags(
    tags: pl.LazyFrame | pl.DataFrame,
    recordings: Sequence[str] | None = None,
    vehicle_classes: Sequence[str] | None = None,
    speed_range: tuple[float, float] | None = None,
    labels: Sequence[str] | None = None,
    trace_styles: pl.LazyFrame | pl.DataFrame | None = None,
) -> pl.LazyFrame:
    """Rows of `tags` from the given recordings and follower classes, with ego_v [m/s] in the
    inclusive speed_range, and from traces whose label (in trace_styles) is one of `labels`.
    None keeps everything for that criterion."""
    frame = tags.lazy()
    if recordings is not None:
        frame = frame.filter(pl.col("recording_id").is_in(list(recordings)))
    if vehicle_classes is not None:
        frame = frame.filter(pl.col("vehicle_class").is_in(list(vehicle_classes)))
    if speed_range is not None:
        frame = frame.filter(pl.col("ego_v").is_between(*speed_range))
    if labels is not None:
        if trace_styles is None:
            raise OptionError(
                "labels",
                "filtering by trace label needs trace_styles",
                "pass trace_styles=label_traces(tags) or the run's trace_styles table",
            )
        wanted = trace_styles.lazy().filter(pl.col("label").is_in(list(labels))).select("trace_id")
        frame = frame.join(wanted, on="trace_id", how="semi")
    return frame
