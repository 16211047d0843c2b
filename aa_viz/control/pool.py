"""A run's agents trained side by side: one job per (style, agent kind), in spawned worker
processes that die with their parent, the run's training_metrics table rewritten after each.

One agent's training itself is aa_viz.control.trainer."""

from __future__ import annotations

import ctypes
import dataclasses
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import polars as pl

from aa_viz.config import STYLES, AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.control.agent_folders import AGENTS, agent_folder, trained_seeds
from aa_viz.control.env import needs_shield
from aa_viz.control.style_data import load_regressor, load_style_shield, style_batches
from aa_viz.control.trainer import METRICS, train_agent
from aa_viz.errors import OptionError
from aa_viz.runs import Run


def train_style(
    run: Run,
    style: str,
    controller: str = "cdrl",
    sac_cfg: SACConfig = SACConfig(),
    env_cfg: EnvConfig = EnvConfig(),
    train_cfg: AgentTrainingConfig = AgentTrainingConfig(),
    resume: bool = False,
    progress: bool = True,
    recorder=None,
    position: int = 0,
) -> pl.DataFrame:
    """Train the `controller` agent of `style` with seed train_cfg.seed on the style's train traces
    of `run` (validation on its val traces) with the style's regressor (and shield, for
    EnvConfig.action_space "shielded_residual"); returns its metrics with
    style, controller and seed columns."""
    batches = style_batches(run, style)
    seed = train_cfg.seed
    metrics = train_agent(
        batches["train"],
        batches["val"],
        load_regressor(run, style),
        agent_folder(run, style, controller, seed),
        sac_cfg,
        env_cfg,
        train_cfg,
        constrained=AGENTS[controller],
        resume=resume,
        progress=progress,
        recorder=recorder,
        label=f"{controller} {style} seed {seed}",
        position=position,
        shield=load_style_shield(run, style) if needs_shield(env_cfg) else None,
    )
    return metrics.with_columns(
        style=pl.lit(style), controller=pl.lit(controller), seed=pl.lit(seed, pl.Int64)
    )


def all_metrics(run: Run) -> pl.DataFrame:
    """Every trained agent's training_metrics.parquet, with style, controller and seed columns."""
    frames = [
        pl.read_parquet(path).with_columns(
            style=pl.lit(style), controller=pl.lit(controller), seed=pl.lit(seed, pl.Int64)
        )
        for style in STYLES
        for controller in AGENTS
        for seed in trained_seeds(run, style, controller)
        if (path := agent_folder(run, style, controller, seed) / METRICS).is_file()
    ]
    return pl.concat(frames) if frames else pl.DataFrame()


def agents_to_train(styles: list[str], ego_drl_styles: tuple[str, ...]) -> list[tuple[str, str]]:
    """(style, controller) pairs: a C-DRL agent per style, Ego_DRL for the styles in
    ego_drl_styles."""
    unknown = [s for s in ego_drl_styles if s not in STYLES]
    if unknown:
        raise OptionError(
            f"--ego-drl-styles {','.join(ego_drl_styles)}",
            f"names unknown styles {unknown}",
            f"use a comma-separated subset of {','.join(STYLES)} (or '' for none)",
        )
    return [(s, "cdrl") for s in styles] + [(s, "ego_drl") for s in styles if s in ego_drl_styles]


@dataclasses.dataclass(frozen=True)
class AgentJob:
    """One agent of `train_agents`, everything it needs (picklable: it may run in a worker
    process). `recorder_for(style, controller)` may give a training recorder (module-level function
    or partial)."""

    run: Run
    style: str
    controller: str
    sac_cfg: SACConfig
    env_cfg: EnvConfig
    train_cfg: AgentTrainingConfig
    resume: bool = False
    progress: bool = True
    recorder_for: Callable[[str, str], Any] | None = None
    position: int = 0


def train_job(job: AgentJob) -> tuple[str, str, pl.DataFrame]:
    """Train one job's agent (its recorder closed after it); returns (style, controller,
    metrics)."""
    recorder = job.recorder_for(job.style, job.controller) if job.recorder_for is not None else None
    try:
        metrics = train_style(
            job.run,
            job.style,
            job.controller,
            job.sac_cfg,
            job.env_cfg,
            job.train_cfg,
            resume=job.resume,
            progress=job.progress,
            recorder=recorder,
            position=job.position,
        )
    finally:
        if recorder is not None:
            recorder.close()
    return job.style, job.controller, metrics


def exit_with_parent() -> None:
    """Worker initializer: on Linux the kernel ends the worker when the CLI that started it dies, so
    a killed training leaves no orphans (their outputs are atomic; --resume continues them)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG


def finished_jobs(jobs: list[AgentJob], workers: int) -> Iterator[tuple[str, str, pl.DataFrame]]:
    """Train `jobs`, `workers` at a time (one process each; in this process when 1), yielding each
    (style, controller, metrics) as it finishes. Each agent seeds itself, so results do not depend
    on this."""
    if workers <= 1:
        yield from map(train_job, jobs)
        return
    # fresh interpreters: no forked torch thread pools
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=exit_with_parent) as pool:
        for future in as_completed([pool.submit(train_job, job) for job in jobs]):
            yield future.result()


def train_agents(
    run: Run,
    styles: list[str],
    sac_cfg: SACConfig,
    env_cfg: EnvConfig,
    train_cfg: AgentTrainingConfig,
    profile: str = "",
    resume: bool = False,
    progress: bool = True,
    recorder_for=None,
    on_done=None,
) -> pl.DataFrame:
    """Train every agent of `agents_to_train` with train_cfg.seeds seeds each (train_cfg.seed,
    train_cfg.seed + 1, ...), train_cfg.workers at a time; after each, rewrite the run's
    training_metrics.parquet (all agents so far); finally record the manifest step.

    `recorder_for(style, controller)` may give a training recorder for the first seed (closed
    after the agent; picklable when workers > 1); `on_done(style, controller, metrics)` is called
    after each agent (e.g. to print)."""
    agents = [
        (style, controller, train_cfg.seed + i)
        for style, controller in agents_to_train(styles, train_cfg.ego_drl_styles)
        for i in range(train_cfg.seeds)
    ]
    workers = min(train_cfg.workers or len(os.sched_getaffinity(0)), len(agents))
    jobs = [
        AgentJob(
            run,
            style,
            controller,
            sac_cfg,
            env_cfg.for_style(style),
            dataclasses.replace(train_cfg, seed=seed),
            resume,
            progress,
            recorder_for if seed == train_cfg.seed else None,
            position=i if workers > 1 else 0,
        )
        for i, (style, controller, seed) in enumerate(agents)
    ]
    for style, controller, metrics in finished_jobs(jobs, workers):
        run.write_table("training_metrics", all_metrics(run))
        if on_done is not None:
            on_done(style, controller, metrics)
    run.record_step(
        "train-agents",
        config={"profile": profile, "sac": sac_cfg, "env": env_cfg, "training": train_cfg},
        counts={"agents": len(agents)},
        outputs=["training_metrics.parquet", "agents/"],
    )
    return all_metrics(run)
