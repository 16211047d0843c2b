"""The driver of a study: it starts Ray on this machine (or joins a cluster), ships each style's
inputs once through Ray's object store, runs every cell as a chain of Ray tasks (one training
segment each, from the cell's last checkpoint to its next), writes what comes back atomically
into `RUN/studies/NAME/<cell key>/`, and rewrites the study's tables after each finished cell.

A finished cell (its `result.parquet` written) is never trained again; `resume` continues the
others from their last checkpoint; a segment whose worker or node dies is retried by Ray from the
same checkpoint; a cell that fails for a reason of its own stops the study with an error naming
it. Nothing here starts Ray on import."""

from __future__ import annotations

import contextlib
import dataclasses
import ipaddress
import json
import logging
import os
import re
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from aa_viz.config import AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.control.env import needs_shield
from aa_viz.control.safety_layer import RULE as LAYER_RULE
from aa_viz.control.safety_layer import written_rule
from aa_viz.control.trainer import METRICS
from aa_viz.errors import InputError, OptionError
from aa_viz.progress import Progress
from aa_viz.runs import Run, first_line
from aa_viz.studies.cells import (
    CELL_FILES,
    CellJob,
    Segment,
    StyleInputs,
    run_segment,
    style_inputs,
)
from aa_viz.studies.grid import Cell, format_value
from aa_viz.studies.tables import (
    RESULT,
    STUDY,
    SUMMARY,
    cell_result,
    final_lambda,
    study_summary,
    study_table,
)
from data_adapters.io import atomic_path, write_text_atomic

LOOPBACK = "127.0.0.1"
CLUSTER_SWITCH = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Ray's switch between a node address other machines can reach (on: Linux's default, every Ray
process listens on all interfaces) and the loopback (off: every process binds 127.0.0.1). A study
on this machine, or on a cluster at a loopback address, turns it off before Ray is imported."""
CELL_STATE = "cell.json"
"""In a cell's folder: the cell, the configs it trains with and one entry per finished segment
(episodes, seconds, node id)."""
SPEC = "study.json"
"""In the study's folder: the study's cells and options of its last run."""
MAX_RETRIES = 3
"""Retries of a segment whose worker or node dies (Ray's max_retries), each from the same
checkpoint. Ray's default."""
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._=+-]*")


class CellError(InputError):
    """A study cell failed: a reason of its own (a bad option, a damaged checkpoint), or its
    worker died more often than Ray retries. Finished cells are kept."""


@dataclass(frozen=True)
class StudyOptions:
    """How a study runs (not what it trains)."""

    name: str
    """the study's folder under RUN/studies/."""
    address: str | None = None
    """a Ray cluster's address (`ray start --head` prints it); None starts Ray on this machine."""
    workers: int = 0
    """[cells] cells trained at once; 0 = one per CPU of the Ray cluster (one CPU per cell)."""
    device: str = "auto"
    """cpu, cuda, or auto: cuda when the Ray cluster has a GPU (each cell then asks for one)."""
    resume: bool = False
    """continue unfinished cells from their last checkpoint (else they start afresh)."""
    progress: bool = True
    """one bar over the cells (a line per finished cell in a log)."""
    max_retries: int = MAX_RETRIES


@dataclass(frozen=True)
class StudyResult:
    """The study's tables and where they are; `trained`: cells trained by this run."""

    folder: Path
    table: pl.DataFrame
    summary: pl.DataFrame
    trained: int


# --- the study's folder -------------------------------------------------------------------------
def study_folder(run: Run, name: str) -> Path:
    """`RUN/studies/NAME/`; OptionError for a name that is not a plain folder name."""
    if not NAME.fullmatch(name) or len(name) > 120:
        raise OptionError(
            f"--name {name!r}",
            "is not a plain folder name",
            "give letters, digits and . _ = + - (not starting with . or -)",
        )
    return run.path / "studies" / name


def cell_state(cell: Cell, job: CellJob) -> dict[str, Any]:
    """cell.json of a cell that has not trained yet (with the safety layer's rule when its agent
    trains with the layer)."""
    layer = {"safety_layer_rule": LAYER_RULE} if job.env.safety_layer else {}
    return {
        "cell": cell.key,
        "style": cell.style,
        "controller": cell.controller,
        "seed": cell.seed,
        "settings": {name: format_value(value) for name, value in cell.settings},
        "configs": configs_json(job.sac, job.env, job.train),
        **layer,
        "segments": [],
    }


def state_layer_rule(state: dict[str, Any]) -> int | None:
    """The safety layer's rule (aa_viz.control.safety_layer.RULE) a cell trained with, None
    without the layer (cells from before the rule was written: 1)."""
    layer = state["configs"]["env"].get("safety_layer", False)
    return written_rule(layer, state.get("safety_layer_rule"))


def configs_json(sac: SACConfig, env: EnvConfig, train: AgentTrainingConfig) -> dict[str, Any]:
    """A cell's configs as JSON values, without where it runs (the device)."""
    doc = {"sac": dataclasses.asdict(sac), "env": dataclasses.asdict(env)}
    doc["train"] = dataclasses.asdict(train)
    del doc["train"]["device"]
    return json.loads(json.dumps(doc))


def read_state(folder: Path, job: CellJob) -> dict[str, Any] | None:
    """The cell's cell.json, or None when it has none; OptionError naming the cell when it was
    trained with other configs (another profile or other options under the same study name)."""
    path = folder / CELL_STATE
    if not path.is_file():
        return None
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
        saved = state["configs"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise CellError(
            f"study cell {path}", f"cannot be read ({first_line(err)})", "delete the cell's folder"
        ) from err
    now = configs_json(job.sac, job.env, job.train)
    defaults = configs_json(SACConfig(), EnvConfig(), AgentTrainingConfig())
    for group, fields in now.items():
        for name, value in fields.items():
            before = saved.get(group, {}).get(name, defaults[group][name])  # added since: default
            if before != value:
                raise OptionError(
                    f"study cell {job.cell.key}",
                    f"was trained with {name} = {before!r}, this study asks for {value!r}",
                    "give the study another --name, or the profile and options it ran with",
                )
    if state_layer_rule(state) not in (None, LAYER_RULE):
        raise OptionError(
            f"study cell {job.cell.key}",
            f"was trained with the safety layer's rule {state_layer_rule(state)}, this code has "
            f"rule {LAYER_RULE}",
            "give the study another --name, or delete the cell's folder to train it anew",
        )
    return state


def cell_files(folder: Path) -> dict[str, bytes]:
    """The cell's training files in its folder, as bytes."""
    return {name: (folder / name).read_bytes() for name in CELL_FILES if (folder / name).is_file()}


def write_cell_files(folder: Path, files: dict[str, bytes]) -> None:
    """Write a segment's files atomically, in CELL_FILES order (the checkpoint last)."""
    for name in CELL_FILES:
        if name in files:
            with atomic_path(folder / name) as tmp:
                tmp.write_bytes(files[name])


def write_json(path: Path, doc: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(doc, indent=1) + "\n")


# --- Ray -----------------------------------------------------------------------------------------
def is_loopback(address: str | None) -> bool:
    """Whether a Ray address is this machine's loopback (None: a Ray started here)."""
    if address is None:
        return True
    host = address.rsplit(":", 1)[0].strip("[]")
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def import_ray(address: str | None):
    """The ray module, imported so that a study on this machine or on a loopback cluster binds
    127.0.0.1 only (CLUSTER_SWITCH; set before Ray's first import in this process)."""
    if is_loopback(address):
        os.environ.setdefault(CLUSTER_SWITCH, "0")
    import ray

    return ray


@dataclass(frozen=True)
class Session:
    """A connection to Ray: the module, the dashboard's URL ("" without a dashboard), and the
    CPUs and GPUs of the cluster."""

    ray: Any
    dashboard: str
    cpus: int
    gpus: int


@contextlib.contextmanager
def ray_session(address: str | None) -> Iterator[Session]:
    """Ray on this machine (one CPU per core, every process on 127.0.0.1) or the cluster at
    `address`, shut down (or left) on exit. An already initialised Ray (a test's, say) is used
    as it is and left running."""
    ray = import_ray(address)
    owned = not ray.is_initialized()
    dashboard = ""
    if owned:
        common = {"log_to_driver": False, "logging_level": logging.ERROR}
        if is_loopback(address):
            common["_node_ip_address"] = LOOPBACK
        if address is None:
            cpus = len(os.sched_getaffinity(0))
            context = ray.init(num_cpus=cpus, dashboard_host=LOOPBACK, **common)
        else:
            context = _join(ray, address, common)
        dashboard = context.dashboard_url or ""
    try:
        resources = ray.cluster_resources()
        yield Session(ray, dashboard, int(resources.get("CPU", 0)), int(resources.get("GPU", 0)))
    finally:
        if owned:
            ray.shutdown()


def _join(ray: Any, address: str, options: dict[str, Any]) -> Any:
    """ray.init at a cluster's address (host:port, or auto for the one `ray start` began on this
    machine); OptionError naming it when nothing answers there (checked first: Ray itself retries
    for minutes)."""
    host, _, port = address.rpartition(":")
    if address != "auto" and not (host and port.isdigit()):
        raise OptionError(
            f"--address {address}",
            "is not host:port",
            "give the address `ray start --head` prints, e.g. 10.0.0.5:6379",
        )
    try:
        if address != "auto":
            socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
        return ray.init(address=address, **options)
    except (OSError, ValueError, RuntimeError) as err:
        raise OptionError(
            f"--address {address}",
            f"reaches no Ray cluster ({first_line(err)})",
            "start one with `ray start --head` (docs/sections/studies.md), or leave --address "
            "out to run on this machine",
        ) from err


def cell_device(device: str, session: Session) -> str:
    """The device every cell trains on: `device`, with auto meaning cuda when the cluster has a
    GPU; OptionError for cuda on a cluster without one."""
    if device == "auto":
        return "cuda" if session.gpus else "cpu"
    if device == "cuda" and not session.gpus:
        raise OptionError(
            "--device cuda", "the Ray cluster has no GPU", "use --device cpu, or auto"
        )
    return device


def failure(cell: Cell, err: Exception, ray: Any, retries: int) -> CellError | Exception:
    """The error a failed segment of `cell` stops the study with."""
    cause = getattr(err, "cause", None)
    if isinstance(err, ray.exceptions.RayTaskError) and isinstance(cause, InputError):
        return CellError(f"study cell {cell.key}", f"{cause.where}: {cause.problem}", cause.fix)
    if isinstance(err, ray.exceptions.RayTaskError):
        return RuntimeError(f"study cell {cell.key} failed: {err}")
    return CellError(
        f"study cell {cell.key}",
        f"its segment was lost ({first_line(err)}); Ray retried it {retries} times",
        "check the cluster's nodes, then run the study again with --resume",
    )


# --- the study -----------------------------------------------------------------------------------
def run_study(
    run: Run,
    cells: list[Cell],
    base: tuple[SACConfig, EnvConfig, AgentTrainingConfig],
    options: StudyOptions,
    profile: str = "",
    on_start: Callable[[Session], None] | None = None,
) -> StudyResult:
    """Train and evaluate every cell of `cells` (their configs: Cell.configs(base)) that has no
    result yet, `options.workers` at a time, into RUN/studies/NAME/; write study.parquet and
    study_summary.parquet after each finished cell and record the manifest step. `on_start` is
    called once Ray is up (to print its dashboard)."""
    folder = study_folder(run, options.name)
    jobs = {cell.key: CellJob(cell, *cell.configs(base)) for cell in cells}
    if len(jobs) != len(cells):
        raise OptionError("--grid", "gives one cell twice", "give each value once")
    pending = [c for c in cells if not (folder / c.key / RESULT).is_file()]
    states = {
        c.key: read_state(folder / c.key, jobs[c.key])
        for c in cells
        if options.resume or c not in pending
    }
    # every input is read before anything is written
    shielded = {c.style for c in pending if needs_shield(jobs[c.key].env)}
    inputs = {
        style: style_inputs(run, style, shield=style in shielded)
        for style in dict.fromkeys(c.style for c in pending)
    }
    write_json(
        folder / SPEC,
        {
            "cells": [c.key for c in cells],
            "settings": sorted({name for c in cells for name, _ in c.settings}),
            "profile": profile,
            "options": dataclasses.asdict(options),
        },
    )
    if pending:
        _train(folder, cells, pending, jobs, states, inputs, options, on_start)
    result = write_tables(folder, cells)
    run.record_step(
        "study",
        config={"name": options.name, "profile": profile, "base": base, "options": options},
        counts={"cells": len(cells), "trained": len(pending)},
        outputs=[f"studies/{options.name}/{STUDY}", f"studies/{options.name}/{SUMMARY}"],
    )
    return dataclasses.replace(result, trained=len(pending))


def write_tables(folder: Path, cells: list[Cell]) -> StudyResult:
    """study.parquet and study_summary.parquet of the finished cells among `cells`."""
    results = [folder / c.key / RESULT for c in cells if (folder / c.key / RESULT).is_file()]
    names = tuple(sorted({name for c in cells for name, _ in c.settings}))
    table = study_table(results) if results else pl.DataFrame()
    summary = study_summary(table, names) if results else pl.DataFrame()
    for name, frame in ((STUDY, table), (SUMMARY, summary)):
        with atomic_path(folder / name) as tmp:
            frame.write_parquet(tmp)
    return StudyResult(folder, table, summary, 0)


def _train(
    folder: Path,
    cells: list[Cell],
    pending: list[Cell],
    jobs: dict[str, CellJob],
    states: dict[str, dict | None],
    inputs: dict[str, StyleInputs],
    options: StudyOptions,
    on_start: Callable[[Session], None] | None,
) -> None:
    """Run the `pending` cells on Ray, recording each segment as it comes back."""
    with ray_session(options.address) as session:
        if on_start is not None:
            on_start(session)
        ray = session.ray
        device = cell_device(options.device, session)
        task = ray.remote(run_segment).options(
            num_cpus=1,
            num_gpus=1 if device == "cuda" else 0,
            max_retries=options.max_retries,
            retry_exceptions=False,
        )
        shipped = {style: ray.put(value) for style, value in inputs.items()}
        queue, running = list(pending), {}
        bar = Progress(
            total=len(cells),
            initial=len(cells) - len(pending),
            desc=f"study {options.name}",
            unit="cells",
            enabled=options.progress,
        )

        def submit(cell: Cell, files: dict[str, bytes]) -> None:
            job = dataclasses.replace(jobs[cell.key], device=device)
            running[task.remote(job, shipped[cell.style], files)] = cell

        def start(cell: Cell) -> None:
            cell_folder = folder / cell.key
            state = states.get(cell.key)
            if state is None:
                for name in CELL_FILES:
                    (cell_folder / name).unlink(missing_ok=True)
                state = cell_state(cell, jobs[cell.key])
                write_json(cell_folder / CELL_STATE, state)
                states[cell.key] = state
            submit(cell, cell_files(cell_folder))

        try:
            while queue or running:
                while queue and len(running) < slots(options, ray):
                    start(queue.pop(0))
                (ref,), _ = ray.wait(list(running), num_returns=1)
                cell = running.pop(ref)
                try:
                    segment = ray.get(ref)
                except Exception as err:
                    raise failure(cell, err, ray, options.max_retries) from err
                if _record(folder / cell.key, cell, states[cell.key], segment):
                    write_tables(folder, cells)
                    bar.update(1)
                    bar.note(f"{cell.key} done ({segment.episodes} episodes)")
                else:
                    submit(cell, segment.files)
        finally:
            for ref in running:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            bar.close()


def slots(options: StudyOptions, ray: Any) -> int:
    """Cells trained at once: options.workers, or one per CPU of the cluster now (nodes may join
    or leave while a study runs)."""
    return max(1, options.workers or int(ray.cluster_resources().get("CPU", 0)))


def _record(cell_folder: Path, cell: Cell, state: dict, segment: Segment) -> bool:
    """Write a segment's files and its entry in cell.json; a finished cell's result.parquet last.
    Returns whether the cell is finished."""
    write_cell_files(cell_folder, segment.files)
    state["segments"].append(
        {"episodes": segment.episodes, "seconds": segment.seconds, "node_id": segment.node_id}
    )
    write_json(cell_folder / CELL_STATE, state)
    if segment.metrics is None:
        return False
    nodes = [s["node_id"] for s in state["segments"]]
    seconds = sum(s["seconds"] for s in state["segments"])
    lam = final_lambda(segment.files[METRICS])
    table = cell_result(cell, segment.metrics, lam, seconds, nodes)
    with atomic_path(cell_folder / RESULT) as tmp:
        table.write_parquet(tmp)
    return True
