"""The run folder (`runs/<name>/`): tables, models, recordings and the manifest, all written
atomically. Every command reads and writes its artefacts through `Run`."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import platform
import subprocess
from pathlib import Path
from typing import Any

import polars as pl

from aa_viz import __version__
from aa_viz.errors import RunError
from data_adapters.io import atomic_path, file_sha256, write_text_atomic

MANIFEST = "manifest.json"


def default_run_name(command: str) -> str:
    """`<command>-YYYYmmdd-HHMMSS`, the default run folder name."""
    return f"{command}-{dt.datetime.now():%Y%m%d-%H%M%S}"


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {k: _jsonable(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def versions() -> dict[str, str]:
    """Versions of Python, aa-viz and the main libraries, for the manifest (read from package
    metadata, so nothing heavy is imported)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "aa_viz": __version__}
    for name in ("polars", "numpy", "torch", "rerun-sdk", "streamlit", "viser"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


def git_commit() -> str | None:
    """The repository's HEAD commit, or None outside a git checkout."""
    try:
        res = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None if res.returncode == 0 else None


class Run:
    """A run folder. `Run.create(path)` makes it; `Run.open(path)` requires it to exist."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    @classmethod
    def create(cls, path: str | Path) -> Run:
        run = cls(path)
        run.path.mkdir(parents=True, exist_ok=True)
        return run

    @classmethod
    def open(cls, path: str | Path) -> Run:
        run = cls(path)
        if not run.path.is_dir():
            raise RunError(
                f"run folder {str(path)!r}",
                "does not exist",
                "give a folder written by `aa-viz ingest` (e.g. runs/NAME) or run ingest first",
            )
        return run

    # --- tables -------------------------------------------------------------------------
    def table_path(self, name: str) -> Path:
        return self.path / f"{name}.parquet"

    def has(self, name: str) -> bool:
        return self.table_path(name).is_file()

    def write_table(self, name: str, frame: pl.DataFrame | pl.LazyFrame) -> Path:
        """Write `<name>.parquet` atomically (a LazyFrame is streamed to disk)."""
        target = self.table_path(name)
        with atomic_path(target) as tmp:
            if isinstance(frame, pl.LazyFrame):
                frame.sink_parquet(tmp)
            else:
                frame.write_parquet(tmp)
        return target

    def scan(self, name: str, needed_by: str = "this command") -> pl.LazyFrame:
        """Lazily scan `<name>.parquet`, or raise RunError saying which command writes it."""
        path = self.table_path(name)
        if not path.is_file():
            producer = TABLE_PRODUCERS.get(name, "an earlier command")
            raise RunError(
                f"{path}",
                f"missing (needed by {needed_by})",
                f"run `{producer}` on this run first",
            )
        return pl.scan_parquet(path)

    def read(self, name: str, needed_by: str = "this command") -> pl.DataFrame:
        return self.scan(name, needed_by).collect()

    # --- other artefacts -----------------------------------------------------------------
    def table_sizes(self) -> pl.DataFrame:
        """One row per Parquet table in the run: table, rows, traces (distinct trace_id, or
        null)."""
        rows = []
        for path in sorted(self.path.glob("*.parquet")):
            frame = pl.scan_parquet(path)
            has_trace = "trace_id" in frame.collect_schema().names()
            traces = pl.col("trace_id").n_unique() if has_trace else pl.lit(None)
            sizes = frame.select(rows=pl.len(), traces=traces).collect()
            rows.append(
                {"table": path.stem, "rows": sizes["rows"][0], "traces": sizes["traces"][0]}
            )
        schema = {"table": pl.String, "rows": pl.Int64, "traces": pl.Int64}
        return pl.DataFrame(rows, schema=schema)

    def subdir(self, name: str) -> Path:
        path = self.path / name
        path.mkdir(parents=True, exist_ok=True)
        return path

    def write_figure(
        self, fig: Any, name: str, formats: tuple[str, ...] = ("png", "pdf")
    ) -> list[Path]:
        """Save a matplotlib figure as `figures/<name>.<fmt>` (atomically, each format) and close
        it."""
        import matplotlib.pyplot as plt

        paths = []
        for fmt in formats:
            target = self.subdir("figures") / f"{name}.{fmt}"
            with atomic_path(target) as tmp:
                fig.savefig(tmp, format=fmt, bbox_inches="tight")
            paths.append(target)
        plt.close(fig)
        return paths

    def write_json(self, relpath: str, data: Any) -> Path:
        return write_text_atomic(self.path / relpath, json.dumps(_jsonable(data), indent=2) + "\n")

    # --- manifest ------------------------------------------------------------------------
    def manifest(self) -> dict[str, Any]:
        path = self.path / MANIFEST
        if not path.is_file():
            return {"steps": []}
        return json.loads(path.read_text(encoding="utf-8"))

    def record_step(
        self,
        command: str,
        config: Any = None,
        inputs: list[str | Path] | None = None,
        counts: Any = None,
        outputs: list[str] | None = None,
        extra: dict[str, Any] | None = None,
    ) -> None:
        """Append one command's entry (config, versions, input hashes, counts) to manifest.json."""
        manifest = self.manifest()
        if "created" not in manifest:
            manifest["created"] = dt.datetime.now().isoformat(timespec="seconds")
        step: dict[str, Any] = {
            "command": command,
            "time": dt.datetime.now().isoformat(timespec="seconds"),
            "config": _jsonable(config),
            "versions": versions(),
            "git_commit": git_commit(),
            "inputs": {str(p): file_sha256(p) for p in (inputs or []) if Path(p).is_file()},
            "counts": _jsonable(counts),
            "outputs": outputs or [],
        }
        if extra:
            step.update(_jsonable(extra))
        manifest.setdefault("steps", []).append(step)
        self.write_json(MANIFEST, manifest)

    def attribution(self) -> str | None:
        """The data attribution recorded by ingest, which must travel with the data and its
        results."""
        return step_attribution(self.last_step("ingest") or {})

    def last_step(self, command: str) -> dict[str, Any] | None:
        """The newest manifest entry of `command`, or None."""
        for step in reversed(self.manifest().get("steps", [])):
            if step.get("command") == command:
                return step
        return None


def step_attribution(step: dict[str, Any]) -> str | None:
    """A manifest step's attribution (its `attribution` field, else its config's), or None."""
    config = step.get("config") if isinstance(step.get("config"), dict) else {}
    return step.get("attribution") or config.get("attribution") or None


# Which command writes each table, for error messages.
TABLE_PRODUCERS = {
    "following": "aa-viz ingest",
    "tracks": "aa-viz ingest",
    "tags": "aa-viz classify RUN",
    "trace_styles": "aa-viz classify RUN",
    "splits": "aa-viz train-regressors RUN",
    "eval_open_loop": "aa-viz evaluate RUN",
    "eval_closed_loop": "aa-viz evaluate RUN",
    "eval_cross_style": "aa-viz evaluate RUN",
    "eval_agents": "aa-viz evaluate RUN",
    "rollouts": "aa-viz evaluate RUN",
    "eval_closed_loop_summary": "aa-viz evaluate RUN",
    "training_metrics": "aa-viz train-agents RUN",
}
