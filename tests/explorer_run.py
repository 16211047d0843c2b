"""A hand-made tiny tagged run folder (tags, trace_styles, manifest) for the explorer's tests:
three traces in two recordings, every value chosen so the tests can compute results by hand."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from aa_viz.runs import Run
from data_adapters.schema import FOLLOWING, TAG_COLUMNS, TRACE_STYLES, conform

ATTRIBUTION = "Tiny hand-made test data, CC0. Please cite nobody."

# trace_id, recording, vehicle class, then per step: ego_v [m/s], ego_a [m/s^2], headway [s],
# tags "A" aggressive / "N" normal / "C" conservative (an action may carry two).
TRACES = (
    (
        "tiny:01:1:0",
        "01",
        "car",
        [
            (20.0, 0.25, 0.85, "A"),
            (20.0, 0.25, 0.95, "A"),
            (21.0, -0.05, 1.05, "AN"),
            (21.0, 0.15, 1.25, "N"),
        ],
    ),
    (
        "tiny:01:2:0",
        "01",
        "truck",
        [
            (10.0, -0.25, 1.85, "C"),
            (10.0, -0.35, 1.95, "C"),
            (11.0, 0.05, 2.05, "N"),
        ],
    ),
    (
        "tiny:02:3:0",
        "02",
        "car",
        [
            (30.0, 0.05, 1.35, "N"),
            (30.0, -0.05, 1.45, "N"),
            (31.0, -0.25, 1.85, "C"),
        ],
    ),
)
LABELS = {"tiny:01:1:0": "aggressive", "tiny:01:2:0": "conservative", "tiny:02:3:0": "normal"}
DT = 0.08


def tags_frame() -> pl.DataFrame:
    """The tiny `tags` table (FOLLOWING + TAG_COLUMNS schema), 10 rows."""
    rows = []
    for trace_id, recording, vclass, steps in TRACES:
        for step, (v, a, headway, tags) in enumerate(steps):
            gap = headway * v
            rows.append(
                {
                    "recording_id": recording,
                    "trace_id": trace_id,
                    "follower_id": 1,
                    "leader_id": 2,
                    "step": step,
                    "t": step * DT,
                    "ego_x": 0.0,
                    "ego_v": v,
                    "ego_a": a,
                    "ego_length": 4.5,
                    "lead_x": gap + 4.5,
                    "lead_v": v + 0.5,
                    "lead_a": 0.1,
                    "lead_length": 4.5,
                    "gap": gap,
                    "headway": headway,
                    "rel_v": 0.5,
                    "lead_a_lag1": 0.1,
                    "lead_a_lag2": 0.1,
                    "lead_v_lag1": v + 0.5,
                    "lead_v_lag2": v + 0.5,
                    "vehicle_class": vclass,
                    "is_aggressive": "A" in tags,
                    "is_normal": "N" in tags,
                    "is_conservative": "C" in tags,
                    "rule": f"leaf-{tags}",
                }
            )
    return conform(pl.DataFrame(rows).lazy(), {**FOLLOWING, **TAG_COLUMNS}).collect()


def trace_styles_frame(tags: pl.DataFrame) -> pl.DataFrame:
    """Shares of each tag per trace and the fixed LABELS."""
    shares = tags.group_by("trace_id").agg(
        n_steps=pl.len(),
        share_aggressive=pl.col("is_aggressive").mean(),
        share_normal=pl.col("is_normal").mean(),
        share_conservative=pl.col("is_conservative").mean(),
    )
    labelled = shares.with_columns(label=pl.col("trace_id").replace_strict(LABELS))
    return conform(labelled.lazy(), TRACE_STYLES).sort("trace_id").collect()


def write_tiny_run(path: str | Path) -> Path:
    """Write the tiny run folder at `path` and return it."""
    run = Run.create(path)
    tags = tags_frame()
    run.write_table("following", tags.select(list(FOLLOWING)))
    run.write_table("tags", tags)
    run.write_table("trace_styles", trace_styles_frame(tags))
    run.record_step(
        "ingest",
        config={"source": "tiny"},
        counts={"raw pairs": 40, "min duration": 20, "lane changes": 10},
        extra={"source": "tiny", "attribution": ATTRIBUTION},
    )
    return run.path
