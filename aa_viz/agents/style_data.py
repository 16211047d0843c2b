"""A style's traces and regressor from a run folder, for training and evaluating its agents: the
traces labelled with the style in each split (paper Sec. IV-D), with a documented fallback."""

from __future__ import annotations

import polars as pl
from torch import nn

from aa_viz.runs import Run
from aa_viz.traces import TraceBatch, batch_traces

MIN_TRACES = {"train": 3, "val": 1, "test": 1}
"""Fewest traces per split an agent uses. When fewer traces of a split carry the style's label, the
split's traces with the largest share of that style's tags fill up to this number (never a crash)."""


def style_trace_ids(run: Run, style: str, needed_by: str = "aa-viz train-agents") -> dict[str, list[str]]:
    """Trace ids per split ("train", "val", "test") for `style`: its labelled traces, sorted by share
    (largest first), topped up by the largest shares when a split has fewer than MIN_TRACES."""
    splits = run.read("splits", needed_by).select("trace_id", "split")
    styles = run.read("trace_styles", needed_by).select("trace_id", "label", pl.col(f"share_{style}").alias("share"))
    table = splits.join(styles, on="trace_id", how="inner").with_columns(mine=pl.col("label") == style)
    ranked = table.sort(["split", "mine", "share", "trace_id"], descending=[False, True, True, False], nulls_last=True)
    counts = ranked.group_by("split").agg(pl.col("mine").fill_null(False).sum().alias("n_mine"))
    picked = ranked.join(counts, on="split").with_columns(rank=pl.int_range(pl.len()).over("split")).filter(
        pl.col("rank") < pl.max_horizontal(pl.col("n_mine"), pl.col("split").replace_strict(MIN_TRACES, default=1))
    )
    return {split: picked.filter(pl.col("split") == split)["trace_id"].to_list() for split in MIN_TRACES}


def style_batches(run: Run, style: str, needed_by: str = "aa-viz train-agents") -> dict[str, TraceBatch]:
    """The style's traces per split as padded batches (see style_trace_ids)."""
    following = run.scan("following", needed_by)
    return {split: batch_traces(following, ids) for split, ids in style_trace_ids(run, style, needed_by).items()}


def load_regressor(run: Run, style: str) -> nn.Module:
    """The style's DNN regressor `<run>/models/dnn_<style>.safetensors` (written by train-regressors)."""
    from aa_viz.models.regressor import Regressor

    return Regressor.load(run.path / "models" / f"dnn_{style}.safetensors")
