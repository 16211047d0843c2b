"""Fig. staticPlots: one held-out trace per style, the ego driven in closed loop (Eq. 12) by the DNN
regressor, IDM, IDM-MAE and Gipps against the human drive; headway and acceleration over time."""

from __future__ import annotations

import sys
from pathlib import Path

from aa_viz.runs import Run
from aa_viz.sinks import figures
from gallery._pick import trace_per_style
from gallery._script import run_script

NAME = "driver_predictions"
BASELINES = ("human", "dnn", "idm", "idm_mae", "gipps")


def make(run: Run) -> list[Path]:
    rollouts = run.read("rollouts", needed_by=f"figure {NAME}")
    return run.write_figure(
        figures.driver_predictions(rollouts, trace_per_style(rollouts, BASELINES)), NAME
    )


if __name__ == "__main__":
    sys.exit(run_script(make))
