"""Figs. aggDriver, nrmlDriver, consDriver: per style, the C-DRL agent on one held-out trace.

Headway with the 1 s constraint, acceleration of agent vs regressor vs human, and the
human-similarity reward, with Ego_DRL beside it where it was trained."""

from __future__ import annotations

import sys
from pathlib import Path

import polars as pl

from aa_viz.runs import Run
from aa_viz.sinks import figures
from gallery._pick import trace_per_style
from gallery._script import run_script

NAME = "inference"
FIGURE_NAMES = {
    "aggressive": "inference_aggressive",
    "normal": "inference_normal",
    "conservative": "inference_conservative",
}


def make(run: Run) -> list[Path]:
    rollouts = run.read("rollouts", needed_by=f"figure {NAME}")
    agents = rollouts.filter(pl.col("controller") == "cdrl")
    traces = trace_per_style(
        rollouts.filter(pl.col("trace_id").is_in(agents["trace_id"].unique().to_list())),
        ("human", "cdrl"),
    )
    paths = []
    for style_name, trace_id in traces.items():
        paths += run.write_figure(
            figures.inference(rollouts, style_name, trace_id), FIGURE_NAMES[style_name]
        )
    return paths


if __name__ == "__main__":
    sys.exit(run_script(make))
