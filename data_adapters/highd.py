"""highD reader: the release-1.0 layout (XX_tracks.csv, XX_tracksMeta.csv, XX_recordingMeta.csv)
turned into the canonical TRACKS table, with every value validated and bad input named."""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from data_adapters.bounds import (
    ACCELERATION,
    FRAME_RATE,
    LENGTH,
    POSITION,
    SPEED,
    WIDTH,
    Bound,
    check_columns,
)
from data_adapters.errors import (
    DtypeError,
    DuplicateKeyError,
    InputError,
    InvalidValueError,
    MissingColumnError,
    MissingFileError,
    TimeOrderError,
    raise_first,
)
from data_adapters.schema import TRACKS
from data_adapters.segments import new_segment

ATTRIBUTION = (
    "highD dataset (Krajewski et al. 2018, https://www.highd-dataset.com), "
    "non-commercial research use; cite the highD paper."
)

# XX_tracks.csv, the official columns and their types (ids: 0 = no such neighbour).
TRACKS_CSV: dict[str, pl.DataType] = {
    "frame": pl.Int64,
    "id": pl.Int64,
    "x": pl.Float64,  # [m] upper-left corner of the bounding box, image axes
    "y": pl.Float64,  # [m]
    "width": pl.Float64,  # [m] length along the road
    "height": pl.Float64,  # [m] vehicle width
    "xVelocity": pl.Float64,  # [m/s] along the image axes
    "yVelocity": pl.Float64,  # [m/s]
    "xAcceleration": pl.Float64,  # [m/s^2] along the image axes
    "yAcceleration": pl.Float64,  # [m/s^2]
    "frontSightDistance": pl.Float64,  # [m]
    "backSightDistance": pl.Float64,  # [m]
    "dhw": pl.Float64,  # [m]; 0 = undefined
    "thw": pl.Float64,  # [s]; 0 = undefined
    "ttc": pl.Float64,  # [s]; 0 = undefined
    "precedingXVelocity": pl.Float64,  # [m/s]
    "precedingId": pl.Int64,
    "followingId": pl.Int64,
    "leftPrecedingId": pl.Int64,
    "leftAlongsideId": pl.Int64,
    "leftFollowingId": pl.Int64,
    "rightPrecedingId": pl.Int64,
    "rightAlongsideId": pl.Int64,
    "rightFollowingId": pl.Int64,
    "laneId": pl.Int32,
}
# The tracks columns this reader uses; only these are parsed into memory.
USED = (
    "frame",
    "id",
    "x",
    "y",
    "width",
    "height",
    "xVelocity",
    "xAcceleration",
    "dhw",
    "thw",
    "ttc",
    "precedingId",
    "laneId",
)
LATERAL = ("y", "height")  # only TRACKS' y and width need these (not car-following)
# Columns that enter a computation and must be finite.
FINITE = ("x", "y", "width", "height", "xVelocity", "xAcceleration")
VELOCITY = Bound(
    "velocity along the image x axis",
    "m/s",
    -SPEED.high,
    SPEED.high,
    "signed by the driving direction (negative toward -x); its size is a speed, see bounds.SPEED",
)
X_ACCELERATION = Bound(
    "acceleration along the image x axis",
    "m/s^2",
    ACCELERATION.low,
    ACCELERATION.high,
    "signed by the driving direction; see bounds.ACCELERATION",
)
# The plausible range of each used column (bounding-box width is the length along the road,
# height the vehicle width).
BOUNDS: dict[str, Bound] = {
    "x": POSITION,
    "y": POSITION,
    "width": LENGTH,
    "height": WIDTH,
    "xVelocity": VELOCITY,
    "xAcceleration": X_ACCELERATION,
}

TRACKS_META_CSV: dict[str, pl.DataType] = {
    "id": pl.Int64,
    "width": pl.Float64,
    "height": pl.Float64,
    "initialFrame": pl.Int64,
    "finalFrame": pl.Int64,
    "numFrames": pl.Int64,
    "class": pl.String,  # "Car" | "Truck"
    "drivingDirection": pl.Int32,  # 1: toward -x, 2: toward +x
    "traveledDistance": pl.Float64,
    "minXVelocity": pl.Float64,
    "maxXVelocity": pl.Float64,
    "meanXVelocity": pl.Float64,
    "minDHW": pl.Float64,
    "minTHW": pl.Float64,
    "minTTC": pl.Float64,
    "numLaneChanges": pl.Int32,
}
RECORDING_META_CSV: dict[str, pl.DataType] = {
    "id": pl.Int64,
    "frameRate": pl.Float64,  # [Hz]
    "locationId": pl.Int64,
    "speedLimit": pl.Float64,
    "month": pl.String,
    "weekDay": pl.String,
    "startTime": pl.String,
    "duration": pl.Float64,
    "totalDrivenDistance": pl.Float64,
    "totalDrivenTime": pl.Float64,
    "numVehicles": pl.Int64,
    "numCars": pl.Int64,
    "numTrucks": pl.Int64,
    "upperLaneMarkings": pl.String,
    "lowerLaneMarkings": pl.String,
}
KINDS = ("tracks", "tracksMeta", "recordingMeta")


# --- files -------------------------------------------------------------------------------
def list_recordings(path: str | Path) -> list[str]:
    """The recording ids ("01", "02", ...) that have an XX_tracks.csv in the folder `path`."""
    folder = Path(path)
    if not folder.is_dir():
        raise MissingFileError(
            f"highD folder {str(folder)!r}",
            "does not exist or is not a folder",
            "pass --path pointing at highD's data/ folder (the one holding 01_tracks.csv)",
        )
    ids = sorted(p.name.removesuffix("_tracks.csv") for p in folder.glob("*_tracks.csv"))
    if not ids:
        raise MissingFileError(
            f"highD folder {str(folder)!r}",
            "holds no XX_tracks.csv file",
            "pass the folder that holds 01_tracks.csv, 01_tracksMeta.csv, 01_recordingMeta.csv",
        )
    return ids


def select_recordings(path: str | Path, recordings: list[str] | None = None) -> list[str]:
    """Recording ids to read: all when `recordings` is None; "1" and 1 both mean "01"."""
    available = list_recordings(path)
    if recordings is None:
        return available
    chosen = [str(r).strip().zfill(2) for r in recordings]
    for rec in chosen:
        if rec not in available:
            raise MissingFileError(
                f"{Path(path) / f'{rec}_tracks.csv'}",
                f"recording {rec!r} is not in the folder",
                f"choose among {', '.join(available)}",
            )
    return list(dict.fromkeys(chosen))


def recording_files(path: str | Path, rec: str) -> dict[str, Path]:
    """The three files of one recording; MissingFileError names a missing companion file."""
    files = {kind: Path(path) / f"{rec}_{kind}.csv" for kind in KINDS}
    for kind, file in files.items():
        if not file.is_file():
            raise MissingFileError(
                str(file),
                f"missing (every XX_tracks.csv needs its {rec}_{kind}.csv beside it)",
                "copy the complete highD recording (tracks, tracksMeta, recordingMeta) into the "
                "folder",
            )
    return files


def input_files(path: str | Path, recordings: list[str] | None = None) -> list[Path]:
    """Every file the chosen recordings are read from, for the manifest's hashes."""
    recs = select_recordings(path, recordings)
    return [f for rec in recs for f in recording_files(path, rec).values()]


# --- parsing -----------------------------------------------------------------------------
def _header(file: Path, expected: dict[str, pl.DataType]) -> list[str]:
    """The file's column names; MissingColumnError names a missing or misspelt one."""
    with open(file, encoding="utf-8", errors="replace") as f:
        header = [name.strip().lstrip("\ufeff") for name in f.readline().rstrip("\r\n").split(",")]
    for name in expected:
        if name not in header:
            near = difflib.get_close_matches(name, header, n=1)
            hint = f" (found {near[0]!r}: misspelt?)" if near else ""
            raise MissingColumnError(
                f"{file}: column {name!r}",
                f"missing{hint}",
                f"the header must hold the official highD columns: {', '.join(expected)}",
            )
    return header


def _scan(
    file: Path,
    expected: dict[str, pl.DataType],
    columns: tuple[str, ...] | None = None,
    as_text: bool = False,
) -> pl.LazyFrame:
    """Lazy scan with explicit dtypes (unknown extra columns as text), with `line` = file line."""
    header = _header(file, expected)
    schema = {n: pl.String if as_text else expected.get(n, pl.String) for n in header}
    lf = pl.scan_csv(
        file, schema=schema, row_index_name="line", row_index_offset=2, low_memory=True
    )
    return lf.select(["line", *(columns or expected)])


def _bad_value(
    file: Path, expected: dict[str, pl.DataType], columns: tuple[str, ...] | None, err: Exception
) -> InputError:
    """Name the column and line of the first value that does not parse as its dtype."""
    try:
        text = _scan(file, expected, columns, as_text=True).collect()
    except pl.exceptions.PolarsError:
        return DtypeError(
            str(file),
            f"is not a well-formed CSV ({str(err).splitlines()[0]})",
            "check that every row has as many comma-separated fields as the header",
        )
    for name in columns or expected:
        parsed = pl.col(name).str.strip_chars().cast(expected[name], strict=False)
        bad = text.filter(pl.col(name).is_not_null() & parsed.is_null())
        if bad.height:
            value, line = bad[name][0], bad["line"][0]
            return DtypeError(
                f"{file}: column {name!r}, line {line}",
                f"value {value!r} is not {expected[name]}",
                "fix or remove that row; highD files hold numbers only, except class and the meta "
                "text",
            )
    return DtypeError(
        str(file),
        f"could not be parsed as CSV ({str(err).splitlines()[0]})",
        "check that the file is a complete, comma-separated highD file",
    )


def _collect_file(
    file: Path, expected: dict[str, pl.DataType], columns: tuple[str, ...] | None = None
) -> pl.DataFrame:
    """Parse one file; a value of the wrong type or a ragged row raises DtypeError naming it."""
    try:
        return _scan(file, expected, columns).collect()
    except pl.exceptions.NoDataError as err:
        raise InvalidValueError(str(file), "is empty", "copy the complete file again") from err
    except pl.exceptions.PolarsError as err:
        raise _bad_value(file, expected, columns, err) from err


def _check_filled(
    frame: pl.DataFrame, files: list[Path], columns: tuple[str, ...], finite: tuple[str, ...]
) -> None:
    """InvalidValueError naming the first empty (null) value, or NaN/inf in a `finite` column.
    `frame` holds the rows of `files` (column `rec` indexes them when there are several).
    Columns keep their null count and a finite sum has no NaN/inf term, so only a column that
    fails one of those two is searched row by row."""

    def bad(name: str) -> pl.Expr:
        return pl.col(name).is_null() | (~pl.col(name).is_finite() if name in finite else False)

    nulls = frame.select(columns).null_count().row(0, named=True)
    summed = [c for c in columns if c in finite]
    sums = frame.select(summed).sum().row(0, named=True) if summed else {}
    for name in (c for c in columns if nulls[c] or not math.isfinite(sums.get(c, 0.0))):
        count = frame.select(bad(name).sum()).item()
        if not count:  # the sum overflowed: every value is finite
            continue
        raise_first(
            frame,
            bad(name),
            lambda row, name=name, count=count: InvalidValueError(
                f"{files[row.get('rec', 0)]}: column {name!r}, line {row['line']}",
                f"{'is empty' if row[name] is None else f'is {row[name]}'} ({count} such rows)",
                "remove or repair those rows; every value must be a finite number",
            ),
        )


# --- meta --------------------------------------------------------------------------------
def read_recording_meta(path: str | Path, recordings: list[str] | None = None) -> pl.DataFrame:
    """One row per recording (official columns) plus `recording_id`; frameRate must be > 0."""
    frames = []
    for rec in select_recordings(path, recordings):
        file = recording_files(path, rec)["recordingMeta"]
        meta = _collect_file(file, RECORDING_META_CSV)
        _check_filled(meta, [file], ("id", "frameRate"), ("frameRate",))
        if meta.height != 1 or meta["frameRate"][0] <= 0:
            raise InvalidValueError(
                f"{file}: column 'frameRate'",
                "must be one row with a positive frame rate [Hz]",
                "copy the recording's original recordingMeta file (highD: one row, frameRate 25)",
            )
        if not FRAME_RATE.holds(meta["frameRate"][0]):
            raise InvalidValueError(
                f"{file}: column 'frameRate', line 2",
                f"{meta['frameRate'][0]:g} Hz is outside the plausible range "
                f"{FRAME_RATE.describe()}",
                "give the frame rate in Hz (highD: 25)",
            )
        frames.append(meta.drop("line").with_columns(recording_id=pl.lit(rec)))
    return pl.concat(frames)


def read_meta(path: str | Path, recordings: list[str] | None = None) -> pl.DataFrame:
    """One row per vehicle: the official tracksMeta columns plus `recording_id` and the
    recording's `frameRate` [Hz]. class must be set; drivingDirection 1 or 2."""
    rates = read_recording_meta(path, recordings).select("recording_id", "frameRate")
    frames = []
    for rec in rates["recording_id"]:
        file = recording_files(path, rec)["tracksMeta"]
        meta = _collect_file(file, TRACKS_META_CSV)
        _check_filled(meta, [file], ("id", "class", "drivingDirection"), ())
        raise_first(
            meta,
            ~pl.col("drivingDirection").is_in([1, 2]),
            lambda row, file=file: InvalidValueError(
                f"{file}: column 'drivingDirection', line {row['line']}",
                f"is {row['drivingDirection']}, expected 1 (toward -x) or 2 (toward +x)",
                "copy the recording's original tracksMeta file",
            ),
        )
        raise_first(
            meta,
            pl.col("id").is_duplicated(),
            lambda row, file=file: DuplicateKeyError(
                f"{file}: column 'id', line {row['line']}",
                f"vehicle {row['id']} is listed more than once",
                "keep one row per vehicle id",
            ),
        )
        frames.append(meta.drop("line").with_columns(recording_id=pl.lit(rec)))
    return pl.concat(frames).join(rates, on="recording_id", how="left")


# --- tracks ------------------------------------------------------------------------------
def _load_raw(path: str | Path, recs: list[str], columns: tuple[str, ...]) -> pl.DataFrame:
    """The tracks `columns` of every chosen recording, parsed in parallel; `rec` = index."""
    files = [recording_files(path, rec)["tracks"] for rec in recs]
    plans = [
        _scan(f, TRACKS_CSV, columns).with_columns(rec=pl.lit(i, pl.Int32))
        for i, f in enumerate(files)
    ]
    try:
        return pl.concat(plans).collect().rechunk()
    except pl.exceptions.PolarsError as err:
        for file in files:  # error path only: find the file and line that failed
            _collect_file(file, TRACKS_CSV, columns)
        raise DtypeError(
            f"highD folder {str(path)!r}",
            f"could not be read ({str(err).splitlines()[0]})",
            "check that every XX_tracks.csv is a complete highD file",
        ) from err


def _segment_starts(raw: pl.DataFrame) -> pl.Series:
    """Flags of the rows that start a segment of one vehicle's rows (highD: one segment per
    vehicle)."""
    return raw.select(new_segment("rec", "id")).to_series()


def _vehicles(raw: pl.DataFrame, starts: pl.Series, meta: pl.DataFrame) -> pl.DataFrame:
    """One row per segment of one vehicle's rows: rec, id, line (the segment's first), and the
    meta columns the tracks need (null where the vehicle has no tracksMeta row)."""
    meta = meta.select(
        rec="recording_index",
        id="id",
        recording_id="recording_id",
        vehicle_class=pl.col("class").str.to_lowercase(),
        direction="drivingDirection",
        frame_rate="frameRate",
    )
    segments = raw.select("rec", "id", "line").filter(starts)
    return segments.join(meta, on=["rec", "id"], how="left", maintain_order="left")


def _order_checks(raw: pl.DataFrame, vehicles: pl.DataFrame) -> tuple[pl.Expr, pl.Expr]:
    """Boolean row expressions (duplicate (id, frame), frame going backwards within an id).
    Adjacent-row tests when each vehicle's rows are contiguous (highD's layout), else per group."""
    if vehicles.height == vehicles.select("rec", "id").n_unique():
        same = (pl.col("rec") == pl.col("rec").shift(1)) & (pl.col("id") == pl.col("id").shift(1))
        same = same.fill_null(False)
        return (
            same & (pl.col("frame") == pl.col("frame").shift(1)),
            same & (pl.col("frame") < pl.col("frame").shift(1)),
        )
    key = pl.col("rec").cast(pl.Int64) * (1 << 40) + pl.col("id")
    return (
        ~pl.struct(key, "frame").is_first_distinct(),
        (pl.col("frame").diff().over(key) < 0).fill_null(False),
    )


def _check_tracks(
    raw: pl.DataFrame, vehicles: pl.DataFrame, files: list[Path], columns: tuple[str, ...]
) -> None:
    """Aggregate passes over the parsed tracks; on a problem, name the file, column and line."""
    _check_filled(raw, files, columns, FINITE)
    check_columns(
        raw,
        {c: b for c, b in BOUNDS.items() if c in columns},
        lambda row, name: f"{files[row['rec']]}: column {name!r}, line {row['line']}",
        _bounds_fix,
    )
    dup, back = _order_checks(raw, vehicles)
    flags = raw.select(dup=dup.any(), back=back.any()).row(0)
    for flag, expr, cls, problem, fix in (
        (
            flags[0],
            dup,
            DuplicateKeyError,
            "repeats an earlier row's (id, frame)",
            "keep one row per (id, frame)",
        ),
        (
            flags[1],
            back,
            TimeOrderError,
            "frame goes backwards",
            "sort the file by id, then frame (highD's own order)",
        ),
    ):
        if flag:
            raise_first(
                raw,
                expr,
                lambda row, cls=cls, problem=problem, fix=fix: cls(
                    f"{files[row['rec']]}: line {row['line']} (id {row['id']}, "
                    f"frame {row['frame']})",
                    problem,
                    fix,
                ),
            )
    raise_first(
        vehicles,
        pl.col("recording_id").is_null(),
        lambda row: InvalidValueError(
            f"{files[row['rec']]}: column 'id', line {row['line']}",
            f"vehicle {row['id']} has no row in its tracksMeta file",
            "use the tracksMeta file that belongs to this tracks file",
        ),
    )


def _bounds_fix(column: str, bound: Bound, low: float, high: float) -> str:
    """What to do about a highD value outside its plausible range (with a km/h hint)."""
    if bound is VELOCITY and SPEED.holds(max(abs(low), abs(high)) / 3.6):
        return (
            f"speeds up to {max(abs(low), abs(high)):g} m/s: is the column in km/h? highD files "
            "hold m/s, convert it"
        )
    return (
        "repair or remove that row; highD files hold SI values (m, m/s, m/s^2), lengths and "
        "widths > 0"
    )


def _repeated(values: pl.Series, lengths: np.ndarray) -> pl.Expr:
    """A column holding each segment's value (one per segment, no nulls) over its `lengths`
    rows."""
    if values.dtype == pl.String:  # repeat the segment index (numpy), gather the strings once
        return pl.lit(values.gather(np.repeat(np.arange(values.len(), dtype=np.uint32), lengths)))
    return pl.lit(pl.Series(np.repeat(values.to_numpy(), lengths), dtype=values.dtype))


def _to_tracks(raw: pl.DataFrame, starts: pl.Series, vehicles: pl.DataFrame) -> pl.DataFrame:
    """Bounding box -> centre, length, width; drivingDirection 1 rotated by 180 degrees (x and y
    negated, velocity and acceleration signs flipped) so x grows forward and v >= 0 for both.
    Each row's vehicle columns are repeated from `vehicles` (one row per segment of rows)."""
    lengths = np.diff(starts.arg_true().to_numpy(), append=raw.height)
    vehicles = vehicles.with_columns(
        sign=pl.when(pl.col("direction") == 1).then(-1.0).otherwise(1.0)
    )
    per_row = {
        c: _repeated(vehicles[c], lengths)
        for c in ("recording_id", "vehicle_class", "direction", "sign", "frame_rate")
    }
    sign = per_row["sign"]
    return raw.select(  # eager: one single-chunk column each, computed in parallel
        recording_id=per_row["recording_id"],
        vehicle_id=pl.col("id"),
        frame=pl.col("frame"),
        t=(pl.col("frame") - 1) / per_row["frame_rate"],
        x=sign * (pl.col("x") + pl.col("width") / 2),
        **({"y": sign * (pl.col("y") + pl.col("height") / 2)} if "y" in raw.columns else {}),
        v=sign * pl.col("xVelocity"),
        a=sign * pl.col("xAcceleration"),
        length=pl.col("width"),
        **({"width": pl.col("height")} if "height" in raw.columns else {}),
        lane_id=pl.col("laneId"),
        leader_id=pl.when(pl.col("precedingId") != 0).then(pl.col("precedingId")),
        vehicle_class=per_row["vehicle_class"],
        src_dhw=pl.col("dhw"),
        src_thw=pl.col("thw"),
        src_ttc=pl.col("ttc"),
        direction=per_row["direction"],
    )


@dataclass(frozen=True)
class ParsedTracks:
    """Tracks CSVs parsed and validated, not yet converted (parse_tracks, then convert_tracks)."""

    raw: pl.DataFrame
    """the used XX_tracks.csv columns, with `line` (file line) and `rec` (recording index)"""
    starts: pl.Series
    """flags of the rows that start a segment of one vehicle's rows"""
    vehicles: pl.DataFrame
    """one row per segment: rec, id, line (its first) and the meta columns the tracks need"""


def parse_tracks(
    path: str | Path, recordings: list[str] | None = None, lateral: bool = True
) -> ParsedTracks:
    """read_tracks' first half: parse and check the CSVs (all its errors), convert nothing."""
    recs = select_recordings(path, recordings)
    files = [recording_files(path, rec)["tracks"] for rec in recs]
    index = pl.DataFrame(
        {"recording_id": recs, "recording_index": range(len(recs))},
        schema={"recording_id": pl.String, "recording_index": pl.Int32},
    )
    meta = read_meta(path, recs).join(index, on="recording_id")
    used = USED if lateral else tuple(c for c in USED if c not in LATERAL)
    raw = _load_raw(path, recs, used)
    starts = _segment_starts(raw)
    vehicles = _vehicles(raw, starts, meta)
    _check_tracks(raw, vehicles, files, used)
    return ParsedTracks(raw, starts, vehicles)


def convert_tracks(parsed: ParsedTracks) -> pl.LazyFrame:
    """read_tracks' second half: the conversion, done once, in memory (a plan over its result)."""
    columns = {
        **TRACKS,
        "src_dhw": pl.Float64,
        "src_thw": pl.Float64,
        "src_ttc": pl.Float64,
        "direction": pl.Int32,
    }
    tracks = _to_tracks(parsed.raw, parsed.starts, parsed.vehicles)
    return tracks.cast({c: t for c, t in columns.items() if c in tracks.columns}).lazy()  # type: ignore[arg-type]


def read_tracks(
    path: str | Path, recordings: list[str] | None = None, lateral: bool = True
) -> pl.LazyFrame:
    """TRACKS (plus src_dhw, src_thw, src_ttc and direction) of the chosen recordings (None: all);
    lateral=False leaves out y and width (their CSV columns are then neither parsed nor checked),
    for callers that need only the longitudinal car-following columns.

    recording_id is the file prefix ("01"); t = (frame - 1) / frameRate [s]. The CSVs are parsed
    once, here, with explicit dtypes (only the used columns), and checked with a few aggregates
    and one row per vehicle: missing companion files, missing or misspelt columns, wrong dtypes,
    empty values, NaN/inf, duplicate (id, frame), frames going backwards, ids without meta. Each
    raises a typed InputError naming the file, column and line. The conversion is then done once,
    in memory, over that validated table; the LazyFrame returned is a plan over its result, so
    nothing is parsed or converted twice. parse_tracks and convert_tracks are the two halves,
    for a caller that calls them in different threads."""
    return convert_tracks(parse_tracks(path, recordings, lateral))
