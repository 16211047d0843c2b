"""Every controller on the run's cut-in scenarios (aa_viz.data.cut_ins): the human, each style's
IDM, IDM-MAE, Gipps, DNN and shielded DNN, its C-DRL and Ego_DRL agents (first seed) and the
adaptive controller, scored from the cut-in on (aa_viz.driving.cut_in_metrics).

Writes cut_in_scenarios.parquet (the scenarios' following rows), cut_in_events.parquet,
cut_in_rollouts.parquet (ROLLOUT rows) and eval_cut_ins.parquet (CUT_IN_METRICS rows)."""

from __future__ import annotations

import polars as pl

from aa_viz.config import STYLES, CutInConfig
from aa_viz.control.adaptive import ADAPTIVE
from aa_viz.control.agent_evaluation import (
    agent_shield,
    load_best,
    rollout_adaptive,
    rollout_agent,
)
from aa_viz.control.agent_folders import AGENTS, agent_folder, trained_seeds
from aa_viz.control.trainer import BEST
from aa_viz.data.batches import TraceBatch, batch_traces
from aa_viz.data.cut_ins import cut_ins_from_run
from aa_viz.driving.cut_in_metrics import CUT_IN_METRICS, cut_in_metrics
from aa_viz.predictors.evaluation import closed_loop
from aa_viz.predictors.style_predictors import load_predictors
from aa_viz.runs import Run
from aa_viz.styles.online import identify_by_rules
from data_adapters.schema import ROLLOUT

ONLINE = "online"
"""The adaptive controller's `style` in the cut-in tables: it picks its agent by the online
identification, not by a style of its own."""


def agent_rollouts(run: Run, style: str, batch: TraceBatch, dnn, device: str) -> list[pl.DataFrame]:
    """ROLLOUT rows of the style's C-DRL and Ego_DRL agents (their first seed) on `batch`."""
    frames = []
    for controller in AGENTS:
        seeds = trained_seeds(run, style, controller)
        if seeds:
            best = load_best(agent_folder(run, style, controller, seeds[0]) / BEST, device)
            if best is not None:
                shield = agent_shield(run, style, best[0].env_cfg)
                frames.append(rollout_agent(best, style, controller, batch, dnn, shield)[0])
    return frames


def cut_in_rollouts(
    run: Run, scenarios: pl.DataFrame, styles: tuple[str, ...], device: str
) -> pl.DataFrame:
    """ROLLOUT rows of every controller on the scenarios (`following` rows, one trace each)."""
    batch = batch_traces(scenarios)
    frames = []
    for style in styles:
        preds = load_predictors(run, style)
        frames.append(closed_loop(batch, style, preds))
        frames += agent_rollouts(run, style, batch, preds.dnn, device)
    seeds = trained_seeds(run, STYLES[0], "cdrl")
    if seeds:
        adaptive = rollout_adaptive(
            run,
            seeds[0],
            ONLINE,
            batch,
            identify_by_rules(scenarios),
            None,
            device,
        )
        if adaptive is not None:
            frames.append(adaptive)
    return pl.concat(frames) if frames else pl.DataFrame(schema=ROLLOUT)


def evaluate_cut_ins(
    run: Run,
    styles: tuple[str, ...] = STYLES,
    device: str = "auto",
    cfg: CutInConfig = CutInConfig(),
) -> dict[str, pl.DataFrame]:
    """Extract the run's cut-ins, drive every controller through them and score each; write and
    return cut_in_scenarios, cut_in_events, cut_in_rollouts and eval_cut_ins (empty tables when
    the run's data has no cut-in)."""
    found = cut_ins_from_run(run, cfg)
    if found.events.is_empty():
        rollouts = pl.DataFrame(schema=ROLLOUT)
        metrics = pl.DataFrame(schema=CUT_IN_METRICS)
    else:
        rollouts = cut_in_rollouts(run, found.scenarios, styles, device)
        metrics = cut_in_metrics(rollouts, found.events)
    tables = {
        "cut_in_scenarios": found.scenarios,
        "cut_in_events": found.events,
        "cut_in_rollouts": rollouts,
        "eval_cut_ins": metrics,
    }
    for name, table in tables.items():
        run.write_table(name, table)
    run.record_step(
        "evaluate-cut-ins",
        {"styles": ",".join(styles), "cut_in": cfg},
        counts={name: table.height for name, table in tables.items()},
        outputs=[f"{name}.parquet" for name in tables],
    )
    return tables


def cut_in_summary(metrics: pl.DataFrame) -> pl.DataFrame:
    """Per controller and style over the scenarios: scenarios, collisions, the lowest headway
    after the cut-in [s], the mean and worst time to restore omega [s] (and scenarios never
    restored), the mean peak deceleration [m/s^2] and the violations after restoration."""
    return (
        metrics.group_by("controller", "style")
        .agg(
            scenarios=pl.len(),
            collisions=pl.col("collided").sum(),
            min_headway_after=pl.col("min_headway_after").min(),
            time_to_restore_mean_s=pl.col("time_to_restore_s").mean(),
            time_to_restore_max_s=pl.col("time_to_restore_s").max(),
            never_restored=pl.col("time_to_restore_s").is_null().sum(),
            peak_decel_mean=pl.col("peak_decel_after").mean(),
            violations_after_restore=pl.col("violations_after_restore").sum(),
        )
        .sort("style", "controller")
    )


__all__ = ["ADAPTIVE", "ONLINE", "cut_in_summary", "evaluate_cut_ins"]
