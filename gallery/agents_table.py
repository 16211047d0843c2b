"""The inference table (Sec. IV-D): per controller and style, RMSE to the regressor after the
headway first reaches omega (mean and 95 % interval over seeds) beside the paper's 0.282 / 0.043 /
0.013 m/s^2.

Also avoidable violations, lambda, minimum headway, RMS jerk and spacing error."""

from __future__ import annotations

import sys
from pathlib import Path

from aa_viz.control.seed_summary import summary
from aa_viz.runs import Run
from gallery._script import run_script
from gallery._tables import write_table_artefact

NAME = "agents_table"


def make(run: Run) -> list[Path]:
    return [
        write_table_artefact(
            run, NAME, summary(run.read("eval_controllers", needed_by=f"table {NAME}"))
        )
    ]


if __name__ == "__main__":
    sys.exit(run_script(make))
