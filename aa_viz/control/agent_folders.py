"""Where a run's agents live: one folder per style, agent kind (C-DRL, Ego_DRL) and seed under
`<run>/agents/`, with its checkpoint, best model and training metrics."""

from __future__ import annotations

from pathlib import Path

from aa_viz.runs import Run

AGENTS = {"cdrl": True, "ego_drl": False}
"""Agent kinds and whether they are constrained: C-DRL (SAC-Lagrangian) and Ego_DRL (lambda = 0)."""


def agent_folder(run: Run, style: str, controller: str, seed: int = 0) -> Path:
    """`<run>/agents/<style>/<controller>/seed_<seed>/`: checkpoint.*, best.*,
    training_metrics.parquet."""
    return run.path / "agents" / style / controller / f"seed_{seed}"


def trained_seeds(run: Run, style: str, controller: str) -> list[int]:
    """The seeds of `controller` agents of `style` that have a folder in the run, ascending."""
    parent = run.path / "agents" / style / controller
    names = [p.name for p in parent.glob("seed_*") if p.is_dir()] if parent.is_dir() else []
    return sorted(int(n[5:]) for n in names if n[5:].isdigit())
