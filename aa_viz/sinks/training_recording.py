"""Live Rerun recording of agent training: per-episode and per-evaluation curves on an `episode`
timeline, to a file, to a running viewer, or both."""

from __future__ import annotations

import contextlib
import warnings
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from aa_viz.errors import OptionError
from aa_viz.runs import Run
from aa_viz.sinks.rerun_streams import APPLICATION_ID, recording_id
from data_adapters.io import atomic_path

FLUSH_TIMEOUT_S = 5.0
"""[s] how long closing a TrainingRecorder waits for a viewer to take the last curves."""


TRAINING_CURVES = ("return", "violation_rate", "lambda")
"""metric names `train-agents` logs per episode, one plot each (other names are recorded too)."""


class TrainingRecorder:
    """Training curves on an `episode` timeline: `training/<metric>` per episode, `eval/<metric>`
    per evaluation. Writes `path` (atomically, on close) and/or streams live to a viewer at
    `connect` (a gRPC URL such as rerun+http://127.0.0.1:9876/proxy); with both, one stream feeds
    both sinks."""

    def __init__(self, path: Path | None, connect: str | None, key: str = "train-agents") -> None:
        if path is None and connect is None:
            raise OptionError(
                "TrainingRecorder",
                "needs a file path, a viewer URL or both",
                "pass --record (a file) and/or --connect URL",
            )
        self._files = contextlib.ExitStack()
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if path is not None:
            sinks.append(rr.FileSink(self._files.enter_context(atomic_path(path))))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        self._connect = connect
        self._rec = rr.RecordingStream(
            APPLICATION_ID, recording_id=recording_id(key, "training", str(path or connect))
        )
        self._rec.set_sinks(*sinks, default_blueprint=training_blueprint())

    def log_episode(self, episode: int, metrics: dict[str, float]) -> None:
        self._log("training", episode, metrics)

    def log_eval(self, episode: int, metrics: dict[str, float]) -> None:
        self._log("eval", episode, metrics)

    def _log(self, branch: str, episode: int, metrics: dict[str, float]) -> None:
        self._rec.set_time("episode", sequence=episode)
        for name, value in metrics.items():
            self._rec.log(f"{branch}/{name}", rr.Scalars(float(value)))

    def close(self) -> None:
        """Flush, disconnect and move the file into place."""
        self.__exit__(None, None, None)

    def __enter__(self) -> TrainingRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        """On an exception the partial file is deleted; otherwise it is moved into place. A viewer
        that cannot be reached only warns: the file is still written."""
        try:
            self._rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as err:
            warnings.warn(
                f"Rerun viewer {self._connect}: {err}; curves not streamed",
                RuntimeWarning,
                stacklevel=2,
            )
        self._rec.disconnect()
        self._files.__exit__(*exc)


def training_blueprint() -> rrb.Blueprint:
    """A grid with one plot per training curve and one for the evaluation returns."""
    views = [rrb.TimeSeriesView(origin=f"/training/{name}", name=name) for name in TRAINING_CURVES]
    return rrb.Blueprint(
        rrb.Grid(*views, rrb.TimeSeriesView(origin="/eval", name="evaluation")),
        rrb.TimePanel(timeline="episode"),
    )


def training_recorder(
    run: Run, style: str, controller: str, record: bool = True, connect: str | None = None
) -> TrainingRecorder:
    """The TrainingRecorder of one agent: `recordings/training_<style>[_<controller>].rrd` when
    `record`, streamed live to `connect` when given."""
    name = f"training_{style}.rrd" if controller == "cdrl" else f"training_{style}_{controller}.rrd"
    path = run.subdir("recordings") / name if record else None
    return TrainingRecorder(path, connect, key=f"train-agents:{style}:{controller}")
