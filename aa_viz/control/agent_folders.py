"""Where a run's agents live: one folder per style and agent kind (C-DRL, Ego_DRL) under
`<run>/agents/`, with its checkpoint, best model and training metrics."""

from __future__ import annotations

from pathlib import Path

from aa_viz.runs import Run

AGENTS = {"cdrl": True, "ego_drl": False}
"""Agent kinds and whether they are constrained: C-DRL (SAC-Lagrangian) and Ego_DRL (lambda = 0)."""


def agent_folder(run: Run, style: str, controller: str) -> Path:
    """`<run>/agents/<style>/<controller>/`: checkpoint.*, best.*, training_metrics.parquet."""
    return run.path / "agents" / style / controller
