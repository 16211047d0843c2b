"""Shared plumbing of every Rerun recording aa-viz writes: the stable application and recording ids,
an atomically written .rrd stream, and whole-series senders built on `send_columns`."""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import polars as pl
import rerun as rr
import rerun.blueprint as rrb

from aa_viz.sinks.palette import hex_to_rgb
from data_adapters.io import atomic_path

APPLICATION_ID = "aa-viz"
"""application id of every recording aa-viz writes (the Rerun viewer groups them under it)."""

ID_NAMESPACE = uuid.UUID("5d1f7a52-2a9e-4c41-9b0c-7e6f3a1d2c88")
"""namespace of `recording_id`: ids are uuid5(ID_NAMESPACE, parts joined by newlines)."""


def recording_id(*parts: str) -> str:
    """A recording id that depends only on `parts` (e.g. run folder, kind, trace ids), so recording
    the same content again gives the same id and the viewer replaces rather than duplicates it."""
    return str(uuid.uuid5(ID_NAMESPACE, "\n".join(parts)))


def entity_part(name: str) -> str:
    """`name` (a trace id like "highd:01:0123:0") escaped as one entity path part."""
    return rr.escape_entity_path_part(name)


@contextlib.contextmanager
def rrd_stream(
    path: Path, rec_id: str, blueprint: rrb.Blueprint, name: str
) -> Iterator[rr.RecordingStream]:
    """A recording stream that writes `path` with `blueprint` as its default; the file appears only
    once everything is flushed (temp file, then rename), never half-written."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=rec_id)
    with atomic_path(path) as tmp:
        rec.save(tmp, default_blueprint=blueprint)
        try:
            rec.send_recording_name(name)
            yield rec
        finally:
            rec.flush()
            rec.disconnect()


def time_columns(frame: pl.DataFrame, sequence: str) -> list[rr.TimeColumn]:
    """The two timelines of a series: `sequence` (ints from column `frame`) and `time` (from `t`
    [s])."""
    return [
        rr.TimeColumn(sequence, sequence=frame["frame"].to_numpy()),
        rr.TimeColumn("time", duration=frame["t"].to_numpy()),
    ]


def send_scalars(
    rec: rr.RecordingStream, entity: str, frame: pl.DataFrame, sequence: str, color: str, name: str
) -> int:
    """Send the non-null `value`s of `frame` (frame, t, value) as one Scalars series with a static
    line style; return the number of rows sent."""
    rows = frame.drop_nulls("value")
    if rows.height == 0:
        return 0
    rec.log(entity, rr.SeriesLines(colors=[hex_to_rgb(color)], names=[name]), static=True)
    rec.send_columns(
        entity,
        indexes=time_columns(rows, sequence),
        columns=rr.Scalars.columns(scalars=rows["value"].to_numpy()),
    )
    return rows.height


def send_boxes(
    rec: rr.RecordingStream,
    entity: str,
    boxes: pl.DataFrame,
    sequence: str,
    colors: np.ndarray | None = None,
    labels: list[str] | None = None,
) -> None:
    """Send boxes (frame, t, x, y, length, width; sorted by frame) as one Boxes2D column,
    partitioned so each frame holds its boxes. `colors` [n, 3] and `labels` [n] are per box when
    given."""
    per_frame = boxes.group_by("frame", maintain_order=True).agg(
        pl.col("t").first(), pl.len().alias("n")
    )
    centers = boxes.select("x", "y").to_numpy()
    half = boxes.select(pl.col("length") / 2, pl.col("width") / 2).to_numpy()
    columns = rr.Boxes2D.columns(centers=centers, half_sizes=half, colors=colors, labels=labels)
    rec.send_columns(
        entity,
        indexes=time_columns(per_frame, sequence),
        columns=columns.partition(per_frame["n"].to_numpy()),
    )


def log_lanes(rec: rr.RecordingStream, entity: str, lanes: pl.DataFrame) -> None:
    """Lane lines (y, x_min, x_max) as static grey line strips."""
    ys, x0, x1 = (lanes[c].to_numpy() for c in ("y", "x_min", "x_max"))
    strips = np.stack([np.stack([x0, ys], axis=1), np.stack([x1, ys], axis=1)], axis=1)
    rec.log(
        entity, rr.LineStrips2D(strips, colors=[hex_to_rgb("#BBBBBB")], radii=[0.05]), static=True
    )


def markdown(rec: rr.RecordingStream, entity: str, text: str) -> None:
    """A static Markdown document."""
    rec.log(entity, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
