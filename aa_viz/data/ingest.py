"""Ingest: read a source (highD, OpenACC, generic pairs, synthetic highD, the bundled sample),
extract car-following traces and write them into a run folder atomically, with the manifest step."""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import shutil
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import polars as pl

from aa_viz.config import FollowingConfig
from aa_viz.data.extract import COUNT_SCHEMA, FollowingResult, extract_batches
from aa_viz.errors import OptionError, RunFileError
from aa_viz.progress import Progress
from aa_viz.runs import MANIFEST, QUARANTINE_PREFIX, Run, default_run_name, make_folder
from aa_viz.runs.staging import STAGING_LOCK, staging_folder
from data_adapters.errors import InvalidValueError
from data_adapters.pairing import pairs_from_tracks
from data_adapters.schema import PairData

SOURCES = ("sample", "highd", "openacc", "pairs", "synthetic")
NEEDS_PATH = ("highd", "openacc", "pairs")
WINDOW_DEFAULTS = {"sample": 20.0, "openacc": 20.0}
"""[s] max_duration_s used for these sources when the user leaves it unset: OpenACC's test-track
runs last minutes each, while highD traces last ~10-25 s in view; 20-s windows give trace labels
and train/val/test splits that behave like highD's. Our choice."""
SYNTHETIC_ATTRIBUTION = (
    "Synthetic highD-format data from aa-viz's micro-simulation (data_adapters.synthetic); "
    "not measured traffic."
)


@dataclass(frozen=True)
class SourceOptions:
    """Per-source settings; each is None for the adapter's defaults."""

    recordings: tuple[str, ...] | None = None
    """highD recording ids to read ("01", "02"); None: every recording in the folder."""
    openacc: Any = None
    """data_adapters.openacc.OpenACCConfig for --source openacc."""
    pairs: Any = None
    """data_adapters.pairs.PairsSpec for --source pairs."""
    synthetic: Any = None
    """data_adapters.synthetic.SyntheticConfig for --source synthetic."""


BATCH_RECORDINGS = 4
"""highD recordings read and extracted together: bounds memory to a few recordings' tracks
(~1 GB for 4 full-length ones) while polars still has enough rows to use every core. Our choice."""


def _frame_rate(path: str | Path, recordings: list[str] | None) -> float:
    """[Hz] the one frame rate of the chosen recordings (InvalidValueError when they differ)."""
    from data_adapters import highd

    rates = highd.read_recording_meta(path, recordings)["frameRate"].unique()
    if rates.len() != 1:
        raise InvalidValueError(
            f"{path}: recordingMeta column 'frameRate'",
            f"differs between recordings ({rates.to_list()})",
            "ingest recordings of one frame rate together (--recordings)",
        )
    return float(rates[0])


def read_highd(
    path: str | Path,
    recordings: list[str] | None = None,
    source: str = "highd",
    keep_tracks: bool = True,
) -> PairData:
    """PairData of highD-format recordings: validated tracks and their follower/leader pairs.
    keep_tracks=False: no `tracks` (following alone), so the lateral columns only they use
    (y, height) are not read at all."""
    from data_adapters import highd

    hz = _frame_rate(path, recordings)
    tracks = highd.read_tracks(path, recordings, lateral=keep_tracks)  # parsed, checked
    return _with_pairs(path, recordings, source, hz, tracks, keep_tracks)


def _with_pairs(
    path: str | Path,
    recordings: list[str] | None,
    source: str,
    hz: float,
    tracks: pl.LazyFrame,
    keep_tracks: bool,
) -> PairData:
    """The PairData of `tracks` (read from `recordings`), with their pairs made here."""
    from data_adapters import highd

    return PairData(
        pairs=pairs_from_tracks(tracks),
        source=source,
        hz=hz,
        inputs=tuple(highd.input_files(path, recordings)),
        tracks=tracks if keep_tracks else None,
        attribution=highd.ATTRIBUTION if source == "highd" else SYNTHETIC_ATTRIBUTION,
    )


def read_highd_batches(
    path: str | Path,
    recordings: list[str] | None = None,
    source: str = "highd",
    keep_tracks: bool = True,
) -> Iterator[PairData]:
    """read_highd of BATCH_RECORDINGS recordings at a time (for extract_batches),
    once all the chosen recordings are known to share one frame rate. The next batch's CSVs
    are parsed and checked in a thread while the caller works on this one, which is converted
    and paired here, in the caller's thread: the two threads share the work (polars releases
    the GIL, so both cores work)."""
    from data_adapters import highd

    recs = highd.select_recordings(path, recordings)
    batches = [recs[i : i + BATCH_RECORDINGS] for i in range(0, len(recs), BATCH_RECORDINGS)]
    with ThreadPoolExecutor(max_workers=1) as reader:

        def read(batch: list[str]) -> Future[highd.ParsedTracks]:
            return reader.submit(highd.parse_tracks, path, batch, keep_tracks)

        ahead = read(batches[0])
        hz = _frame_rate(path, recs)  # while the first batch is read
        for batch, upcoming in zip(batches, [*batches[1:], None], strict=True):
            parsed = ahead.result()
            if upcoming is not None:
                ahead = read(upcoming)
            tracks = highd.convert_tracks(parsed)
            del parsed
            yield _with_pairs(path, batch, source, hz, tracks, keep_tracks)
            del tracks  # free this batch before waiting for the next


def read_source(
    source: str, path: str | Path | None, options: SourceOptions, workdir: Path
) -> Iterator[PairData]:
    """Call the adapter of `source` (imported here, so each adapter is needed only when used);
    highD-format sources come in batches of recordings, the others as one PairData.
    Synthetic data are generated into workdir/synthetic and read as highD."""
    if source not in SOURCES:
        raise OptionError(
            "option --source", f"{source!r} is unknown", f"use one of {', '.join(SOURCES)}"
        )
    if source in NEEDS_PATH and path is None:
        raise OptionError(
            "option --path",
            f"is required with --source {source}",
            "give the file or folder to read",
        )
    recordings = list(options.recordings) if options.recordings else None
    if source == "highd":
        return read_highd_batches(path, recordings)  # type: ignore[arg-type]
    if source == "synthetic":
        from data_adapters import synthetic

        folder = workdir / "synthetic"
        synthetic.generate(folder, options.synthetic or synthetic.SyntheticConfig())
        return read_highd_batches(folder, recordings, source="synthetic")
    if source == "openacc":
        from data_adapters import openacc

        return iter([openacc.read(path, options.openacc)])  # type: ignore[arg-type]
    if source == "pairs":
        from data_adapters import pairs

        return iter([pairs.read(path, options.pairs)])  # type: ignore[arg-type]
    from data_adapters import sample

    return iter([sample.read()])


def _keeping(batches: Iterator[PairData], seen: list[PairData]) -> Iterator[PairData]:
    """The batches, each also appended to `seen` (for its inputs, attribution and tracks, which
    are computed here so that the parsed CSV behind them is freed with the batch)."""
    for data in batches:
        seen.append(
            replace(
                data,
                pairs=pl.LazyFrame(),
                tracks=None if data.tracks is None else data.tracks.collect().lazy(),
            )
        )
        yield data


def _merged(seen: list[PairData]) -> PairData:
    """One PairData describing every batch read: all their inputs and tracks."""
    tracks = pl.concat([d.tracks for d in seen]) if seen[0].tracks is not None else None
    return replace(seen[0], inputs=tuple(p for d in seen for p in d.inputs), tracks=tracks)


DOWNSTREAM = (
    "tags.parquet",
    "trace_styles.parquet",
    "style_summary.parquet",
    "splits.parquet",
    "eval_*.parquet",
    "rollouts.parquet",
    "regressor_history_*.parquet",
    "training_metrics.parquet",
    "models",
    "agents",
    "recordings",
    "figures",
    "replay",
    "report.html",
    "results.json",
)
"""What a run holds besides its ingested data: everything made from `following` or `tracks`,
which a re-ingest moves to RUN/stale-<time>/."""
REPLACED = ("following.parquet", "tracks.parquet", "synthetic")
"""What ingest writes (its previous versions join the quarantined artefacts)."""


def _downstream(out: Path) -> list[Path]:
    found: dict[Path, None] = {}
    for pattern in DOWNSTREAM:
        for path in sorted(out.glob(pattern)):
            found[path] = None
    return list(found)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _quarantine(out: Path) -> Path | None:
    """Move the run's downstream artefacts, with its previous data and a copy of its manifest
    (together a run folder of their own), to OUT/stale-<time>/; None when there are none. Each
    move is one rename: a kill midway leaves the moved ones there and the others in place, both
    consistent with the manifest."""
    entries = _downstream(out)
    if not entries:
        return None
    folder = out / f"{QUARANTINE_PREFIX}{dt.datetime.now():%Y%m%d-%H%M%S}"
    suffix = 1
    while folder.exists():
        suffix += 1
        folder = out / f"{QUARANTINE_PREFIX}{dt.datetime.now():%Y%m%d-%H%M%S}-{suffix}"
    folder.mkdir()
    if (out / MANIFEST).is_file():
        shutil.copy2(out / MANIFEST, folder / MANIFEST)
    for entry in [*entries, *(out / name for name in REPLACED if (out / name).exists())]:
        os.replace(entry, folder / entry.name)
    return folder


def _publish(staging: Path, out: Path, step: dict[str, Any], has_tracks: bool) -> Run:
    """Move the staged tables into `out` together with their manifest step.

    A new (or empty) `out`: the staging folder, manifest included, becomes `out` in one rename.
    An existing one: under the run's manifest lock, the artefacts the new data make stale are
    quarantined, the manifest (its history plus this step) is replaced, then each staged entry
    (rename, replacing the older version); a kill in between leaves tables that do not match the
    manifest, which every command then reports as stale."""
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        stage = Run(staging)
        manifest = {"created": dt.datetime.now().isoformat(timespec="seconds"), "steps": [step]}
        stage.write_json(MANIFEST, manifest)
        os.chmod(staging, 0o777 & ~_umask())  # mkdtemp makes 0700; a run folder is a plain one
        with contextlib.suppress(OSError):
            out.rmdir()
        try:
            os.rename(staging, out)
        except OSError:  # another process made `out` meanwhile: publish into it as below
            (staging / MANIFEST).unlink(missing_ok=True)
        else:
            (out / STAGING_LOCK).unlink(missing_ok=True)  # (a stray one is swept: Run.sweep)
            return Run(out)
    run = Run.create(out)
    with run.locked():
        try:
            manifest = run.manifest()
        except RunFileError:  # re-ingest is how a broken run starts over: keep the bad one aside
            os.replace(out / MANIFEST, out / f"{MANIFEST}.invalid")
            manifest = {"steps": []}
        quarantined = _quarantine(out)
        if quarantined is not None:
            step["quarantined"] = {
                "folder": quarantined.name,
                "entries": sorted(p.name for p in quarantined.iterdir() if p.name != MANIFEST),
            }
        manifest.setdefault("created", dt.datetime.now().isoformat(timespec="seconds"))
        manifest.setdefault("steps", []).append(step)
        run.write_json(MANIFEST, manifest)
        if not has_tracks:
            run.table_path("tracks").unlink(missing_ok=True)
        for entry in sorted(staging.iterdir()):
            if entry.name == STAGING_LOCK:
                continue
            target = out / entry.name
            if target.is_dir():
                shutil.rmtree(target)
            os.replace(entry, target)
    return run


def _summary(result: FollowingResult) -> dict[str, int]:
    following = result.following
    return {
        "rows": following.height,
        "traces": following["trace_id"].n_unique(),
        "followers": following.select("recording_id", "follower_id").n_unique(),
    }


def source_following(source: str, cfg: FollowingConfig) -> FollowingConfig:
    """`cfg` with the source's max_duration_s (WINDOW_DEFAULTS) where it is unset (None)."""
    if cfg.max_duration_s is None and source in WINDOW_DEFAULTS:
        return replace(cfg, max_duration_s=WINDOW_DEFAULTS[source])
    return cfg


def ingest(
    source: str = "sample",
    path: str | Path | None = None,
    out: str | Path | None = None,
    following: FollowingConfig | None = None,
    options: SourceOptions | None = None,
    progress: bool = False,
) -> Run:
    """Read `source`, extract traces with `following`, write following.parquet (and
    tracks.parquet where the source has tracks) into `out` (default runs/ingest-<time>), then
    record the manifest step (config with the max_duration_s used, input hashes, counts per
    filter, attribution). Everything is staged in a hidden folder beside `out` and moved in only
    on success, with the manifest (see _publish): on any error `out` is left as it was. Into an
    existing run, the artefacts made from its previous data are moved to OUT/stale-<time>/
    (the step's "quarantined"). The counts are in `run.last_step("ingest")["counts"]`."""
    cfg = source_following(source, following or FollowingConfig())
    options = options or SourceOptions()
    out = _output_folder(out)
    bar = Progress(total=4, desc=f"ingest {source}", unit="steps", enabled=progress)
    try:
        with staging_folder(out) as staging:
            bar.set_postfix_str("reading")
            seen: list[PairData] = []
            batches = _keeping(read_source(source, path, options, staging), seen)
            bar.update()
            bar.set_postfix_str("extracting traces")
            result = extract_batches(batches, cfg)
            bar.update()
            bar.set_postfix_str("writing tables")
            stage = Run(staging)
            outputs = [stage.write_table("following", result.following).name]
            data = _merged(seen)
            if data.tracks is not None:
                outputs.append(stage.write_table("tracks", data.tracks).name)
            bar.update()
            bar.set_postfix_str("hashing inputs")
            inputs = {
                str(out / p.relative_to(staging) if p.is_relative_to(staging) else p): p
                for p in map(Path, data.inputs)
            }
            step = stage.make_step(
                "ingest",
                config={"following": cfg, "source": source, "path": path, "options": options},
                inputs=inputs,
                counts=result.counts.to_dicts(),
                outputs=outputs,
                extra={
                    "source": data.source,
                    "hz": data.hz,
                    "attribution": data.attribution,
                    "summary": _summary(result),
                },
            )
            run = _publish(staging, out, step, data.tracks is not None)
            bar.update()
    finally:
        bar.close()
    return run


def _output_folder(out: str | Path | None) -> Path:
    """--out as a folder whose parent exists (default runs/ingest-<time>); RunFileError when it
    is a file or its parent cannot be made."""
    out = Path(out) if out is not None else Path("runs") / default_run_name("ingest")
    make_folder(out, f"--out {out}", make=out.parent)
    return out


def markdown_table(frame: pl.DataFrame) -> str:
    """A whole table as Markdown text, every row and column shown."""
    with pl.Config(
        tbl_rows=-1,
        tbl_cols=-1,
        tbl_hide_column_data_types=True,
        tbl_hide_dataframe_shape=True,
        tbl_formatting="ASCII_MARKDOWN",
        tbl_width_chars=400,
        fmt_str_lengths=200,
    ):
        return str(frame)


def counts_table(counts: pl.DataFrame | list[dict]) -> str:
    """The per-filter counts (a FollowingResult.counts, or the manifest's list) as Markdown."""
    if isinstance(counts, list):
        counts = pl.DataFrame(counts, schema=COUNT_SCHEMA)
    return markdown_table(counts)
