"""A tiny two-style run for the study tests (hand-made traces, untrained regressors), the tiny
training options both the library and the CLI tests use, and the Ray environment that keeps a
test's Ray on loopback with its own token and a short temporary folder."""

from __future__ import annotations

import secrets
from pathlib import Path

import polars as pl
import torch
from agent_data import following

from aa_viz.config import AgentTrainingConfig, EnvConfig, RegressorConfig, SACConfig
from aa_viz.control.style_data import style_batches
from aa_viz.predictors.regressor import FEATURES, Regressor
from aa_viz.predictors.style_predictors import save_style_shield
from aa_viz.runs import Run

STYLES = ("aggressive", "normal")
BASE = (
    SACConfig(actor_hidden=(16, 32, 16), critic_hidden=(16, 16), random_episodes=4, batch_size=32),
    EnvConfig(limit_start_episode=4, limit_ramp_episodes=4),
    AgentTrainingConfig(episodes=16, n_envs=4, eval_every=8, checkpoint_every=8, ego_drl_styles=()),
)
"""Configs of a tiny cell: 16 episodes in two segments of 8 (a checkpoint each)."""
CLI_OPTIONS = (
    "--ego-drl-styles",
    "",
    "--episodes",
    "16",
    "--n-envs",
    "4",
    "--eval-every",
    "8",
    "--checkpoint-every",
    "8",
    "--random-episodes",
    "4",
    "--limit-start-episode",
    "4",
    "--limit-ramp-episodes",
    "4",
    "--actor-hidden",
    "16,32,16",
    "--critic-hidden",
    "16,16",
    "--batch-size",
    "32",
    "--quiet",
)
"""BASE as options of `aa-viz study` (with the quick profile's other values)."""


def study_run(path: Path) -> Run:
    """following (9 traces of 20 to 60 samples), splits 5/2/2, shares that label 5 traces
    normal and 4 aggressive, and an untrained regressor per style of STYLES with its shield (as
    train-regressors fits it, on the style's training traces)."""
    run = Run.create(path)
    table = following(n_traces=9, steps=60)
    run.write_table("following", table)
    ids = sorted(table["trace_id"].unique().to_list())
    run.write_table(
        "splits",
        pl.DataFrame({"trace_id": ids, "split": ["train"] * 5 + ["val"] * 2 + ["test"] * 2}),
    )
    aggressive = [0.7, 0.1, 0.8, 0.1, 0.1, 0.9, 0.1, 0.6, 0.1]
    run.write_table(
        "trace_styles",
        pl.DataFrame(
            {
                "trace_id": ids,
                "n_steps": list(range(60, 15, -5)),
                "share_aggressive": aggressive,
                "share_normal": [1.0 - a for a in aggressive],
                "share_conservative": [0.0] * 9,
                "label": ["aggressive" if a > 0.5 else "normal" for a in aggressive],
            }
        ),
    )
    for i, style in enumerate(STYLES):
        torch.manual_seed(i)
        model = Regressor(
            RegressorConfig(hidden=(8,), dropout=(0.0,)),
            torch.zeros(len(FEATURES)),
            torch.ones(len(FEATURES)),
        )
        model.save(run.subdir("models") / f"dnn_{style}.safetensors")
        save_style_shield(run, style, model, style_batches(run, style)["train"])
    return run


def ray_environment(temp: Path) -> dict[str, str]:
    """Environment of a test's Ray processes: its own auth token (nothing written to ~/.ray), a
    short temporary folder (unix socket paths are limited to 107 bytes), no usage reports."""
    return {
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": secrets.token_hex(16),
        "RAY_TMPDIR": str(temp),
        "RAY_USAGE_STATS_ENABLED": "0",
    }


def write_study_summary(run: Run, name: str = "margins") -> pl.DataFrame:
    """A study's study_summary.parquet without training: cost_margin 0 and 0.05 for the C-DRL
    agent of the normal and aggressive styles, two seeds each, one test trace per cell."""
    from aa_viz.control.agent_evaluation import EVAL_COLUMNS
    from aa_viz.studies.tables import study_summary

    rows = []
    for style in STYLES:
        for margin in (0.0, 0.05):
            for seed in (0, 1):
                rows.append(
                    {
                        "controller": "cdrl",
                        "style": style,
                        "seed": seed,
                        "trace_id": f"t:{style}",
                        "settings": f"cost_margin={margin!r}",
                        "cost_margin": margin,
                        "rmse_to_regressor_after": 0.1 + margin + 0.01 * seed,
                        "avoidable_violations": seed,
                        "lagrange": 0.2,
                        "rms_jerk": 0.5 + seed,
                        "final_lambda": 0.3 - margin,
                        "seconds": 60.0,
                    }
                )
    table = pl.DataFrame(rows)
    table = table.with_columns(
        pl.lit(None, dtype).alias(column)
        for column, dtype in EVAL_COLUMNS.items()
        if column not in table.columns
    )
    summary = study_summary(table, ("cost_margin",))
    path = run.path / "studies" / name / "study_summary.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    summary.write_parquet(path)
    return summary
