"""Evaluation of the trained C-DRL and Ego_DRL agents on each style's held-out traces (paper
Sec. IV-D), and the whole evaluate step (the predictors, then the agents).

Per-trace metrics go to `eval_agents.parquet`; the agents' rollouts replace their rows of
`rollouts.parquet`."""

from __future__ import annotations

import numpy as np
import polars as pl
import torch
from torch import nn

from aa_viz import paper
from aa_viz.config import STYLES, EnvConfig, SACConfig
from aa_viz.control.agent_folders import AGENTS, agent_folder
from aa_viz.control.checkpoint import load_state
from aa_viz.control.env import agent_reward_config
from aa_viz.control.sac import SACLagrangian
from aa_viz.control.style_data import load_regressor, style_batches
from aa_viz.control.trainer import BEST
from aa_viz.data.batches import TraceBatch
from aa_viz.driving.drive import FEATURES, Controller
from aa_viz.driving.rewards import cost
from aa_viz.driving.rollout import simulate
from aa_viz.predictors.evaluation import evaluate_predictors
from aa_viz.predictors.model_files import config_from_json
from aa_viz.runs import Run

EVAL_AGENTS_COLUMNS = {
    "controller": pl.String,
    "style": pl.String,
    "trace_id": pl.String,
    "n_steps": pl.Int64,
    "rmse_to_regressor": pl.Float64,
    "n_violations": pl.Int64,
    "violation_share": pl.Float64,
    "starts_in_violation": pl.Boolean,
    "n_violations_after_recovery": pl.Int64,
    "min_headway": pl.Float64,
    "rms_jerk": pl.Float64,
    "spacing_rmse": pl.Float64,
    "lagrange": pl.Float64,
}
"""eval_agents.parquet, one row per agent, style and test trace: RMSE [m/s^2] of the agent's
against the regressor's acceleration at the agent's states; steps with headway < omega (count and
share); whether the recorded trace already starts below omega, and the violation steps after the
headway first reached omega (those the agent could have avoided; a trace that starts too close
must first recover, which the 0.24 m/s^2 action-change limit makes take a while); minimum headway
[s]; RMS jerk [m/s^3]; RMSE [m] of the agent's gap against the human's; the agent's lambda."""


def load_agent(run: Run, style: str, controller: str) -> tuple[SACLagrangian, float] | None:
    """The best evaluated model of an agent and its lambda, or None when it was not trained."""
    path = agent_folder(run, style, controller) / BEST
    if not path.with_suffix(".json").is_file():
        return None
    state = load_state(path)
    sac = config_from_json(SACConfig, state["sac"])
    agent = SACLagrangian(sac, EnvConfig(**state["env"]), constrained=bool(state["constrained"]))
    agent.actor.load_state_dict(state["actor"])
    return agent, float(state["lambda"])


def agent_controller(agent: SACLagrangian, env: EnvConfig) -> Controller:
    """The agent's greedy policy as a closed-loop controller: the Eq. 7 state from the rollout's
    state, the action limited to prev_action +- max_delta_a as in the environment (headway capped,
    psi at the agent's own threshold omega + cost_margin, as in training)."""
    reward_cfg = agent_reward_config(env)

    def act(s: dict[str, torch.Tensor]) -> torch.Tensor:
        obs = torch.stack(
            [
                s["lead_a"],
                s["headway"].clamp(max=env.headway_cap),
                s["ego_v"],
                s["rel_v"],
                s["prev_action"],
                cost(s["headway"], reward_cfg),
            ],
            dim=-1,
        )
        prev = s["prev_action"]
        return agent.act(obs, deterministic=True).clamp(
            prev - env.max_delta_a, prev + env.max_delta_a
        )

    return act


def regressor_accel(
    rollout: pl.DataFrame, following: pl.DataFrame, regressor: nn.Module, env: EnvConfig
) -> np.ndarray:
    """a_pred [m/s^2] at each rollout row's simulated state (lead features from the data, missing
    lags at a trace's start taking the current value, headway capped as in the environment)."""
    lags = [f"lead_{q}_lag{k}" for q in "av" for k in (1, 2)]
    rows = rollout.join(
        following.select("trace_id", "step", *lags), on=["trace_id", "step"], how="left"
    )
    rows = rows.with_columns(
        *(
            pl.col(f"lead_{q}_lag{k}").fill_null(pl.col(f"lead_{q}")).fill_nan(pl.col(f"lead_{q}"))
            for q in "av"
            for k in (1, 2)
        ),
        pl.col("headway").clip(upper_bound=env.headway_cap),
    )
    x = torch.from_numpy(rows.select(FEATURES).to_numpy().astype(np.float64))
    with torch.no_grad():
        return regressor(x).to(torch.float64).numpy()


def trace_metrics(
    rollout: pl.DataFrame, following: pl.DataFrame, a_pred: np.ndarray, lam: float
) -> pl.DataFrame:
    """EVAL_AGENTS_COLUMNS of one agent's rollout (grouped by trace)."""
    human = following.select("trace_id", "step", pl.col("gap").alias("human_gap"))
    rows = rollout.with_columns(a_pred=pl.Series(a_pred)).join(
        human, on=["trace_id", "step"], how="left"
    )
    rows = rows.sort("controller", "trace_id", "step").with_columns(
        recovered=(pl.col("cost") == 0).cum_max().over("controller", "trace_id")
    )
    return (
        rows.group_by("controller", "style", "trace_id")
        .agg(
            n_steps=pl.len().cast(pl.Int64),
            rmse_to_regressor=((pl.col("ego_a") - pl.col("a_pred")) ** 2).mean().sqrt(),
            n_violations=pl.col("cost").sum().cast(pl.Int64),
            violation_share=pl.col("cost").mean(),
            starts_in_violation=pl.col("cost").first() > 0,
            n_violations_after_recovery=pl.col("cost")
            .filter(pl.col("recovered"))
            .sum()
            .cast(pl.Int64),
            min_headway=pl.col("headway").min(),
            rms_jerk=(pl.col("jerk") ** 2).mean().sqrt(),
            spacing_rmse=((pl.col("gap") - pl.col("human_gap")) ** 2).mean().sqrt(),
            lagrange=pl.lit(lam),
        )
        .select(list(EVAL_AGENTS_COLUMNS))
        .sort("controller", "style", "trace_id")
    )


def rollout_agent(
    run: Run,
    style: str,
    controller: str,
    batch: TraceBatch,
    regressor: nn.Module,
    following: pl.DataFrame,
) -> tuple[pl.DataFrame, pl.DataFrame] | None:
    """(rollout rows, metric rows) of one trained agent on `batch`, or None when it was not
    trained."""
    loaded = load_agent(run, style, controller)
    if loaded is None:
        return None
    agent, lam = loaded
    env = agent.env_cfg
    rollout = simulate(
        batch, agent_controller(agent, env), env.dt, style, controller, predictor=regressor, env=env
    )
    rollout = rollout.with_columns(lagrange=pl.lit(lam))
    return rollout, trace_metrics(
        rollout, following, regressor_accel(rollout, following, regressor, env), lam
    )


def evaluate_agents(run: Run, styles: tuple[str, ...] = STYLES) -> pl.DataFrame:
    """Roll every trained agent out on its style's test traces; write eval_agents.parquet and
    replace the cdrl / ego_drl rows of rollouts.parquet. Returns the eval_agents table (empty
    without agents)."""
    rollouts, metrics = [], []
    for style in styles:
        if not any((agent_folder(run, style, c) / f"{BEST}.json").is_file() for c in AGENTS):
            continue
        test = style_batches(run, style, "aa-viz evaluate")["test"]
        following = (
            run.scan("following").filter(pl.col("trace_id").is_in(list(test.trace_ids))).collect()
        )
        regressor = load_regressor(run, style)
        for controller in AGENTS:
            result = rollout_agent(run, style, controller, test, regressor, following)
            if result is not None:
                rollouts.append(result[0])
                metrics.append(result[1])
    table = pl.concat(metrics) if metrics else pl.DataFrame(schema=EVAL_AGENTS_COLUMNS)
    run.write_table("eval_agents", table)
    if rollouts:
        kept = (
            run.read("rollouts").filter(~pl.col("controller").is_in(list(AGENTS)))
            if run.has("rollouts")
            else None
        )
        run.write_table("rollouts", pl.concat([t for t in (kept, *rollouts) if t is not None]))
    return table


def summary(table: pl.DataFrame) -> pl.DataFrame:
    """Per agent and style: mean RMSE to the regressor beside the paper's, violations, min
    headway."""
    return (
        table.group_by("controller", "style")
        .agg(
            pl.col("trace_id").count().alias("traces"),
            pl.col("rmse_to_regressor").mean(),
            pl.col("n_violations").sum(),
            pl.col("violation_share").mean(),
            pl.col("starts_in_violation").sum().alias("traces_starting_in_violation"),
            pl.col("n_violations_after_recovery").sum(),
            pl.col("min_headway").min(),
            pl.col("rms_jerk").mean(),
            pl.col("spacing_rmse").mean(),
        )
        .with_columns(paper_rmse=pl.col("style").replace_strict(paper.AGENT_RMSE, default=None))
        .sort("controller", "style")
    )


def evaluate_run(
    run: Run, styles: tuple[str, ...] = STYLES, progress: bool = True
) -> dict[str, pl.DataFrame]:
    """The whole `evaluate` step: the predictors (aa_viz.predictors.evaluation), then the agents
    where the run has any; records the manifest step and returns every table written."""
    tables = evaluate_predictors(run, styles, progress=progress)
    if (run.path / "agents").is_dir():
        tables["eval_agents"] = evaluate_agents(run, styles)
    run.record_step(
        "evaluate",
        {"styles": ",".join(styles)},
        counts={k: v.height for k, v in tables.items()},
        outputs=[f"{name}.parquet" for name in tables],
    )
    return tables
