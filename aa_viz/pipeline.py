"""The whole pipeline in one call (`aa-viz demo`), and the bundled sample run the explorer opens.

The steps ingest, classify, fit baselines, train regressors, train agents, evaluate, record and
report into one run folder, each step timed and kept when done. `sample_run` ingests and classifies
the bundled sample once into the user cache (`cache_home`)."""

from __future__ import annotations

import dataclasses
import functools
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from aa_viz.config import (
    AGENT_PROFILES,
    STYLES,
    CalibrationConfig,
    Profile,
    StylesConfig,
    TraceLabelConfig,
    regressor_preset,
)
from aa_viz.control.agent_evaluation import evaluate_run
from aa_viz.control.cut_in_evaluation import evaluate_cut_ins
from aa_viz.control.pool import train_agents
from aa_viz.data.ingest import SOURCES, ingest
from aa_viz.data.splits import ensure_splits
from aa_viz.errors import OptionError
from aa_viz.predictors.style_predictors import FIT_FILES, fit_baselines, train_regressors
from aa_viz.runs import Run
from aa_viz.sinks.results import headline_results
from aa_viz.sinks.rollout_recording import RecordingConfig
from aa_viz.sinks.run_recording import record_run
from aa_viz.sinks.training_recording import training_recorder
from aa_viz.styles.run_classification import classify_run

DEMO = "demo"
RESULTS = "results.json"
"""The run's headline results (aa_viz.sinks.results), which the README's table is rendered from."""
"""manifest command of the pipeline's own entries (its start, and its end with the step times)."""

MIN_TRACES = 7
"""fewest traces `max_traces` may keep: int(7 * 0.15) = 1 validation trace
(splits.DEFAULT_FRACTIONS)."""


@dataclass(frozen=True)
class PipelineConfig:
    """What `aa-viz demo` runs: source, profile, seed, and knobs from max_traces on that shrink
    it."""

    source: str = "sample"
    """dataset kind, one of aa_viz.data.ingest.SOURCES; the bundled OpenACC sample by default."""
    path: str | None = None
    """file or folder to read (highd: the data/ folder); none for the sample."""
    profile: Profile = "quick"
    """quick: regressors per QUICK_REGRESSOR and agents per AGENT_PROFILES["quick"] (minutes on the
    sample); paper: Table I and Table III as they are."""
    seed: int = 0
    """seed of the trace split, the calibrations, the regressors and the agents."""
    seeds: int = 1
    """[-] independent trainings per agent (seed, seed + 1, ...). Our choice: one keeps `make demo`
    within 10 minutes on 2 cores; `aa-viz train-agents RUN --seeds N` trains more."""
    max_traces: int = 0
    """[traces] keep only this many traces after ingest, evenly spread over the sorted trace ids
    (0: all; else at least 7 = MIN_TRACES, so that the 15 % validation split holds a trace). Our
    choice, for tests and trial runs on large data."""
    regressor_epochs: int = 0
    """[epochs] cap on each regressor's training epochs (0: the profile's max_epochs)."""
    agent_episodes: int = 0
    """[episodes] training episodes per agent (0: the profile's); exploration (half), evaluation
    (every half), checkpoints, the action-limit curriculum and the parallel traces (a quarter)
    shrink to fit."""
    calibration_generations: int = 0
    """differential-evolution generations of each IDM-MAE / Gipps fit (0: CalibrationConfig's)."""
    record_traces: int = 5
    """[traces] traces in recordings/rollouts.rrd, taken from each style in turn
    (RecordingConfig)."""

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise OptionError(
                f"option --source {self.source!r}",
                "is not a source",
                f"use one of {', '.join(SOURCES)}",
            )
        counts = ("max_traces", "regressor_epochs", "agent_episodes", "calibration_generations")
        for name in counts:
            if getattr(self, name) < 0:
                raise OptionError(
                    f"option {name}", "must be >= 0", "give 0 for the profile's value or a count"
                )
        if self.seeds < 1:
            raise OptionError(f"option --seeds {self.seeds}", "must be >= 1", "give 1 or more")
        if 0 < self.max_traces < MIN_TRACES:
            raise OptionError(
                f"option max_traces {self.max_traces}",
                f"keeps fewer than {MIN_TRACES} traces",
                f"give 0 (all) or at least {MIN_TRACES}, so that every split gets a trace",
            )
        if self.record_traces < 1:
            raise OptionError("option record_traces", "must be >= 1", "record at least one trace")


@dataclass(frozen=True)
class StepResult:
    """One step's outcome: status is "done", "kept" (finished by an earlier, resumed run) or
    "skipped: why"."""

    name: str
    status: str
    seconds: float
    outputs: tuple[str, ...] = ()


@dataclass(frozen=True)
class PipelineResult:
    """The run folder, every step's result in order and the total wall time [s]."""

    run: Run
    steps: tuple[StepResult, ...]
    seconds: float


# --- the steps: each writes its artefacts atomically, records its manifest entry, returns outputs
Step = Callable[[Run, PipelineConfig, bool, bool], list[str]]
"""(run, config, progress, resume) -> the step's outputs, relative to the run folder."""


def _subset(run: Run, max_traces: int) -> None:
    """Keep `max_traces` traces of `following`, evenly spread over the sorted ids (tracks stay
    whole)."""
    ids = run.scan("following").select(pl.col("trace_id").unique().sort()).collect()["trace_id"]
    keep = ids.gather_every(max(1, ids.len() // max_traces)).head(max_traces)
    following = run.read("following").filter(pl.col("trace_id").is_in(keep.implode()))
    run.write_table("following", following)
    run.record_step(
        "subset",
        {"max_traces": max_traces},
        counts={"traces": keep.len(), "rows": following.height},
        outputs=["following.parquet"],
    )


def step_ingest(run: Run, cfg: PipelineConfig, progress: bool, resume: bool) -> list[str]:
    ingest(cfg.source, cfg.path, run.path, progress=progress)
    if cfg.max_traces:
        _subset(run, cfg.max_traces)
    return ["following.parquet", *(["tracks.parquet"] if run.has("tracks") else [])]


def step_classify(run: Run, cfg: PipelineConfig, progress: bool, resume: bool) -> list[str]:
    classify_run(run, StylesConfig(), TraceLabelConfig())
    return ["tags.parquet", "trace_styles.parquet", "style_summary.parquet"]


def step_fit(run: Run, cfg: PipelineConfig, progress: bool, resume: bool) -> list[str]:
    ensure_splits(run, seed=cfg.seed)
    calibration = CalibrationConfig(seed=cfg.seed)
    if cfg.calibration_generations:
        calibration = dataclasses.replace(calibration, generations=cfg.calibration_generations)
    fits = fit_baselines(run, tuple(FIT_FILES), STYLES, calibration, progress=progress)
    return [f"models/{FIT_FILES[kind]}_{style}.json" for kind, style in fits]


def regressor_configs(cfg: PipelineConfig) -> dict:
    """Each style's RegressorConfig: the profile's preset with the pipeline's seed and epoch cap."""
    configs = {
        style: dataclasses.replace(regressor_preset(style, cfg.profile), seed=cfg.seed)
        for style in STYLES
    }
    if cfg.regressor_epochs:
        configs = {
            s: dataclasses.replace(c, max_epochs=min(c.max_epochs, cfg.regressor_epochs))
            for s, c in configs.items()
        }
    return configs


def step_train_regressors(run: Run, cfg: PipelineConfig, progress: bool, resume: bool) -> list[str]:
    configs = regressor_configs(cfg)
    trained = train_regressors(run, configs, cfg.profile, progress=progress)
    return ["splits.parquet", *[f"models/dnn_{s}.safetensors" for s in trained]]


def agent_configs(cfg: PipelineConfig) -> tuple:
    """(SACConfig, EnvConfig, AgentTrainingConfig) of the profile with the seed and, when set, the
    episode cap n, under which each of these takes the smaller of the profile's value and: n // 2
    random episodes, curriculum from episode n // 2 over n // 4, evaluation every n // 2,
    checkpoints every n, n // 4 parallel traces (so that episodes finish in several rounds)."""
    sac, env, train = AGENT_PROFILES[cfg.profile]
    train = dataclasses.replace(train, seed=cfg.seed, seeds=cfg.seeds)
    n = cfg.agent_episodes
    if n:
        sac = dataclasses.replace(sac, random_episodes=min(sac.random_episodes, n // 2))
        env = dataclasses.replace(
            env,
            limit_start_episode=min(env.limit_start_episode, n // 2),
            limit_ramp_episodes=min(env.limit_ramp_episodes, n // 4),
        )
        train = dataclasses.replace(
            train,
            episodes=n,
            n_envs=min(train.n_envs, max(1, n // 4)),
            eval_every=min(train.eval_every, max(1, n // 2)),
            checkpoint_every=min(train.checkpoint_every, n),
        )
    return sac, env, train


def step_train_agents(run: Run, cfg: PipelineConfig, progress: bool, resume: bool) -> list[str]:
    sac, env, train = agent_configs(cfg)
    train_agents(
        run,
        list(STYLES),
        sac,
        env,
        train,
        profile=cfg.profile,
        resume=resume,
        progress=progress,
        recorder_for=functools.partial(training_recorder, run),
    )
    return ["training_metrics.parquet", "agents/", *_relative(run, "recordings/training_*.rrd")]


def step_evaluate(run: Run, cfg: PipelineConfig, progress: bool, resume: bool) -> list[str]:
    tables = evaluate_run(run, STYLES, progress=progress)
    tables |= evaluate_cut_ins(run, STYLES)
    run.write_json(RESULTS, headline_results(run))
    return [*(f"{name}.parquet" for name in tables), RESULTS]


def step_record(run: Run, cfg: PipelineConfig, progress: bool, resume: bool) -> list[str]:
    out, _ = record_run(run, config=RecordingConfig(max_traces=cfg.record_traces))
    return [str(out.relative_to(run.path))]


def _relative(run: Run, pattern: str) -> list[str]:
    return [str(p.relative_to(run.path)) for p in sorted(run.path.glob(pattern))]


STEPS: tuple[tuple[str, Step], ...] = (
    ("ingest", step_ingest),
    ("classify", step_classify),
    ("fit", step_fit),
    ("train-regressors", step_train_regressors),
    ("train-agents", step_train_agents),
    ("evaluate", step_evaluate),
    ("record", step_record),
)
"""The steps in order, by their manifest command name; the report comes last (see run_pipeline)."""
REPORT = "report"


# --- running them ---------------------------------------------------------------------------
def prepare(out: Path, resume: bool) -> Run:
    """The run folder: kept as it is with `resume`; an earlier demo's folder is emptied; any other
    non-empty folder is refused, and so is a demo's folder holding studies (the demo never
    deletes what it did not write)."""
    if resume or not out.exists() or not any(out.iterdir()):
        return Run.create(out)
    if not any(step.get("command") == DEMO for step in Run(out).manifest().get("steps", [])):
        raise OptionError(
            f"--out {out}",
            "is a non-empty folder that no demo wrote",
            "give a new folder, or remove this one yourself",
        )
    studies = out / "studies"
    if studies.is_dir() and any(studies.iterdir()):
        raise OptionError(
            f"--out {out}",
            f"holds studies that aa-viz study wrote ({studies}), which a new demo would delete",
            "move that folder elsewhere, give another --out, or continue this demo with --resume",
        )
    shutil.rmtree(out)
    return Run.create(out)


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr, flush=True)


def _timed(
    name: str, index: int, total: int, action: Callable[[], list[str] | str], progress: bool
) -> StepResult:
    _say(progress, f"[{index}/{total}] {name} ...")
    start = time.perf_counter()
    outcome = action()
    seconds = time.perf_counter() - start
    status, outputs = (outcome, ()) if isinstance(outcome, str) else ("done", tuple(outcome))
    _say(progress, f"[{index}/{total}] {name}: {status} in {seconds:.1f} s")
    return StepResult(name, status, seconds, outputs)


def run_pipeline(
    out: str | Path,
    cfg: PipelineConfig = PipelineConfig(),
    report: Callable[[Run], Path] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> PipelineResult:
    """Run every step of STEPS, then `report(run)` (e.g. gallery.build_report.build; None skips
    it), into `out`, printing a line per step with its wall time to stderr when `progress`. Each
    step records its manifest entry once its artefacts are written, so an interrupted run keeps
    finished steps; with `resume` those are kept and skipped, and agents continue from their
    checkpoints."""
    start = time.perf_counter()
    run = prepare(Path(out), resume)
    finished = (
        {step.get("command") for step in run.manifest().get("steps", [])} if resume else set()
    )
    run.record_step(DEMO, cfg, extra={"status": "started", "resume": resume})
    total, results = len(STEPS) + 1, []
    for index, (name, step) in enumerate(STEPS, start=1):
        if name in finished:
            results.append(_timed(name, index, total, lambda: "kept", progress))
            continue
        results.append(
            _timed(name, index, total, lambda step=step: step(run, cfg, progress, resume), progress)
        )
    results.append(_timed(REPORT, total, total, lambda: _report(run, report), progress))
    seconds = time.perf_counter() - start
    run.record_step(
        DEMO,
        cfg,
        extra={
            "status": "finished",
            "seconds": seconds,
            "steps": {r.name: {"status": r.status, "seconds": r.seconds} for r in results},
        },
    )
    return PipelineResult(run, tuple(results), seconds)


def _report(run: Run, report: Callable[[Run], Path] | None) -> list[str] | str:
    if report is None:
        return "skipped: no report builder"
    path = report(run)
    run.record_step(REPORT, outputs=[str(path)])
    return [str(path.relative_to(run.path)) if path.is_relative_to(run.path) else str(path)]


def cache_home() -> Path:
    """aa-viz's per-user cache folder: $XDG_CACHE_HOME/aa-viz, else ~/.cache/aa-viz."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "aa-viz"


def sample_run(folder: str | Path | None = None) -> Run:
    """The bundled sample, ingested and classified once into `folder` (default the user cache)."""
    target = Path(folder) if folder is not None else cache_home() / "sample-run"
    if (target / "tags.parquet").is_file() and (target / "trace_styles.parquet").is_file():
        return Run.open(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    building = Path(tempfile.mkdtemp(prefix=".sample-run.", dir=target.parent))
    try:
        run = ingest(source="sample", out=building)
        classify_run(run)
        shutil.rmtree(target, ignore_errors=True)
        os.replace(building, target)
    finally:
        shutil.rmtree(building, ignore_errors=True)
    return Run.open(target)
