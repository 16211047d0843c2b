"""The closed-loop metrics table: per style and controller, spacing / speed / headway RMSE against
the human drive, minimum headway, collisions and RMS jerk along the held-out traces."""

from __future__ import annotations

import sys
from pathlib import Path

from aa_viz.runs import Run
from gallery._script import run_script
from gallery._tables import write_table_artefact

NAME = "closed_loop_table"


def make(run: Run) -> list[Path]:
    return [
        write_table_artefact(
            run, NAME, run.read("eval_closed_loop_summary", needed_by=f"table {NAME}")
        )
    ]


if __name__ == "__main__":
    sys.exit(run_script(make))
