"""Evaluation of every controller on each style's held-out traces (paper Sec. IV-D): the
predictors' rollouts and every trained agent's (each seed), scored by one set of metrics.

Per-trace metrics of every controller and seed go to `eval_controllers.parquet`; the agents'
rollouts (their first seed) replace their rows of `rollouts.parquet`;
aa_viz.control.seed_summary sums them up over seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import torch
from torch import nn

from aa_viz.config import STYLES, EnvConfig, IdentifierConfig, SACConfig
from aa_viz.control.adaptive import (
    ADAPTIVE,
    adaptive_controller,
    identified_steps,
    switches,
)
from aa_viz.control.agent_files import load_best_state
from aa_viz.control.agent_folders import AGENTS, agent_folder, trained_seeds
from aa_viz.control.device import resolve_device
from aa_viz.control.env import (
    action_origin,
    agent_cost,
    agent_state,
    commanded_acceleration,
    needs_shield,
)
from aa_viz.control.sac import SACLagrangian
from aa_viz.control.style_data import load_regressor, load_style_shield, style_batches
from aa_viz.control.trainer import BEST
from aa_viz.data.batches import TraceBatch
from aa_viz.driving.drive import FEATURES, Controller, predict
from aa_viz.driving.rewards import RewardConfig
from aa_viz.driving.rollout import simulate
from aa_viz.errors import ModelFileError
from aa_viz.predictors.evaluation import evaluate_predictors
from aa_viz.predictors.model_files import config_from_json
from aa_viz.predictors.shield import ShieldParams
from aa_viz.runs import Run
from aa_viz.styles.identification_eval import evaluate_identifiers
from aa_viz.styles.online import identify_by_rules
from data_adapters.errors import EmptySelectionError
from data_adapters.schema import ROLLOUT

EVAL_COLUMNS = {
    "controller": pl.String,
    "style": pl.String,
    "seed": pl.Int64,
    "trace_id": pl.String,
    "n_steps": pl.Int64,
    "n_steps_after_recovery": pl.Int64,
    "rmse_to_regressor": pl.Float64,
    "rmse_to_regressor_before": pl.Float64,
    "rmse_to_regressor_after": pl.Float64,
    "rmse_to_human": pl.Float64,
    "rmse_to_human_before": pl.Float64,
    "rmse_to_human_after": pl.Float64,
    "n_violations": pl.Int64,
    "avoidable_violations": pl.Int64,
    "starts_in_violation": pl.Boolean,
    "collided": pl.Boolean,
    "min_headway": pl.Float64,
    "min_headway_after_recovery": pl.Float64,
    "rms_jerk": pl.Float64,
    "spacing_rmse": pl.Float64,
    "lagrange": pl.Float64,
    "style_switches": pl.Int64,
}
"""eval_controllers.parquet, one row per controller, style, seed (agents only; null otherwise) and
test trace. RMSEs [m/s^2] of the controller's acceleration against the style's regressor at the
controller's own states and against the recorded human's, over the whole trace and before / after
the headway first reaches omega (a trace that starts too close must first recover: those seconds
are the data's, not the controller's; the after-recovery RMSE to the regressor is the headline);
steps below omega, and the avoidable ones (after recovery, or a collision); whether the trace starts
below omega; whether the controller collided; minimum headway [s] over the trace and after
recovery; RMS jerk [m/s^3]; RMSE [m] of the gap against the human's; the agent's lambda; how often
the adaptive controller's identified style changed along the trace (null for the others)."""

OMEGA = RewardConfig().omega
"""[s] the headway every reported violation is measured against (Eq. 6, Sec. IV-D)."""


def load_agent(
    run: Run, style: str, controller: str, seed: int = 0
) -> tuple[SACLagrangian, float] | None:
    """The best evaluated model of an agent and its lambda, or None when it was not trained."""
    return load_best(agent_folder(run, style, controller, seed) / BEST)


def load_best(path: Path, device: str = "auto") -> tuple[SACLagrangian, float] | None:
    """The best model at `path` (no suffix; the trainer's `best.*`) on `device` (auto, cpu,
    cuda) and its lambda, or None when there is none."""
    if not path.with_suffix(".json").is_file():
        return None
    state = load_best_state(path)
    sac = config_from_json(SACConfig, state["sac"])
    agent = SACLagrangian(
        sac,
        config_from_json(EnvConfig, state["env"]),
        bool(state["constrained"]),
        resolve_device(device),
    )
    agent.actor.load_state_dict(state["actor"])
    return agent, float(state["lambda"])


def agent_shield(run: Run, style: str, env: EnvConfig) -> ShieldParams | None:
    """The style's shield parameters when an agent trained under `env` acts on them
    (EnvConfig.action_space "shielded_residual"), else None."""
    return load_style_shield(run, style) if needs_shield(env) else None


def agent_controller(
    agent: SACLagrangian,
    env: EnvConfig,
    regressor: nn.Module,
    shield: ShieldParams | None = None,
) -> Controller:
    """The agent's greedy policy as a closed-loop controller: its state (aa_viz.control.env.
    agent_state, as in training) from the rollout's, psi its own (aa_viz.control.env.agent_cost).
    The action-change limit is the step's (drive with delta_limit=env.max_delta_a); the action is
    added to its origin (aa_viz.control.env.action_origin: the previous acceleration for an agent
    acting in Delta a, its style's `regressor`'s a_pred for a residual one, that through its
    style's `shield` for a shielded residual one)."""

    def act(s: dict[str, torch.Tensor]) -> torch.Tensor:
        obs = agent_state(s, agent_cost(s["headway"], env), env)
        origin = action_origin(s, env, lambda: predict(regressor, s), shield)
        return commanded_acceleration(agent.act(obs, deterministic=True), origin, s, env)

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
    rollout: pl.DataFrame,
    following: pl.DataFrame,
    a_pred: np.ndarray,
    lam: float | None = None,
    seed: int | None = None,
) -> pl.DataFrame:
    """EVAL_COLUMNS of the rollouts of one or more controllers (grouped by controller and trace);
    `a_pred` [m/s^2] is the regressor's acceleration at each rollout row's state."""
    human = following.select(
        "trace_id", "step", pl.col("gap").alias("human_gap"), pl.col("ego_a").alias("human_a")
    )
    rows = rollout.with_columns(a_pred=pl.Series(a_pred)).join(
        human, on=["trace_id", "step"], how="left"
    )
    below = pl.col("headway") < OMEGA
    rows = rows.sort("controller", "trace_id", "step").with_columns(
        recovered=(~below).cum_max().over("controller", "trace_id"),
    )
    after, before = pl.col("recovered"), ~pl.col("recovered")

    def rmse(target: str, where: pl.Expr | None = None) -> pl.Expr:
        err = (pl.col("ego_a") - pl.col(target)) ** 2
        return (err if where is None else err.filter(where)).mean().sqrt()

    return (
        rows.group_by("controller", "style", "trace_id")
        .agg(
            n_steps=pl.len().cast(pl.Int64),
            n_steps_after_recovery=after.sum().cast(pl.Int64),
            rmse_to_regressor=rmse("a_pred"),
            rmse_to_regressor_before=rmse("a_pred", before),
            rmse_to_regressor_after=rmse("a_pred", after),
            rmse_to_human=rmse("human_a"),
            rmse_to_human_before=rmse("human_a", before),
            rmse_to_human_after=rmse("human_a", after),
            n_violations=below.sum().cast(pl.Int64),
            avoidable_violations=(below & (after | (pl.col("gap") <= 0))).sum().cast(pl.Int64),
            starts_in_violation=below.first(),
            collided=(pl.col("gap") <= 0).any(),
            min_headway=pl.col("headway").min(),
            min_headway_after_recovery=pl.col("headway").filter(after).min(),
            rms_jerk=(pl.col("jerk") ** 2).mean().sqrt(),
            spacing_rmse=((pl.col("gap") - pl.col("human_gap")) ** 2).mean().sqrt(),
        )
        .with_columns(
            seed=pl.lit(seed, pl.Int64),
            lagrange=pl.lit(lam, pl.Float64),
            style_switches=pl.lit(None, pl.Int64),
        )
        .select(pl.col(name).cast(dtype) for name, dtype in EVAL_COLUMNS.items())
        .sort("controller", "style", "trace_id")
    )


def score_agent(
    best: tuple[SACLagrangian, float],
    style: str,
    controller: str,
    seed: int,
    batch: TraceBatch,
    following: pl.DataFrame,
    regressor: nn.Module,
    shield: ShieldParams | None = None,
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """(rollout rows, EVAL_COLUMNS rows) of the `best` model and its lambda (load_best) on the
    traces of `batch` (`following`: their rows): what `evaluate` reports for every agent seed and
    a study for every cell. `shield` is the style's (agent_controller)."""
    rollout, lam = rollout_agent(best, style, controller, batch, regressor, shield)
    a_pred = _a_pred(rollout, following, regressor)
    return rollout, trace_metrics(rollout, following, a_pred, lam, seed)


def rollout_agent(
    best: tuple[SACLagrangian, float],
    style: str,
    controller: str,
    batch: TraceBatch,
    regressor: nn.Module,
    shield: ShieldParams | None = None,
) -> tuple[pl.DataFrame, float]:
    """(rollout rows, lambda) of the `best` model and its lambda (load_best) on `batch`. The
    agent drives through the one step of aa_viz.driving.step with its action-change limit;
    `shield` is the style's (agent_controller)."""
    agent, lam = best
    env = agent.env_cfg
    rollout = simulate(
        batch,
        agent_controller(agent, env, regressor, shield),
        env.dt,
        style,
        controller,
        predictor=regressor,
        env=env,
        delta_limit=env.max_delta_a,
    )
    return rollout.with_columns(lagrange=pl.lit(lam)), lam


def evaluate_controllers(
    run: Run,
    styles: tuple[str, ...] = STYLES,
    device: str = "auto",
    identifier: IdentifierConfig = IdentifierConfig(),
) -> pl.DataFrame:
    """Score every controller in rollouts.parquet and every trained agent (each seed, its networks
    on `device`) on its style's test traces; write eval_controllers.parquet and replace the
    agents' rows of rollouts.parquet by their first seed's. Returns the eval_controllers table."""
    rollouts = run.read("rollouts", "aa-viz evaluate") if run.has("rollouts") else None
    kept = (
        rollouts.filter(~pl.col("controller").is_in([*AGENTS, ADAPTIVE]))
        if rollouts is not None
        else pl.DataFrame(schema=ROLLOUT)
    )
    agent_rows, metrics, identifications = [], [], []
    for style in styles:
        if not any(trained_seeds(run, style, c) for c in AGENTS) and not kept.height:
            continue
        test = style_batches(run, style, "aa-viz evaluate")["test"]
        ids = list(test.trace_ids)
        following = run.scan("following").filter(pl.col("trace_id").is_in(ids)).collect()
        regressor = load_regressor(run, style)
        base = kept.filter(pl.col("style") == style)
        if base.height:
            metrics.append(trace_metrics(base, following, _a_pred(base, following, regressor)))
        for controller in AGENTS:
            for i, seed in enumerate(trained_seeds(run, style, controller)):
                best = load_best(agent_folder(run, style, controller, seed) / BEST, device)
                if best is None:
                    continue
                shield = agent_shield(run, style, best[0].env_cfg)
                rollout, scores = score_agent(
                    best, style, controller, seed, test, following, regressor, shield
                )
                metrics.append(scores)
                if i == 0:
                    agent_rows.append(rollout)
        identification = identify_by_rules(following, identifier)
        identifications.append(identification)
        for i, seed in enumerate(trained_seeds(run, style, "cdrl")):
            rollout = rollout_adaptive(run, seed, style, test, identification, regressor, device)
            if rollout is None:
                continue
            metrics.append(adaptive_metrics(rollout, following, regressor, identification, seed))
            if i == 0:
                agent_rows.append(rollout)
    table = pl.concat(metrics) if metrics else pl.DataFrame(schema=EVAL_COLUMNS)
    run.write_table("eval_controllers", table)
    if identifications:
        run.write_table("identification", pl.concat(identifications))
    if agent_rows:
        run.write_table("rollouts", pl.concat([kept, *agent_rows]))
    return table


def rollout_adaptive(
    run: Run,
    seed: int,
    style: str,
    batch: TraceBatch,
    identification: pl.DataFrame,
    regressor: nn.Module,
    device: str = "auto",
) -> pl.DataFrame | None:
    """ROLLOUT rows of the adaptive controller (aa_viz.control.adaptive: the C-DRL agents of every
    style, seed `seed`, chosen by `identification`) on the test traces `batch` of `style` (r_h
    against that style's `regressor`), or None unless all three agents of that seed are
    trained. ModelFileError when they were trained with different steps (dt, max_delta_a)."""
    loaded = [load_best(agent_folder(run, s, "cdrl", seed) / BEST, device) for s in STYLES]
    if any(item is None for item in loaded):
        return None
    if len({(a.env_cfg.dt, a.env_cfg.max_delta_a) for a, _ in loaded}) != 1:
        raise ModelFileError(
            f"{run.path / 'agents'}: cdrl seed_{seed}",
            "the styles' agents were trained with different dt or max_delta_a",
            "train one seed's agents with one environment (aa-viz train-agents RUN)",
        )
    env = loaded[0][0].env_cfg
    agents = {
        s: agent_controller(a, a.env_cfg, load_regressor(run, s), agent_shield(run, s, a.env_cfg))
        for s, (a, _) in zip(STYLES, loaded, strict=True)
    }
    controller = adaptive_controller(agents, identified_steps(identification, batch))
    return simulate(
        batch, controller, env.dt, style, ADAPTIVE, regressor, env, delta_limit=env.max_delta_a
    )


def adaptive_metrics(
    rollout: pl.DataFrame,
    following: pl.DataFrame,
    regressor: nn.Module,
    identification: pl.DataFrame,
    seed: int,
) -> pl.DataFrame:
    """EVAL_COLUMNS of the adaptive controller's rollout (RMSE against the trace's true style's
    `regressor`) with its style switches per trace."""
    scores = trace_metrics(rollout, following, _a_pred(rollout, following, regressor), None, seed)
    return (
        scores.drop("style_switches")
        .join(switches(identification), on="trace_id", how="left")
        .select(list(EVAL_COLUMNS))
    )


def _a_pred(rollout: pl.DataFrame, following: pl.DataFrame, regressor: nn.Module) -> np.ndarray:
    return regressor_accel(rollout, following, regressor, EnvConfig())


def identification_summary(run: Run, cfg: IdentifierConfig = IdentifierConfig()) -> pl.DataFrame:
    """aa_viz.styles.identification_eval.evaluate_identifiers' summary on the run's test traces;
    no rows when no training trace is as long as the identifier's window (nothing to learn
    from)."""
    try:
        return evaluate_identifiers(run, cfg)["summary"]
    except EmptySelectionError:
        return pl.DataFrame(schema={"identifier": pl.String, "window_s": pl.Float64})


def evaluate_run(
    run: Run,
    styles: tuple[str, ...] = STYLES,
    progress: bool = True,
    device: str = "auto",
    identifier: IdentifierConfig = IdentifierConfig(),
) -> dict[str, pl.DataFrame]:
    """The whole `evaluate` step: the predictors (aa_viz.predictors.evaluation), then every
    controller's metrics with the agents where the run has any (their networks on `device`), and
    the online style identifiers on the test traces (eval_identification: one row per
    identifier); records the manifest step and returns every table written."""
    tables = evaluate_predictors(run, styles, progress=progress)
    tables["eval_controllers"] = evaluate_controllers(run, styles, device, identifier)
    tables["eval_identification"] = identification_summary(run, identifier)
    run.write_table("eval_identification", tables["eval_identification"])
    run.record_step(
        "evaluate",
        {"styles": ",".join(styles), "identifier": identifier},
        counts={k: v.height for k, v in tables.items()},
        outputs=[f"{name}.parquet" for name in tables],
    )
    return tables
