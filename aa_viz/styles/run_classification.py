"""The classify step of a run folder: tag its following table, label its traces, write tags,
trace_styles and style_summary, and record the step in the manifest."""

from __future__ import annotations

import polars as pl

from aa_viz.config import StylesConfig, TraceLabelConfig
from aa_viz.runs import Run
from aa_viz.styles.classify import check_inputs, classify, label_traces
from aa_viz.styles.statistics import StyleStats, style_statistics
from data_adapters.schema import require_columns


def classify_run(
    run: Run,
    cfg: StylesConfig = StylesConfig(),
    label_cfg: TraceLabelConfig = TraceLabelConfig(),
) -> StyleStats:
    """Classify the run's `following`: write tags, trace_styles and style_summary, record the step
    in the manifest, and return the statistics. Every input (the manifest, following and its
    columns and values) is checked before the first table is written."""
    run.manifest()  # a broken manifest.json fails here, before any table is written
    following = run.scan("following", needed_by="aa-viz classify")
    source = str(run.table_path("following"))
    n_rows = check_inputs(following, source)
    require_columns(following.collect_schema(), {"trace_id": pl.String}, source)
    run.write_table("tags", classify(following, cfg))
    tags = run.scan("tags")
    trace_styles = label_traces(tags, label_cfg)
    run.write_table("trace_styles", trace_styles)
    stats = style_statistics(tags)
    run.write_table("style_summary", stats.summary)
    run.record_step(
        "classify",
        config={"styles": cfg, "labels": label_cfg},
        inputs=[run.table_path("following")],
        counts={
            "rows": n_rows,
            "tags": dict(zip(stats.summary["style"], stats.summary["n_tags"], strict=True)),
            "traces": trace_styles.height,
            "labels": dict(trace_styles["label"].fill_null("none").value_counts().iter_rows()),
        },
        outputs=["tags.parquet", "trace_styles.parquet", "style_summary.parquet"],
    )
    return stats
