"""The run folder (`runs/<name>/`): tables, models, recordings and the manifest, all written
atomically. Every command reads and writes its artefacts through `Run`.

Provenance: each manifest step records the files it wrote (`writes`) and the run files it read
(`reads`), each as {sha256, size, mtime_ns}. A table is stale when it is not the file its step
recorded (a command stopped between writing it and recording the step, or an edit), when it was
written after the run's first recorded step without being recorded, or when a file its step read
has changed since (directly or further up). `Run.stale()` lists them; `Run.check()` refuses them
before a command writes anything. manifest.json is rewritten under an fcntl lock, so commands
running side by side on one run never lose a step. See docs/sections/reliability.md."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime as dt
import fcntl
import json
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from aa_viz.errors import RunError, RunFileError, StaleRunError
from aa_viz.runs.provenance import fingerprint, git_commit, matches, versions
from aa_viz.runs.staging import remove_debris, sweep_staging
from data_adapters.io import atomic_path, write_text_atomic
from data_adapters.schema import require_columns

MANIFEST = "manifest.json"
LOCK_FILE = ".manifest.lock"
"""beside manifest.json: flock-ed around every read-modify-write of the manifest."""
TRACKED_FOLDERS = ("models", "agents")
"""folders whose files carry provenance, besides the run's top-level tables."""
QUARANTINE_PREFIX = "stale-"
"""`RUN/stale-<time>/`: where re-ingest moves the artefacts the new data make stale."""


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


# --- which step to re-run ---------------------------------------------------------------------
TABLE_STEPS = {
    "following": "ingest",
    "tracks": "ingest",
    "tags": "classify",
    "trace_styles": "classify",
    "style_summary": "classify",
    "splits": "train-regressors",
    "rollouts": "evaluate",
    "training_metrics": "train-agents",
}
"""The manifest command that writes each table (prefixes below for the per-style ones)."""


def producer_of(rel: str) -> str:
    """The manifest command that writes the run file `rel` (relative to the run folder)."""
    name = Path(rel).name
    if rel.startswith("agents/"):
        return "train-agents"
    if rel.startswith("models/"):
        return "train-regressors" if name.startswith("dnn_") else "fit"
    stem = Path(rel).stem
    if stem.startswith("regressor_history_"):
        return "train-regressors"
    if stem.startswith("eval_"):
        return "evaluate"
    return TABLE_STEPS.get(stem, "ingest")


def rerun_text(command: str, run: str | Path) -> str:
    """The command line that re-runs the manifest step `command` on `run`."""
    if command in ("ingest", "subset"):
        return f"aa-viz ingest --out {run} (with the source and options used before)"
    if command == "demo":
        return f"aa-viz demo --out {run}"
    return f"aa-viz {command} {run}"


@dataclass(frozen=True)
class Stale:
    """A stale run file: `artefact` (relative to the run), why, and the manifest step to re-run
    (`command`) before the steps after it."""

    artefact: str
    reason: str
    command: str


def stale_summary(stale: dict[str, Stale], run: str | Path) -> list[str]:
    """One line per cause: the stale files, why, and the command to re-run first."""
    groups: dict[tuple[str, str], list[str]] = {}
    for item in stale.values():
        groups.setdefault((item.reason, item.command), []).append(item.artefact)
    return [
        f"stale: {', '.join(_shorten(names))} ({reason}); re-run `{rerun_text(command, run)}` "
        "and the steps after it"
        for (reason, command), names in groups.items()
    ]


def _shorten(names: list[str], most: int = 6) -> list[str]:
    return names if len(names) <= most else [*names[:most], f"{len(names) - most} more"]


def _validate_manifest(doc: Any, where: str) -> dict[str, Any]:
    def bad(problem: str) -> RunFileError:
        return RunFileError(
            where,
            problem,
            "restore it from a copy, or re-ingest into the run (aa-viz ingest --out RUN) to "
            "start it over",
        )

    if not isinstance(doc, dict):
        raise bad("is not a JSON object")
    steps = doc.setdefault("steps", [])
    if not isinstance(steps, list) or not all(isinstance(s, dict) for s in steps):
        raise bad("has no list of steps")
    for step in steps:
        if not isinstance(step.get("command"), str):
            raise bad("has a step without a command")
        for key in ("writes", "reads"):
            records = step.get(key, {})
            if not isinstance(records, dict) or not all(
                isinstance(r, dict)
                and isinstance(r.get("sha256"), str)
                and isinstance(r.get("size"), int)
                and isinstance(r.get("mtime_ns"), int)
                for r in records.values()
            ):
                raise bad(f"has a step whose {key!r} are not file records")
        if not isinstance(step.get("inputs", {}), dict) or not isinstance(
            step.get("outputs", []), list
        ):
            raise bad("has a step whose inputs or outputs are malformed")
    return doc


def make_folder(folder: Path, label: str, make: Path | None = None) -> None:
    """Make `make` (default `folder`) and its parents; RunFileError naming `label` when `folder`
    is a file or `make` cannot be created."""
    if folder.exists() and not folder.is_dir():
        raise RunFileError(label, "is a file, not a folder", "give a new folder or a run folder")
    try:
        (folder if make is None else make).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RunFileError(
            label,
            f"cannot be created ({err.strerror})",
            "give a folder path whose parents are folders you may write to",
        ) from err


_Write = tuple[int, dict[str, Any]]
"""(index of the manifest step, the file's fingerprint as that step recorded it)."""


def _recorded_writes(steps: list[dict[str, Any]]) -> tuple[dict[str, _Write], int | None]:
    """Each file's latest recorded write, and when the first step that records its writes was
    recorded [ns since the epoch] (None when none does)."""
    latest: dict[str, _Write] = {}
    first_ns = None
    for i, step in enumerate(steps):
        if "writes" in step and isinstance(step.get("recorded_ns"), int):
            first_ns = min(first_ns or step["recorded_ns"], step["recorded_ns"])
        for rel, record in (step.get("writes") or {}).items():
            latest[rel] = (i, record)
    return latest, first_ns


def _forced_reads(steps: list[dict[str, Any]]) -> dict[str, _Write]:
    """The files --force steps read, each as the latest such step found it."""
    adopted: dict[str, _Write] = {}
    for i, step in enumerate(steps):
        if step.get("forced"):
            adopted.update({rel: (i, r) for rel, r in (step.get("reads") or {}).items()})
    return adopted


def _stale_by_reads(
    root: Path, steps: list[dict[str, Any]], latest: dict[str, _Write], disk: dict[str, Stale]
) -> dict[str, Stale]:
    """The recorded files (still on disk, not in `disk`) whose step read a file that is stale or
    has changed since, directly or further up the steps that wrote what it read."""
    causes: dict[int, Stale | None] = {}

    def cause_of(i: int, visiting: frozenset[int]) -> Stale | None:
        if i in causes:
            return causes[i]
        if i in visiting:
            return None
        step = steps[i]
        own = set(step.get("writes") or {})
        found = None
        for rel, record in (step.get("reads") or {}).items():
            if rel in own:
                continue
            if rel in disk:
                found = disk[rel]
                break
            path = root / rel
            if not path.is_file():
                continue
            if not matches(path, record):
                command = step["command"]
                found = Stale(rel, f"{rel} changed after `{command}` read it", command)
                break
            if step.get("forced"):
                continue  # taken as it was, whatever made it
            if rel in latest and latest[rel][0] != i:
                found = cause_of(latest[rel][0], visiting | {i})
                if found is not None:
                    break
        causes[i] = found
        return found

    out: dict[str, Stale] = {}
    for rel, (i, _) in latest.items():
        if rel in disk or not (root / rel).is_file():
            continue
        cause = cause_of(i, frozenset())
        if cause is not None:
            out[rel] = Stale(rel, cause.reason, cause.command)
    return out


class Run:
    """A run folder. `Run.create(path)` makes it; `Run.open(path)` requires it to exist."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._reads: dict[str, tuple[int, int]] = {}  # run file -> (size, mtime_ns) when read
        self._written: set[str] = set()  # run files written since the last recorded step
        self._forced = False  # a stale input was used with --force since the last step
        self._lock_depth = 0
        self._cached: tuple[tuple[int, int, int], dict[str, Any]] | None = None

    @classmethod
    def create(cls, path: str | Path) -> Run:
        run = cls(path)
        make_folder(run.path, f"run folder {str(path)!r}")
        run.sweep()
        return run

    @classmethod
    def open(cls, path: str | Path) -> Run:
        run = cls(path)
        if not run.path.is_dir():
            raise RunError(
                f"run folder {str(path)!r}",
                "is a file, not a folder" if run.path.exists() else "does not exist",
                "give a folder written by `aa-viz ingest` (e.g. runs/NAME) or run ingest first",
            )
        run.sweep()
        return run

    def sweep(self) -> None:
        """Remove what killed processes left: staging folders beside the run, temporary files in
        it (only those no living process holds)."""
        with contextlib.suppress(OSError):
            sweep_staging(self.path)
            remove_debris(self.path)

    def rel(self, path: str | Path) -> str | None:
        """`path` relative to the run folder (posix), or None when it lies outside."""
        try:
            return Path(path).resolve().relative_to(self.path.resolve()).as_posix()
        except (ValueError, OSError):
            return None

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
        self._written.add(target.name)
        return target

    def _table(
        self, name: str, needed_by: str, columns: Iterable[str] | dict | None, note: bool
    ) -> pl.LazyFrame:
        path = self.table_path(name)
        if not path.is_file():
            producer = TABLE_PRODUCERS.get(name, "an earlier command")
            raise RunError(
                f"{path}",
                f"missing (needed by {needed_by})",
                f"run `{producer}` on this run first",
            )
        try:
            schema = pl.read_parquet_schema(path)
        except (pl.exceptions.PolarsError, OSError, ValueError) as err:
            raise RunFileError(
                f"{path}",
                f"is unreadable: truncated or not a Parquet table ({first_line(err)})",
                f"re-run `{rerun_text(producer_of(path.name), self.path)}`",
            ) from err
        if columns is not None:
            required = columns if isinstance(columns, dict) else dict.fromkeys(columns)
            require_columns(schema, required, str(path), check_dtypes=False)
        if note:
            self._note_read(path)
        return pl.scan_parquet(path)

    def scan(
        self, name: str, needed_by: str = "this command", columns: Iterable[str] | None = None
    ) -> pl.LazyFrame:
        """Lazily scan `<name>.parquet`: RunError saying which command writes it when it is
        missing, RunFileError when it is not a readable Parquet table, MissingColumnError when it
        lacks one of `columns`."""
        return self._table(name, needed_by, columns, note=True)

    def read(
        self, name: str, needed_by: str = "this command", columns: Iterable[str] | None = None
    ) -> pl.DataFrame:
        """scan(...) collected; a table whose pages do not decode is a RunFileError too."""
        frame = self.scan(name, needed_by, columns)
        try:
            return frame.collect()
        except (pl.exceptions.PolarsError, OSError) as err:
            raise RunFileError(
                f"{self.table_path(name)}",
                f"does not decode: damaged ({first_line(err)})",
                f"re-run `{rerun_text(producer_of(name + '.parquet'), self.path)}`",
            ) from err

    def check_parquet(self, rel: str, needed_by: str = "this command") -> None:
        """RunFileError unless the run file `rel` (any Parquet file in the run, e.g. an agent's
        metrics) is a readable Parquet table."""
        path = self.path / rel
        try:
            pl.read_parquet_schema(path)
        except (pl.exceptions.PolarsError, OSError, ValueError) as err:
            raise RunFileError(
                f"{path}",
                f"is unreadable (needed by {needed_by}): truncated or not a Parquet table "
                f"({first_line(err)})",
                f"re-run `{rerun_text(producer_of(rel), self.path)}`",
            ) from err

    def _note_read(self, path: Path) -> None:
        rel = self.rel(path)
        if rel is not None:
            with contextlib.suppress(OSError):
                st = path.stat()
                self._reads[rel] = (st.st_size, st.st_mtime_ns)

    def verify_decodes(self, name: str) -> None:
        """Decode every page of `<name>.parquet` (RunFileError when one does not): for tables that
        the manifest cannot vouch for."""
        path = self.table_path(name)
        try:
            pl.scan_parquet(path).select(pl.all().null_count()).collect()
        except (pl.exceptions.PolarsError, OSError) as err:
            raise RunFileError(
                f"{path}",
                f"does not decode: damaged ({first_line(err)})",
                f"re-run `{rerun_text(producer_of(path.name), self.path)}`",
            ) from err

    # --- other artefacts -----------------------------------------------------------------
    def table_sizes(self) -> pl.DataFrame:
        """One row per Parquet table in the run: table, rows, traces (distinct trace_id, or
        null)."""
        rows = []
        for path in sorted(self.path.glob("*.parquet")):
            if path.name.startswith("."):
                continue
            frame = self._table(path.stem, "aa-viz info", None, note=False)
            has_trace = "trace_id" in frame.collect_schema().names()
            traces = pl.col("trace_id").n_unique() if has_trace else pl.lit(None)
            try:
                sizes = frame.select(rows=pl.len(), traces=traces).collect()
            except (pl.exceptions.PolarsError, OSError) as err:
                raise RunFileError(
                    f"{path}",
                    f"does not decode: damaged ({first_line(err)})",
                    f"re-run `{rerun_text(producer_of(path.name), self.path)}`",
                ) from err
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
        path = write_text_atomic(self.path / relpath, json.dumps(_jsonable(data), indent=2) + "\n")
        if relpath != MANIFEST:
            self._written.add(Path(relpath).as_posix())
        return path

    # --- manifest ------------------------------------------------------------------------
    def _read_manifest(self, fresh: bool = False) -> dict[str, Any]:
        path = self.path / MANIFEST
        try:
            st = path.stat()
        except FileNotFoundError:
            return {"steps": []}
        except OSError as err:
            raise RunFileError(str(path), f"cannot be read ({err.strerror})", "check it") from err
        key = (st.st_ino, st.st_size, st.st_mtime_ns)
        if not fresh and self._cached is not None and self._cached[0] == key:
            return self._cached[1]
        try:
            doc = json.loads(path.read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
            raise RunFileError(
                str(path),
                f"is not valid JSON, truncated or edited ({first_line(err)})",
                "restore it from a copy, or re-ingest into the run (aa-viz ingest --out RUN) to "
                "start it over",
            ) from err
        except OSError as err:
            raise RunFileError(str(path), f"cannot be read ({err.strerror})", "check it") from err
        doc = _validate_manifest(doc, str(path))
        self._cached = (key, doc)
        return doc

    def manifest(self) -> dict[str, Any]:
        """manifest.json ({"steps": []} when there is none); RunFileError when it is not valid."""
        return copy.deepcopy(self._read_manifest())

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the run's manifest lock (re-entrant within this Run)."""
        if self._lock_depth:
            self._lock_depth += 1
            try:
                yield
            finally:
                self._lock_depth -= 1
            return
        fd = os.open(self.path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            self._lock_depth = 1
            try:
                yield
            finally:
                self._lock_depth = 0
        finally:
            os.close(fd)

    def make_step(
        self,
        command: str,
        config: Any = None,
        inputs: list[str | Path] | dict[str, str | Path] | None = None,
        counts: Any = None,
        outputs: list[str] | None = None,
        extra: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """One manifest entry: config, versions, input hashes, counts, and the provenance of
        this step: the run files it wrote (since the last recorded step, and `outputs`) and
        read. `inputs` may map the name to record to the file to hash."""
        named = (
            {str(k): Path(v) for k, v in inputs.items()}
            if isinstance(inputs, dict)
            else {str(p): Path(p) for p in inputs or []}
        )
        latest = self._latest_records()
        writes = {}
        for rel in sorted(self._written | self._output_files(outputs or [])):
            path = self.path / rel
            if _tracked(rel) and path.is_file():
                writes[rel] = fingerprint(path, latest.get(rel))
        reads = {}
        for path in named.values():
            rel = self.rel(path)
            if rel is not None and _tracked(rel) and path.is_file():
                self._note_read(path)
        for rel, (size, mtime_ns) in self._reads.items():
            path = self.path / rel
            if rel in writes or not path.is_file():
                continue
            record = fingerprint(path, latest.get(rel))
            if (record["size"], record["mtime_ns"]) != (size, mtime_ns):
                record = {"sha256": "", "size": size, "mtime_ns": mtime_ns}  # changed since read
            reads[rel] = record
        step: dict[str, Any] = {
            "command": command,
            "time": dt.datetime.now().isoformat(timespec="seconds"),
            "config": _jsonable(config),
            "versions": versions(),
            "git_commit": git_commit(),
            "inputs": {
                name: fingerprint(path)["sha256"] for name, path in named.items() if path.is_file()
            },
            "counts": _jsonable(counts),
            "outputs": outputs or [],
        }
        if extra:
            step.update(_jsonable(extra))
        step.update(writes=writes, reads=reads, recorded_ns=time.time_ns())
        if self._forced:
            step["forced"] = True  # its reads are taken as they are (see stale)
        return step

    def record_step(
        self,
        command: str,
        config: Any = None,
        inputs: list[str | Path] | dict[str, str | Path] | None = None,
        counts: Any = None,
        outputs: list[str] | None = None,
        extra: dict[str, Any] | None = None,
    ) -> None:
        """Append one command's entry (config, versions, input hashes, counts, the files it wrote
        and read) to manifest.json, under the run's lock."""
        self._read_manifest()  # a broken manifest fails before anything is hashed
        step = self.make_step(command, config, inputs, counts, outputs, extra)
        with self.locked():
            manifest = copy.deepcopy(self._read_manifest(fresh=True))
            if "created" not in manifest:
                manifest["created"] = dt.datetime.now().isoformat(timespec="seconds")
            manifest.setdefault("steps", []).append(step)
            self.write_json(MANIFEST, manifest)
        self._reads.clear()
        self._written.clear()
        self._forced = False
        with contextlib.suppress(OSError):
            remove_debris(self.path)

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

    # --- provenance ----------------------------------------------------------------------
    def _latest_records(self) -> dict[str, dict[str, Any]]:
        """Per run file the newest record of it (written or read) in the manifest."""
        latest: dict[str, dict[str, Any]] = {}
        for step in self._read_manifest()["steps"]:
            latest.update(step.get("reads") or {})
            latest.update(step.get("writes") or {})
        return latest

    def _output_files(self, outputs: list[str]) -> set[str]:
        """The run files named by a step's `outputs` (relative to the run or to the working
        folder; a folder means every file in it; a model file brings its companions)."""
        files: set[str] = set()
        for item in outputs:
            for candidate in (self.path / str(item), Path(item)):
                rel = self.rel(candidate)
                if rel is not None and candidate.exists():
                    break
            else:
                continue
            if candidate.is_dir():
                files.update(
                    r
                    for p in candidate.rglob("*")
                    if p.is_file() and (r := self.rel(p)) and _tracked(r)
                )
            else:
                files.add(rel)
                if rel.startswith("models/"):
                    files.update(
                        f"models/{p.name}" for p in candidate.parent.glob(f"{candidate.stem}.*")
                    )
        return files

    def tracked_files(self) -> list[str]:
        """The run files that carry provenance: top-level tables, models/ and agents/ files."""
        found = [p.name for p in self.path.glob("*.parquet") if not p.name.startswith(".")]
        for folder in TRACKED_FOLDERS:
            base = self.path / folder
            if base.is_dir():
                found += [
                    rel
                    for p in base.rglob("*")
                    if p.is_file() and _tracked(rel := p.relative_to(self.path).as_posix())
                ]
        return sorted(found)

    def stale(self) -> dict[str, Stale]:
        """The stale run files (relative path -> Stale). Empty for a run whose manifest records
        no files (made by hand, or by an aa-viz before provenance)."""
        steps = self._read_manifest()["steps"]
        latest, first_ns = _recorded_writes(steps)
        if first_ns is None and not latest:
            return {}
        disk = self._changed_on_disk(steps, latest, first_ns)
        out = {**_stale_by_reads(self.path, steps, latest, disk), **disk}
        return dict(sorted(out.items()))

    def _changed_on_disk(
        self, steps: list[dict[str, Any]], latest: dict[str, _Write], first_ns: int | None
    ) -> dict[str, Stale]:
        """The tracked files that are not what their step recorded, or that were written after
        the first recorded step without being recorded; a file a later --force step read as it
        is counts as recorded."""
        adopted = _forced_reads(steps)
        disk: dict[str, Stale] = {}
        for rel in self.tracked_files():
            path = self.path / rel
            if rel in adopted and adopted[rel][0] > latest.get(rel, (-1, None))[0]:
                if matches(path, adopted[rel][1]):
                    continue
            if rel in latest:
                i, record = latest[rel]
                if not matches(path, record):
                    command = steps[i]["command"]
                    disk[rel] = Stale(
                        rel,
                        f"{rel} is not the file `{command}` recorded: a command stopped before "
                        "recording it, or it was changed",
                        command if command not in ("demo", "report") else producer_of(rel),
                    )
            elif first_ns is not None and _mtime_ns(path) > first_ns:
                disk[rel] = Stale(
                    rel,
                    f"{rel} is not recorded in manifest.json: written by a command that did not "
                    "finish?",
                    producer_of(rel),
                )
        return disk

    def check(
        self,
        needed_by: str,
        tables: dict[str, Iterable[str] | None] | None = None,
        optional: dict[str, Iterable[str] | None] | None = None,
        folders: tuple[str, ...] = (),
        force: bool = False,
        stale_ok: bool = False,
    ) -> dict[str, Stale]:
        """What a command does before it writes anything: the manifest must be valid, every table
        of `tables` (and of `optional` that exists) readable with the columns given, and, unless
        `force`, none of them nor any file under (or matching) `folders` ("agents",
        "models/dnn_*") stale: StaleRunError naming the step to re-run. With `force` or
        `stale_ok` stale tables are decoded in full instead (a damaged one is a RunFileError).
        Returns the stale files among those checked; all of them count as read by the step."""
        self._read_manifest()
        names = dict(tables or {})
        names.update({k: v for k, v in (optional or {}).items() if self.has(k)})
        needed = []
        for name, columns in names.items():
            self.scan(name, needed_by, columns)
            needed.append(f"{name}.parquet")
        for folder in folders:
            base = self.path / folder
            found = base.rglob("*") if base.is_dir() else self.path.glob(folder)
            for path in sorted(found):
                rel = self.rel(path)
                if path.is_file() and rel and _tracked(rel):
                    self._note_read(path)
                    needed.append(rel)
        stale = self.stale()
        bad = {rel: stale[rel] for rel in needed if rel in stale}
        if bad and force:
            self._forced = True
        if bad and not (force or stale_ok):
            first = next(iter(bad.values()))
            more = f" (and {len(bad) - 1} more stale files)" if len(bad) > 1 else ""
            raise StaleRunError(
                str(self.path / first.artefact),
                f"is stale: {first.reason}{more}",
                f"re-run `{rerun_text(first.command, self.path)}` and the steps after it, or pass "
                "--force to use the files as they are",
            )
        for rel in bad:
            if rel.endswith(".parquet") and "/" not in rel:
                self.verify_decodes(rel.removesuffix(".parquet"))
        return bad


def _tracked(rel: str) -> bool:
    parts = rel.split("/")
    if any(part.startswith(".") for part in parts):
        return False
    if len(parts) == 1:
        return rel.endswith(".parquet")
    return parts[0] in TRACKED_FOLDERS


def _mtime_ns(path: Path) -> int:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return 0


def first_line(err: BaseException) -> str:
    """The first line of an error's message (at most 200 characters), or its type's name."""
    text = str(err).strip().splitlines()
    return text[0][:200] if text else type(err).__name__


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
