"""Fig. learning: the C-DRL agents' evaluation return and the weights lambda (cost) and 1 - lambda
(reward) per style over training episodes, from each agent's training_metrics.parquet."""

from __future__ import annotations

import sys
from pathlib import Path

import polars as pl

from aa_viz.control.pool import all_metrics
from aa_viz.errors import RunError
from aa_viz.runs import Run
from aa_viz.sinks import figures
from gallery._script import run_script

NAME = "training_curves"


def evaluations(run: Run) -> pl.DataFrame:
    """The evaluation rows of the constrained (cdrl) agents."""
    metrics = all_metrics(run)
    if metrics.height == 0:
        raise RunError(
            str(run.path / "agents"),
            "holds no training metrics",
            "run `aa-viz train-agents RUN` first",
        )
    return metrics.filter((pl.col("kind") == "eval") & (pl.col("controller") == "cdrl"))


def make(run: Run) -> list[Path]:
    return run.write_figure(figures.training_curves(evaluations(run)), NAME)


if __name__ == "__main__":
    sys.exit(run_script(make))
