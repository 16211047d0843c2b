"""A study's tables: `study.parquet`, one row per cell and test trace (the cell, its settings,
every metric `aa-viz evaluate` gives an agent, the lambda at the end of training and the Ray nodes
that ran it), and `study_summary.parquet`, per style, controller and setting the mean and 95 %
interval over seeds (aa_viz.control.seed_summary.summary: one evaluation, one summary)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import polars as pl

from aa_viz.control.agent_evaluation import EVAL_COLUMNS
from aa_viz.control.seed_summary import PER_SEED, SUMMARY_METRICS, summary
from aa_viz.studies.grid import Cell, format_value

STUDY, SUMMARY = "study.parquet", "study_summary.parquet"
RESULT = "result.parquet"
"""In a cell's folder: its rows of study.parquet, written last (a cell with one is finished)."""
STUDY_FIGURES = PER_SEED | {
    "final_lambda": pl.col("final_lambda").first(),
    "seconds": pl.col("seconds").first(),
}
"""Each seed's figures: evaluate's PER_SEED, lambda at the end of training and the cell's seconds
of training and evaluation."""
STUDY_INTERVALS = (*SUMMARY_METRICS, "final_lambda")
"""The figures the summary gives a 95 % interval over seeds for: after-recovery RMSE to the
regressor, avoidable violations, the selected model's lambda, RMS jerk and the final lambda."""
CELL_COLUMNS = {"cell": pl.String, "settings": pl.String}
RUN_COLUMNS = {
    "final_lambda": pl.Float64,
    "seconds": pl.Float64,
    "node_id": pl.String,
    "nodes": pl.List(pl.String),
}
"""study.parquet: CELL_COLUMNS (the cell key; its settings as one label, "base" for none), one
column per grid setting (its value), EVAL_COLUMNS, then RUN_COLUMNS: lambda at the last training
episode, seconds of training and evaluation inside the workers, the Ray node of the cell's last
segment (its evaluation) and every node that ran one of its segments."""


def _setting(value: Any) -> Any:
    return format_value(value) if isinstance(value, tuple) else value


def final_lambda(metrics: bytes) -> float:
    """lambda at the last training episode, from a cell's training_metrics.parquet bytes."""
    rows = pl.read_parquet(io.BytesIO(metrics)).filter(pl.col("kind") == "train")
    return float(rows["lambda"][-1])


def cell_result(
    cell: Cell, scores: pl.DataFrame, lam: float, seconds: float, nodes: list[str]
) -> pl.DataFrame:
    """A finished cell's rows of study.parquet, from its EVAL_COLUMNS rows `scores`."""
    names = [name for name, _ in cell.settings]
    return scores.with_columns(
        pl.lit(cell.key).alias("cell"),
        pl.lit(cell.label).alias("settings"),
        *(pl.lit(_setting(value)).alias(name) for name, value in cell.settings),
        pl.lit(lam, pl.Float64).alias("final_lambda"),
        pl.lit(seconds, pl.Float64).alias("seconds"),
        pl.lit(nodes[-1] if nodes else "", pl.String).alias("node_id"),
        pl.Series("nodes", [sorted(set(nodes))] * scores.height, pl.List(pl.String)),
    ).select(*CELL_COLUMNS, *names, *EVAL_COLUMNS, *RUN_COLUMNS)


def study_table(results: list[Path]) -> pl.DataFrame:
    """study.parquet from the cells' result files (in the order given)."""
    return pl.concat([pl.read_parquet(path) for path in results], how="vertical")


def study_summary(table: pl.DataFrame, names: tuple[str, ...]) -> pl.DataFrame:
    """study_summary.parquet: per controller, style, settings label and grid setting (`names`),
    the mean over seeds of every STUDY_FIGURES figure and the 95 % interval half-width (`*_ci`)
    of STUDY_INTERVALS."""
    return summary(
        table, keys=("settings", *names), figures=STUDY_FIGURES, intervals=STUDY_INTERVALS
    )


def setting_names(table: pl.DataFrame) -> tuple[str, ...]:
    """The grid settings of a study.parquet or study_summary.parquet table: its columns between
    `settings` and `controller` (study) or after `style` and `settings` (summary)."""
    columns = table.columns
    if columns[:2] == list(CELL_COLUMNS):
        return tuple(columns[2 : columns.index("controller")])
    return tuple(columns[3 : columns.index("seeds")])
