"""`aa-viz ingest` (read a source, extract car-following traces into a run folder) and
`aa-viz info RUN` (print a run's manifest summary and table sizes)."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from aa_viz.commands._options import add_config_options, config_from_args
from aa_viz.config import FollowingConfig
from aa_viz.data.ingest import SOURCES, SourceOptions, counts_table, ingest, markdown_table
from aa_viz.runs import Run, stale_summary

# (option prefix, adapter module, config class) of the sources that take settings.
SOURCE_CONFIGS = (
    ("openacc", "data_adapters.openacc", "OpenACCConfig"),
    ("pairs", "data_adapters.pairs", "PairsSpec"),
    ("synthetic", "data_adapters.synthetic", "SyntheticConfig"),
)


def _source_classes() -> list[tuple[str, type]]:
    """The config classes of the adapters that are installed (an absent one adds no options)."""
    found = []
    for prefix, module, name in SOURCE_CONFIGS:
        try:
            found.append((prefix, getattr(importlib.import_module(module), name)))
        except (ImportError, AttributeError):
            continue
    return found


def _recordings(text: str) -> tuple[str, ...]:
    return tuple(part.strip().zfill(2) for part in text.split(",") if part.strip())


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "ingest",
        help="read a dataset and extract car-following traces into a run folder",
        description="Read highD, OpenACC, generic pair files, synthetic highD or the bundled "
        "sample; write following.parquet (+ tracks.parquet) and manifest.json into --out, and "
        "print how many vehicles, traces and rows each filter removed.",
    )
    p.add_argument(
        "--source",
        choices=SOURCES,
        default="sample",
        help="dataset kind [default: sample, the bundled OpenACC excerpt]",
    )
    p.add_argument("--path", type=Path, help="file or folder to read (highd: the data/ folder)")
    p.add_argument("--out", type=Path, help="run folder to write [default: runs/ingest-<time>]")
    p.add_argument(
        "--recordings",
        type=_recordings,
        help="highD/synthetic recording ids, comma-separated (e.g. 01,02) [default: all]",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_config_options(p, FollowingConfig)
    for prefix, cls in _source_classes():
        add_config_options(p, cls, prefix=prefix)
    p.set_defaults(func=run_ingest)

    info = subparsers.add_parser(
        "info",
        help="print a run folder's summary",
        description="Manifest steps, per-filter counts and table sizes.",
    )
    info.add_argument("run", type=Path, help="run folder (e.g. runs/NAME)")
    info.set_defaults(func=run_info)


def run_ingest(args: argparse.Namespace) -> int:
    configs = {
        prefix: config_from_args(cls, args, prefix=prefix)
        for prefix, cls in _source_classes()
        if prefix == args.source
    }
    options = SourceOptions(recordings=args.recordings, **configs)
    run = ingest(
        args.source,
        args.path,
        args.out,
        config_from_args(FollowingConfig, args),
        options,
        progress=not args.no_progress,
    )
    step = run.last_step("ingest") or {}
    print(counts_table(step.get("counts") or []))
    summary = step.get("summary", {})
    print(
        f"wrote {run.path / 'following.parquet'}: {summary.get('rows')} rows, "
        f"{summary.get('traces')} traces of {summary.get('followers')} followers"
    )
    moved = step.get("quarantined")
    if moved:
        print(
            f"moved what the previous data made ({', '.join(moved['entries'])}) to "
            f"{run.path / moved['folder']}/: it does not match the new data (delete it when done)"
        )
    return 0


def run_info(args: argparse.Namespace) -> int:
    print(describe(Run.open(args.run)))
    return 0


def describe(run: Run) -> str:
    """Created time, each manifest step (command, time, source, counts) and the tables' sizes."""
    manifest = run.manifest()
    lines = [f"run {run.path}", f"created {manifest.get('created', '?')}"]
    for step in manifest.get("steps", []):
        source = f" source={step['source']}" if "source" in step else ""
        lines.append(
            f"- {step.get('command')} at {step.get('time')}{source}"
            f" ({len(step.get('inputs') or {})} input files hashed)"
        )
        if step.get("command") == "ingest" and step.get("counts"):
            lines.append(counts_table(step["counts"]))
    lines.append("tables:")
    lines.append(markdown_table(run.table_sizes()))
    lines += stale_summary(run.stale(), run.path)
    return "\n".join(lines)
