"""The report's adaptive autopilot section: the online style identifiers on the held-out traces
(eval_identification), the adaptive controller beside the oracle (the C-DRL agent of each trace's
true style) from eval_controllers, and every controller on the run's cut-ins (eval_cut_ins)."""

from __future__ import annotations

import sys
from pathlib import Path

import polars as pl

from aa_viz.control.adaptive import ADAPTIVE
from aa_viz.control.cut_in_evaluation import cut_in_summary
from aa_viz.control.seed_summary import summary
from aa_viz.runs import Run
from gallery._script import run_script
from gallery._tables import write_table_artefact

NAME = "adaptive_table"
ORACLE_COLUMNS = ("controller", "style", "seeds", "rmse_to_regressor_after", "avoidable_violations")


def make(run: Run) -> list[Path]:
    needed = f"table {NAME}"
    paths = [
        write_table_artefact(
            run, "identification", run.read("eval_identification", needed_by=needed)
        )
    ]
    rows = summary(run.read("eval_controllers", needed_by=needed))
    oracle = rows.filter(pl.col("controller").is_in(["cdrl", ADAPTIVE])).select(ORACLE_COLUMNS)
    paths.append(
        write_table_artefact(run, "adaptive_vs_oracle", oracle.sort("style", "controller"))
    )
    if run.has("eval_cut_ins"):
        cut_ins = run.read("eval_cut_ins")
        if cut_ins.height:
            paths.append(write_table_artefact(run, "cut_ins", cut_in_summary(cut_ins)))
    return paths


if __name__ == "__main__":
    sys.exit(run_script(make))
