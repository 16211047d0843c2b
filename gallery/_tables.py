"""Writes a table artefact (CSV beside the figures) and joins the paper's values onto our rows,
so table scripts and the report show ours and the paper's side by side."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from aa_viz.runs import Run
from data_adapters.io import atomic_path


def write_table_artefact(run: Run, name: str, table: pl.DataFrame) -> Path:
    """Write `figures/<name>.csv` atomically."""
    target = run.subdir("figures") / f"{name}.csv"
    with atomic_path(target) as tmp:
        table.write_csv(tmp)
    return target


def _flatten(paper: dict, depth: int) -> list[tuple]:
    if depth == 1:
        return [(k, float(v)) for k, v in paper.items() if isinstance(v, (int, float))]
    return [
        (k, *rest)
        for k, sub in paper.items()
        if isinstance(sub, dict)
        for rest in _flatten(sub, depth - 1)
    ]


def with_paper(
    table: pl.DataFrame, paper: dict, key_cols: tuple[str, ...], name: str
) -> pl.DataFrame:
    """Left-join column `name`: the paper's value for each row's key (`paper` nested by
    key_cols)."""
    rows = _flatten(paper, len(key_cols))
    ref = pl.DataFrame(rows, schema=[*key_cols, name], orient="row").with_columns(
        pl.col(name).cast(pl.Float64)
    )
    return table.join(ref, on=list(key_cols), how="left")
