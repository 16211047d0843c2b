"""`aa-viz train-agents RUN`: train one SAC-Lagrangian (C-DRL) agent per style and the unconstrained
Ego_DRL baseline, resumable, with training curves in training_metrics.parquet (paper Sec. III-C, IV-D)."""

from __future__ import annotations

import argparse

import polars as pl

from aa_viz.agents.train import all_metrics, train_style
from aa_viz.commands._options import add_config_options, config_from_args
from aa_viz.config import AGENT_PROFILES, STYLES, AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.errors import OptionError
from aa_viz.runs import Run


def make_recorder(run: Run, args: argparse.Namespace, style: str, controller: str):
    """A TrainingRecorder when --record or --connect is given (imported only then), else None."""
    if not (args.record or args.connect):
        return None
    from aa_viz.recording import TrainingRecorder

    name = f"training_{style}.rrd" if controller == "cdrl" else f"training_{style}_{controller}.rrd"
    path = run.subdir("recordings") / name if args.record else None
    return TrainingRecorder(path, args.connect, key=f"train-agents:{style}:{controller}")


def agents_to_train(styles: list[str], ego_drl_styles: tuple[str, ...]) -> list[tuple[str, str]]:
    unknown = [s for s in ego_drl_styles if s not in STYLES]
    if unknown:
        raise OptionError(f"--ego-drl-styles {','.join(ego_drl_styles)}", f"names unknown styles {unknown}",
                          f"use a comma-separated subset of {','.join(STYLES)} (or '' for none)")
    return [(s, "cdrl") for s in styles] + [(s, "ego_drl") for s in styles if s in ego_drl_styles]


def final_line(metrics: pl.DataFrame, style: str, controller: str) -> str:
    evals = metrics.filter(pl.col("kind") == "eval")
    if evals.is_empty():
        return f"{controller:8} {style:13} no evaluation"
    last = evals.row(-1, named=True)
    return (f"{controller:8} {style:13} episodes {last['episode']:5d}  eval return {last['return']:8.2f}  "
            f"violation rate {last['violation_rate']:.3f}  lambda {last['lambda']:.3f}  "
            f"RMSE to regressor {last['rmse_to_regressor']:.3f} m/s^2")


def run_train_agents(args: argparse.Namespace) -> int:
    run = Run.open(args.run)
    sac_base, env_base, train_base = AGENT_PROFILES[args.profile]
    sac_cfg = config_from_args(SACConfig, args, base=sac_base)
    env_cfg = config_from_args(EnvConfig, args, base=env_base)
    train_cfg = config_from_args(AgentTrainingConfig, args, base=train_base)
    styles = args.style or list(STYLES)
    lines = []
    for style, controller in agents_to_train(styles, train_cfg.ego_drl_styles):
        recorder = make_recorder(run, args, style, controller)
        try:
            metrics = train_style(run, style, controller, sac_cfg, env_cfg, train_cfg, resume=args.resume,
                                  progress=not args.quiet, recorder=recorder)
        finally:
            if recorder is not None:
                recorder.close()
        run.write_table("training_metrics", all_metrics(run))
        lines.append(final_line(metrics, style, controller))
        print(lines[-1], flush=True)
    run.record_step(
        "train-agents", config={"profile": args.profile, "sac": sac_cfg, "env": env_cfg, "training": train_cfg},
        counts={"agents": len(lines)}, outputs=["training_metrics.parquet", "agents/"],
    )
    print(f"wrote {run.table_path('training_metrics')} and {run.path / 'agents'}/<style>/<controller>/")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train-agents", help="train SAC-Lagrangian agents per style and the Ego_DRL baseline (Sec. III-C)",
        description="Train one C-DRL (SAC-Lagrangian) agent per style on the style's train traces of RUN, "
        "evaluating on its val traces every eval_every episodes and keeping the best model; Ego_DRL "
        "(lambda = 0) for the styles in --ego-drl-styles. Needs following, splits, trace_styles and "
        "models/dnn_<style>.safetensors (aa-viz ingest, classify, train-regressors).",
    )
    parser.add_argument("run", metavar="RUN", help="run folder (from aa-viz ingest, classify, train-regressors)")
    parser.add_argument("--style", action="append", choices=STYLES,
                        help="train only this style (repeatable; default: all three)")
    parser.add_argument("--profile", choices=sorted(AGENT_PROFILES), default="quick",
                        help="preset of the settings below: quick (minutes, the demo) or paper (Table III as is)")
    parser.add_argument("--resume", action="store_true", help="continue each agent from its last checkpoint")
    parser.add_argument("--record", action="store_true", help="write RUN/recordings/training_<style>.rrd (Rerun)")
    parser.add_argument("--connect", metavar="URL", help="stream training curves live to a Rerun viewer at URL")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_options(parser, SACConfig)
    add_config_options(parser, EnvConfig)
    add_config_options(parser, AgentTrainingConfig)
    parser.set_defaults(func=run_train_agents)
