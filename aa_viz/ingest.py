"""Ingest: read a source (highD, OpenACC, generic pairs, synthetic highD, the bundled sample),
extract car-following traces and write them, with the manifest step, into a run folder atomically."""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl
from tqdm import tqdm

from aa_viz.config import FollowingConfig
from aa_viz.errors import OptionError
from aa_viz.following import COUNT_SCHEMA, FollowingResult, extract_following, pairs_from_tracks
from aa_viz.runs import Run, default_run_name
from data_adapters.errors import InvalidValueError
from data_adapters.schema import PairData

SOURCES = ("sample", "highd", "openacc", "pairs", "synthetic")
NEEDS_PATH = ("highd", "openacc", "pairs")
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


def read_highd(path: str | Path, recordings: list[str] | None = None,
               source: str = "highd") -> PairData:
    """PairData of highD-format recordings: validated tracks and their follower/leader pairs."""
    from data_adapters import highd

    rates = highd.read_recording_meta(path, recordings)["frameRate"].unique()
    if rates.len() != 1:
        raise InvalidValueError(
            f"{path}: recordingMeta column 'frameRate'", f"differs between recordings ({rates.to_list()})",
            "ingest recordings of one frame rate together (--recordings)",
        )
    tracks = highd.read_tracks(path, recordings).collect().lazy()  # parsed CSV freed here
    return PairData(
        pairs=pairs_from_tracks(tracks), source=source, hz=float(rates[0]),
        inputs=tuple(highd.input_files(path, recordings)), tracks=tracks,
        attribution=highd.ATTRIBUTION if source == "highd" else SYNTHETIC_ATTRIBUTION,
    )


def read_source(source: str, path: str | Path | None, options: SourceOptions,
                workdir: Path) -> PairData:
    """Call the adapter of `source` (imported here, so each adapter is needed only when used).
    Synthetic data are generated into workdir/synthetic and read as highD."""
    if source not in SOURCES:
        raise OptionError("option --source", f"{source!r} is unknown", f"use one of {', '.join(SOURCES)}")
    if source in NEEDS_PATH and path is None:
        raise OptionError("option --path", f"is required with --source {source}",
                          "give the file or folder to read")
    recordings = list(options.recordings) if options.recordings else None
    if source == "highd":
        return read_highd(path, recordings)  # type: ignore[arg-type]
    if source == "synthetic":
        from data_adapters import synthetic

        folder = workdir / "synthetic"
        synthetic.generate(folder, options.synthetic or synthetic.SyntheticConfig())
        return read_highd(folder, recordings, source="synthetic")
    if source == "openacc":
        from data_adapters import openacc

        return openacc.read(path, options.openacc)  # type: ignore[arg-type]
    if source == "pairs":
        from data_adapters import pairs

        return pairs.read(path, options.pairs)  # type: ignore[arg-type]
    from data_adapters import sample

    return sample.read()


def _publish(staging: Path, out: Path, has_tracks: bool) -> Run:
    """Move every staged entry into `out` (rename, replacing older versions)."""
    run = Run.create(out)
    if not has_tracks:
        run.table_path("tracks").unlink(missing_ok=True)
    for entry in sorted(staging.iterdir()):
        target = out / entry.name
        if target.is_dir():
            shutil.rmtree(target)
        os.replace(entry, target)
    return run


def _summary(result: FollowingResult) -> dict[str, int]:
    following = result.following
    return {"rows": following.height, "traces": following["trace_id"].n_unique(),
            "followers": following.select("recording_id", "follower_id").n_unique()}


def ingest(source: str = "sample", path: str | Path | None = None, out: str | Path | None = None,
           following: FollowingConfig | None = None, options: SourceOptions | None = None,
           progress: bool = False) -> Run:
    """Read `source`, extract traces with `following`, write following.parquet (and
    tracks.parquet where the source has tracks) into `out` (default runs/ingest-<time>), then
    record the manifest step (config, input hashes, counts per filter, attribution). Everything
    is staged in a hidden folder beside `out` and moved in only on success: on any error `out`
    is left as it was. The counts are in `run.last_step("ingest")["counts"]`."""
    cfg = following or FollowingConfig()
    options = options or SourceOptions()
    out = Path(out) if out is not None else Path("runs") / default_run_name("ingest")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    bar = tqdm(total=4, desc=f"ingest {source}", unit="step", disable=not progress)
    try:
        bar.set_postfix_str("reading")
        data = read_source(source, path, options, staging)
        bar.update()
        bar.set_postfix_str("extracting traces")
        result = extract_following(data, cfg)
        bar.update()
        bar.set_postfix_str("writing tables")
        stage = Run(staging)
        outputs = [stage.write_table("following", result.following).name]
        if data.tracks is not None:
            outputs.append(stage.write_table("tracks", data.tracks).name)
        bar.update()
        run = _publish(staging, out, data.tracks is not None)
        inputs = [out / p.relative_to(staging) if p.is_relative_to(staging) else p
                  for p in map(Path, data.inputs)]
        bar.set_postfix_str("hashing inputs")
        run.record_step(
            "ingest", config={"following": cfg, "source": source, "path": path, "options": options},
            inputs=inputs, counts=result.counts.to_dicts(), outputs=outputs,
            extra={"source": data.source, "hz": data.hz, "attribution": data.attribution,
                   "summary": _summary(result)},
        )
        bar.update()
    finally:
        bar.close()
        shutil.rmtree(staging, ignore_errors=True)
    return run


def markdown_table(frame: pl.DataFrame) -> str:
    """A whole table as Markdown text, every row and column shown."""
    with pl.Config(tbl_rows=-1, tbl_cols=-1, tbl_hide_column_data_types=True,
                   tbl_hide_dataframe_shape=True, tbl_formatting="ASCII_MARKDOWN",
                   tbl_width_chars=400, fmt_str_lengths=200):
        return str(frame)


def counts_table(counts: pl.DataFrame | list[dict]) -> str:
    """The per-filter counts (a FollowingResult.counts, or the manifest's list) as Markdown."""
    if isinstance(counts, list):
        counts = pl.DataFrame(counts, schema=COUNT_SCHEMA)
    return markdown_table(counts)
