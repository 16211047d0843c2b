"""The constrained agents' targets on this run, met or not: no avoidable violation in any seed, an
after-recovery RMSE no worse than the shielded DNN's, lambda as in the paper's Fig. learning, and
Ego_DRL still violating (aa_viz.control.agent_evaluation.targets)."""

from __future__ import annotations

import sys
from pathlib import Path

from aa_viz.control.seed_summary import targets
from aa_viz.runs import Run
from gallery._script import run_script
from gallery._tables import write_table_artefact

NAME = "agents_targets"


def make(run: Run) -> list[Path]:
    table = targets(run.read("eval_controllers", needed_by=f"table {NAME}"))
    return [write_table_artefact(run, NAME, table)]


if __name__ == "__main__":
    sys.exit(run_script(make))
