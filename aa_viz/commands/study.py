"""`aa-viz study RUN`: a grid of agent trainings (styles x controllers x seeds x settings) as
independent, resumable cells on Ray, on this machine or on a cluster (`--address`), into
RUN/studies/NAME/ with study.parquet and study_summary.parquet."""

from __future__ import annotations

import argparse

import polars as pl

from aa_viz.commands.agents import (
    add_agent_config_options,
    add_profile_option,
    agent_configs_from_args,
    check_agent_inputs,
)
from aa_viz.runs import Run
from aa_viz.studies.grid import ALIASES, cells, parse_grid, parse_styles
from aa_viz.studies.runner import Session, StudyOptions, run_study
from aa_viz.studies.tables import setting_names


def default_name(grid: dict[str, tuple]) -> str:
    """The study's name when --name is not given: its grid's settings joined by +, or `seeds`."""
    return "+".join(sorted(grid)) or "seeds"


def started(session: Session, address: str | None) -> None:
    where = f"the Ray cluster at {address}" if address else "Ray on this machine"
    print(f"{where}: {session.cpus} CPUs, {session.gpus} GPUs", flush=True)
    if session.dashboard:
        print(f"Ray dashboard: http://{session.dashboard}", flush=True)


def summary_lines(summary: pl.DataFrame) -> list[str]:
    """One line per style, controller and setting: the headline figures with their intervals."""
    if summary.is_empty():
        return []
    lines = []
    for row in summary.iter_rows(named=True):
        ci = row["rmse_to_regressor_after_ci"]
        pm = f" ± {ci:.3f}" if ci is not None else ""
        lines.append(
            f"{row['controller']:8} {row['style']:13} {row['settings']:36} seeds {row['seeds']}  "
            f"RMSE after recovery {row['rmse_to_regressor_after']:.3f}{pm} m/s^2  "
            f"avoidable violations {row['avoidable_violations']:.1f}  "
            f"final λ {row['final_lambda']:.3f}"
        )
    return lines


def run_study_command(args: argparse.Namespace) -> int:
    run = Run.open(args.run)
    base = agent_configs_from_args(args)
    train = base[2]
    grid = parse_grid(args.grid or [])
    study_cells = cells(
        parse_styles(args.styles),
        train.ego_drl_styles,
        [train.seed + i for i in range(train.seeds)],
        grid,
    )
    check_agent_inputs(run, "aa-viz study", args.force)
    options = StudyOptions(
        name=args.name or default_name(grid),
        address=args.address,
        workers=train.workers,
        device=train.device,
        resume=args.resume,
        progress=not args.quiet,
    )
    result = run_study(
        run,
        study_cells,
        base,
        options,
        profile=args.profile,
        on_start=lambda session: started(session, args.address),
    )
    print("\n".join(summary_lines(result.summary)))
    kept = len(study_cells) - result.trained
    print(
        f"wrote {result.folder / 'study.parquet'} and study_summary.parquet "
        f"({len(study_cells)} cells: {result.trained} trained, {kept} kept; settings "
        f"{', '.join(setting_names(result.summary)) or 'none'})"
    )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "study",
        help="a grid of agent trainings (styles x seeds x settings) on Ray, here or on a cluster",
        description="Train and evaluate one agent per cell (style, controller, seed, settings) as "
        "independent, resumable Ray tasks, on this machine (default) or on the Ray cluster at "
        "--address, into RUN/studies/NAME/<cell>/ (checkpoint, best model, metrics, evaluation "
        "on the test traces), with RUN/studies/NAME/study.parquet (one row per cell and test "
        "trace) and study_summary.parquet (mean and 95 %% interval over seeds per style, "
        "controller and setting). Needs what train-agents needs.",
    )
    parser.add_argument("run", metavar="RUN", help="run folder (as for aa-viz train-agents)")
    parser.add_argument(
        "--styles", default="all", help="all, or a comma-separated subset of the styles"
    )
    parser.add_argument(
        "--grid",
        action="append",
        metavar="NAME=V1,V2",
        help="a setting and its values (repeatable; every combination is a cell): any field of "
        "SACConfig, EnvConfig or AgentTrainingConfig below but the seeds, workers, Ego_DRL styles, "
        f"threads and device ({', '.join(f'{k} for {v}' for k, v in ALIASES.items())}); networks "
        "as widths joined by x, e.g. actor_hidden=64x64x64,128x256x128",
    )
    add_profile_option(parser)
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="join the Ray cluster at ADDR (host:port of `ray start --head`); default: start Ray "
        "on this machine, one CPU per cell",
    )
    parser.add_argument(
        "--name", help="the study's folder under RUN/studies/ (default: its grid's settings)"
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue unfinished cells from their checkpoints"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_agent_config_options(parser)
    parser.set_defaults(func=run_study_command)
