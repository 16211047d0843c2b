"""`aa-viz train-agents RUN`: train one SAC-Lagrangian (C-DRL) agent per style and the
unconstrained Ego_DRL baseline (paper Sec. III-C, IV-D).

Training resumes from checkpoints; the curves go to training_metrics.parquet."""

from __future__ import annotations

import argparse
import functools

import polars as pl

from aa_viz.commands._options import add_config_options, add_force_option, config_from_args
from aa_viz.commands.models import LABEL_COLUMNS, SPLIT_COLUMNS, TRACE_COLUMNS
from aa_viz.config import AGENT_PROFILES, STYLES, AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.control.pool import train_agents
from aa_viz.runs import Run
from aa_viz.sinks.training_recording import training_recorder


def final_line(metrics: pl.DataFrame, style: str, controller: str) -> str:
    evals = metrics.filter(pl.col("kind") == "eval")
    if evals.is_empty():
        return f"{controller:8} {style:13} no evaluation"
    last = evals.row(-1, named=True)
    return (
        f"{controller:8} {style:13} episodes {last['episode']:5d}  "
        f"eval return {last['return']:8.2f}  "
        f"violation rate {last['violation_rate']:.3f}  lambda {last['lambda']:.3f}  "
        f"RMSE to regressor {last['rmse_to_regressor']:.3f} m/s^2"
    )


AgentConfigs = tuple[SACConfig, EnvConfig, AgentTrainingConfig]


def agent_configs_from_args(args: argparse.Namespace) -> AgentConfigs:
    """The --profile preset changed by the config options given (train-agents and study)."""
    sac_base, env_base, train_base = AGENT_PROFILES[args.profile]
    return (
        config_from_args(SACConfig, args, base=sac_base),
        config_from_args(EnvConfig, args, base=env_base),
        config_from_args(AgentTrainingConfig, args, base=train_base),
    )


def check_agent_inputs(run: Run, command: str, force: bool) -> None:
    """What training agents reads from RUN is there and up to date (train-agents and study)."""
    run.check(
        command,
        {"following": TRACE_COLUMNS, "splits": SPLIT_COLUMNS, "trace_styles": LABEL_COLUMNS},
        folders=("models/dnn_*",),
        force=force,
    )


def run_train_agents(args: argparse.Namespace) -> int:
    run = Run.open(args.run)
    sac_cfg, env_cfg, train_cfg = agent_configs_from_args(args)
    check_agent_inputs(run, "aa-viz train-agents", args.force)

    recorder_for = None
    if args.record or args.connect:
        recorder_for = functools.partial(
            training_recorder, run, record=args.record, connect=args.url if args.connect else None
        )
    train_agents(
        run,
        args.style or list(STYLES),
        sac_cfg,
        env_cfg,
        train_cfg,
        profile=args.profile,
        resume=args.resume,
        progress=not args.quiet,
        recorder_for=recorder_for,
        on_done=lambda style, controller, metrics: print(
            final_line(metrics, style, controller), flush=True
        ),
    )
    print(
        f"wrote {run.table_path('training_metrics')} and "
        f"{run.path / 'agents'}/<style>/<controller>/"
    )
    return 0


def add_profile_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--profile",
        choices=sorted(AGENT_PROFILES),
        default="quick",
        help="preset of the settings below: quick (minutes, the demo) or paper (Table III as is)",
    )


def add_agent_config_options(parser: argparse.ArgumentParser) -> None:
    """--force and one option per field of the three agent configs (train-agents and study)."""
    add_force_option(parser)
    for config in (SACConfig, EnvConfig, AgentTrainingConfig):
        add_config_options(parser, config)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train-agents",
        help="train SAC-Lagrangian agents per style and the Ego_DRL baseline (Sec. III-C)",
        description="Train one C-DRL (SAC-Lagrangian) agent per style on the style's train "
        "traces of RUN, evaluating on its val traces every eval_every episodes and keeping the "
        "best model; Ego_DRL (lambda = 0) for the styles in --ego-drl-styles. Needs following, "
        "splits, trace_styles and models/dnn_<style>.safetensors (aa-viz ingest, classify, "
        "train-regressors).",
    )
    parser.add_argument(
        "run", metavar="RUN", help="run folder (from aa-viz ingest, classify, train-regressors)"
    )
    parser.add_argument(
        "--style",
        action="append",
        choices=STYLES,
        help="train only this style (repeatable; default: all three)",
    )
    add_profile_option(parser)
    parser.add_argument(
        "--resume", action="store_true", help="continue each agent from its last checkpoint"
    )
    parser.add_argument(
        "--record", action="store_true", help="write RUN/recordings/training_<style>.rrd (Rerun)"
    )
    parser.add_argument(
        "--connect",
        action="store_true",
        help="stream training curves live to a running Rerun viewer (at --url)",
    )
    parser.add_argument(
        "--url",
        default="rerun+http://127.0.0.1:9876/proxy",
        help="the viewer's gRPC URL for --connect, as in Rerun's own --url (default: %(default)s)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_agent_config_options(parser)
    parser.set_defaults(func=run_train_agents)
