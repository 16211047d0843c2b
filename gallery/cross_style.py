"""The cross-style matrix: each style's DNN regressor driving each style's held-out traces; the
headway RMSE against the human drive shows that the wrong style diverges (paper Sec. IV-C)."""

from __future__ import annotations

import sys
from pathlib import Path

from aa_viz.runs import Run
from aa_viz.sinks import figures
from gallery._script import run_script
from gallery._tables import write_table_artefact

NAME = "cross_style"


def make(run: Run) -> list[Path]:
    cross = run.read("eval_cross_style", needed_by=f"figure {NAME}")
    return [
        write_table_artefact(run, NAME, cross),
        *run.write_figure(figures.cross_style_matrix(cross, "headway_rmse"), NAME),
    ]


if __name__ == "__main__":
    sys.exit(run_script(make))
