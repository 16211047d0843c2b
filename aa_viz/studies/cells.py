"""One study cell's work where a Ray worker runs it: a segment of training (from the cell's last
checkpoint to its next one) and, after the last, the evaluation of its best model on the style's
test traces. Everything travels by value: the style's inputs once per style through Ray's object
store, the cell's files (checkpoint, best model, metrics) as bytes to and from the driver, so the
workers need no shared file system and a retried segment starts again from the same checkpoint."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from aa_viz.config import AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.control.agent_evaluation import load_best, score_agent
from aa_viz.control.agent_folders import AGENTS
from aa_viz.control.style_data import load_style_shield, style_batches
from aa_viz.control.trainer import BEST, CHECKPOINT, METRICS, train_agent
from aa_viz.data.batches import TraceBatch
from aa_viz.errors import ModelFileError
from aa_viz.predictors.regressor import Regressor
from aa_viz.predictors.shield import ShieldParams
from aa_viz.runs import Run
from aa_viz.studies.grid import Cell

CELL_FILES = (
    f"{BEST}.safetensors",
    f"{BEST}.json",
    METRICS,
    f"{CHECKPOINT}.safetensors",
    f"{CHECKPOINT}.json",
)
"""The files of a cell's training, as the trainer writes them into an agent folder, in the order
the driver writes them: the best model, the metrics, then the checkpoint (each save's tensors
before its JSON, which marks it complete)."""


@dataclass(frozen=True)
class StyleInputs:
    """What every cell of one style reads: its train / val / test traces, the test traces' rows of
    `following` (human accelerations and gaps for the metrics) and the style's regressor files
    (models/dnn_<style>.safetensors and .json, as bytes) and, for agents that act on it, its shield
    parameters fitted within the agents' action-change limit."""

    style: str
    train: TraceBatch
    val: TraceBatch
    test: TraceBatch
    following: pl.DataFrame
    regressor: dict[str, bytes]
    shield: ShieldParams | None = None


def style_inputs(
    run: Run, style: str, needed_by: str = "aa-viz study", shield: bool = False
) -> StyleInputs:
    """The StyleInputs of `style` from the run folder (the driver reads them once), with its shield
    parameters when `shield` (a cell acts on them: EnvConfig.action_space "shielded_residual")."""
    batches = style_batches(run, style, needed_by)
    ids = list(batches["test"].trace_ids)
    following = run.scan("following", needed_by).filter(pl.col("trace_id").is_in(ids)).collect()
    stem = run.path / "models" / f"dnn_{style}"
    files = {}
    for suffix in (".safetensors", ".json"):
        path = stem.with_suffix(suffix)
        if not path.is_file():
            raise ModelFileError(
                str(path), "is missing", f"run `aa-viz train-regressors {run.path}` first"
            )
        files[path.name] = path.read_bytes()
    params = load_style_shield(run, style) if shield else None
    return StyleInputs(
        style, batches["train"], batches["val"], batches["test"], following, files, params
    )


@dataclass(frozen=True)
class CellJob:
    """A cell and the configs it trains with (Cell.configs), on `device` ("cpu" or "cuda", for
    its training and evaluation alike; AgentTrainingConfig.device is not read)."""

    cell: Cell
    sac: SACConfig
    env: EnvConfig
    train: AgentTrainingConfig
    device: str = "cpu"


@dataclass(frozen=True)
class Segment:
    """What a segment sends back: the cell's files after it (CELL_FILES present), the training
    episodes done, the EVAL_COLUMNS rows of the best model on the test traces once the training is
    complete (else None), the seconds of training and evaluation inside the worker, and the id of
    the Ray node that ran it."""

    files: dict[str, bytes]
    episodes: int
    metrics: pl.DataFrame | None
    seconds: float
    node_id: str


def run_segment(job: CellJob, inputs: StyleInputs, files: dict[str, bytes]) -> Segment:
    """Continue the cell from `files` (none: from the start) to its next checkpoint, in a
    temporary folder of this worker; after the last, evaluate its best model on the style's test
    traces through aa_viz.control.agent_evaluation.score_agent."""
    cell = job.cell
    with tempfile.TemporaryDirectory(prefix="aa-viz-cell-") as tmp:
        folder = Path(tmp)
        for name, data in files.items():
            if name in CELL_FILES:
                (folder / name).write_bytes(data)
        for name, data in inputs.regressor.items():
            (folder / name).write_bytes(data)
        regressor = Regressor.load(folder / f"dnn_{inputs.style}.safetensors")
        start = time.perf_counter()
        metrics = train_agent(
            inputs.train,
            inputs.val,
            regressor,
            folder,
            job.sac,
            job.env,
            dataclasses.replace(job.train, device=job.device),
            constrained=AGENTS[cell.controller],
            resume=True,
            progress=False,
            segment=True,
            shield=inputs.shield,
        )
        episodes = metrics.filter(pl.col("kind") == "train").height
        scores = None
        if episodes >= job.train.episodes:
            best = load_best(folder / BEST, job.device)
            assert best is not None, "a finished training has evaluated a best model"
            scores = score_agent(
                best,
                cell.style,
                cell.controller,
                cell.seed,
                inputs.test,
                inputs.following,
                regressor,
                inputs.shield,
            )[1]
        seconds = time.perf_counter() - start
        out = {
            name: (folder / name).read_bytes() for name in CELL_FILES if (folder / name).is_file()
        }
    return Segment(out, episodes, scores, seconds, node_id())


def node_id() -> str:
    """The id of the Ray node this runs on ("" outside Ray)."""
    import ray

    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""
