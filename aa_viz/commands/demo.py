"""`aa-viz demo [--out DIR]`: the whole pipeline on the bundled sample (or --source/--path) into one
run folder, then a table of every artefact with how to open it, and the wall time of each step."""

from __future__ import annotations

import argparse
from pathlib import Path

from aa_viz.commands._options import add_config_options, config_from_args
from aa_viz.errors import RunFileError
from aa_viz.pipeline import PipelineConfig, PipelineResult, run_pipeline
from gallery.build_report import build

DEFAULT_OUT = Path("runs") / "demo"


def artefacts(result: PipelineResult) -> list[tuple[str, str]]:
    """(artefact, how to open it) for everything the pipeline left in its run folder."""
    run = result.run.path
    rows = [
        (f"{run}/*.parquet", f"aa-viz info {run}  (tables; or polars.read_parquet)"),
        (f"{run}/models/", "DNN regressors (safetensors + JSON), IDM-MAE and Gipps (JSON)"),
        (
            f"{run}/agents/",
            "C-DRL and Ego_DRL checkpoints; resume with aa-viz train-agents RUN --resume",
        ),
        ("style explorer", f"aa-viz app {run}"),
        ("3D replay", f"aa-viz replay {run}"),
    ]
    rows += [(str(path), f"rerun {path}") for path in sorted((run / "recordings").glob("*.rrd"))]
    report = run / "report.html"
    rows.append((str(report), "open in a browser") if report.is_file() else ("report", "not built"))
    return rows


def format_summary(result: PipelineResult) -> str:
    """The per-step times, the artefact table and the total wall time."""
    width = max(len(s.name) for s in result.steps)
    lines = ["step times:"]
    lines += [f"  {s.name:<{width}}  {s.seconds:7.1f} s  {s.status}" for s in result.steps]
    rows = artefacts(result)
    first = max(len(a) for a, _ in rows)
    lines += ["artefacts:"] + [f"  {a:<{first}}  {how}" for a, how in rows]
    lines.append(f"total wall time: {result.seconds:.1f} s ({result.seconds / 60:.1f} min)")
    return "\n".join(lines)


def run_demo(args: argparse.Namespace) -> int:
    cfg = config_from_args(PipelineConfig, args)
    if args.out.exists() and not args.out.is_dir():
        raise RunFileError(
            f"--out {args.out}", "is a file, not a folder", "give a new folder or a demo's folder"
        )
    result = run_pipeline(args.out, cfg, report=build, resume=args.resume, progress=not args.quiet)
    print(format_summary(result))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="run the whole pipeline end to end (ingest ... report) into one run folder",
        description="Ingest, classify, fit IDM-MAE/Gipps, train the regressors and the agents, "
        "evaluate, record .rrd files and build report.html into --out; print every artefact and "
        "how to open it. An earlier demo's folder is replaced unless --resume (refused while it "
        "holds studies from aa-viz study).",
    )
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"run folder [default: {DEFAULT_OUT}]"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the steps an interrupted demo finished in --out; agents continue from "
        "checkpoints",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines or bars")
    add_config_options(parser, PipelineConfig)
    parser.set_defaults(func=run_demo)
