"""A run folder's summary for `aa-viz info`: its manifest steps and the size of every table in it,
as plain text."""

from __future__ import annotations

import polars as pl

from aa_viz.ingest import counts_table, markdown_table
from aa_viz.runs import Run


def table_sizes(run: Run) -> pl.DataFrame:
    """One row per Parquet table in the run: table, rows, traces (distinct trace_id, or null)."""
    rows = []
    for path in sorted(run.path.glob("*.parquet")):
        frame = pl.scan_parquet(path)
        has_trace = "trace_id" in frame.collect_schema().names()
        sizes = frame.select(
            rows=pl.len(), traces=pl.col("trace_id").n_unique() if has_trace else pl.lit(None),
        ).collect()
        rows.append({"table": path.stem, "rows": sizes["rows"][0], "traces": sizes["traces"][0]})
    return pl.DataFrame(rows, schema={"table": pl.String, "rows": pl.Int64, "traces": pl.Int64})


def describe(run: Run) -> str:
    """Created time, each manifest step (command, time, source, counts) and the tables' sizes."""
    manifest = run.manifest()
    lines = [f"run {run.path}", f"created {manifest.get('created', '?')}"]
    for step in manifest.get("steps", []):
        source = f" source={step['source']}" if "source" in step else ""
        lines.append(f"- {step.get('command')} at {step.get('time')}{source}"
                     f" ({len(step.get('inputs') or {})} input files hashed)")
        if step.get("command") == "ingest" and step.get("counts"):
            lines.append(counts_table(step["counts"]))
    lines.append("tables:")
    lines.append(markdown_table(table_sizes(run)))
    return "\n".join(lines)
