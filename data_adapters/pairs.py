"""Reader for generic leader/follower files (CSV or Parquet; one file per pair, a folder of them,
or a long table with a pair id) with a column map and unit conversion to the PAIRS schema."""

from __future__ import annotations

import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import polars as pl

from data_adapters.bounds import (
    ACCELERATION,
    LENGTH,
    PAIRS_BOUNDS,
    SPEED,
    TIME_STEP,
    Bound,
    Units,
    check_columns,
)
from data_adapters.errors import (
    EmptySelectionError,
    InvalidValueError,
    MissingColumnError,
    MissingFileError,
    OptionError,
    raise_first,
)
from data_adapters.schema import PAIRS, PairData, conform
from data_adapters.signals import RUN, add_acceleration, check_smoothing, fill_short_holes
from data_adapters.tabular import LINE, check_increasing, read_strings, to_float

REQUIRED = ("time", "ego_v", "lead_v", "gap")
OPTIONAL = ("ego_a", "lead_a", "pair_id", "ego_x", "lead_x", "ego_length", "lead_length")
CANONICAL = REQUIRED + OPTIONAL
"""Canonical column names a user maps their own columns to (`--pairs-columns canonical=theirs`)."""

METRES_PER = {"m": 1.0, "ft": 0.3048}
"""[m] per length unit (international foot)."""
METRES_PER_SECOND_PER = {"m/s": 1.0, "ft/s": 0.3048, "km/h": 1 / 3.6, "mph": 0.44704}
"""[m/s] per speed unit (international mile = 1609.344 m)."""
SECONDS_PER = {"s": 1.0, "ms": 1e-3}
"""[s] per time unit."""

SUFFIXES = (".csv", ".parquet")

BOUNDS = PAIRS_BOUNDS
"""The plausible range (SI, after unit conversion) of each canonical column (data_adapters.bounds).
"""
SPEED_HINTS = ("m/s", "km/h", "mph", "ft/s")
"""Order in which other speed units are suggested when speeds are implausible."""


@dataclass(frozen=True)
class PairsSpec:
    """How to read your leader/follower files: column names and units."""

    columns: tuple[str, ...] = ()
    """column map, entries "canonical=yours", e.g. ("time=Time", "ego_v=v_f"). Canonical names:
    time, ego_v, lead_v, gap (required), ego_a, lead_a, pair_id, ego_x, lead_x, ego_length,
    lead_length (optional). An unmapped name is looked up under its canonical name."""
    length_unit: Literal["m", "ft"] = "m"
    """unit of gap, positions and lengths in the files; accelerations are in this unit per s^2."""
    speed_unit: Literal["m/s", "ft/s", "km/h", "mph"] = "m/s"
    """unit of ego_v and lead_v in the files."""
    time_unit: Literal["s", "ms"] = "s"
    """unit of the time column."""
    vehicle_length: float = 4.5
    """[m] length of both cars where the files have no length columns (a typical passenger car).
    Our choice, as for OpenACC."""
    vehicle_class: str = "car"
    """class given to every follower, lower case (trace extraction keeps "car" by default)."""
    accel_window_s: float = 1.1
    """[s] Savitzky–Golay window when accelerations are derived from speed (absent ego_a/lead_a);
    applied per contiguous run, never across a missing sample. Our choice, as for OpenACC."""
    accel_polyorder: int = 2
    """polynomial order of the Savitzky–Golay fit. Our choice, as for OpenACC."""
    max_bridge_samples: int = 3
    """[samples] holes of at most this many samples are filled by linear interpolation; a longer
    hole splits the run (as for OpenACC)."""

    def __post_init__(self) -> None:
        check_spec(self)


def column_map(spec: PairsSpec) -> dict[str, str]:
    """Canonical name -> the user's column name, from `spec.columns`; OptionError on a bad entry."""
    mapping: dict[str, str] = {}
    for entry in spec.columns:
        canonical, sep, theirs = (part.strip() for part in entry.partition("="))
        if not sep or not canonical or not theirs:
            raise OptionError(
                f"--pairs-columns entry {entry!r}",
                "is not of the form canonical=yours",
                "write e.g. time=Time,ego_v=v_f,lead_v=v_l,gap=s",
            )
        if canonical not in CANONICAL:
            raise OptionError(
                f"--pairs-columns entry {entry!r}",
                f"{canonical!r} is not a canonical name",
                f"use one of: {', '.join(CANONICAL)}",
            )
        if canonical in mapping:
            raise OptionError(
                f"--pairs-columns entry {entry!r}",
                f"{canonical!r} is mapped twice",
                "map each canonical name once",
            )
        mapping[canonical] = theirs
    return mapping


def check_spec(spec: PairsSpec) -> None:
    """OptionError for a unit outside its choices, a vehicle length outside bounds.LENGTH,
    smoothing outside its bounds (signals.check_smoothing) or a negative bridge."""
    hints = typing.get_type_hints(PairsSpec)
    for name in ("length_unit", "speed_unit", "time_unit"):
        choices = typing.get_args(hints[name])
        if getattr(spec, name) not in choices:
            raise OptionError(
                f"--pairs-{name.replace('_', '-')} {getattr(spec, name)!r}",
                "is not a known unit",
                f"use one of: {', '.join(choices)}",
            )
    length = spec.vehicle_length
    if isinstance(length, bool) or not isinstance(length, int | float) or not LENGTH.holds(length):
        raise OptionError(
            f"--pairs-vehicle-length {length!r}",
            f"is outside {LENGTH.describe()}",
            "give the cars' length in metres (4.5 is a typical passenger car)",
        )
    check_smoothing(spec.accel_window_s, spec.accel_polyorder, "pairs")
    bridge = spec.max_bridge_samples
    if isinstance(bridge, bool) or not isinstance(bridge, int) or bridge < 0:
        raise OptionError(
            f"--pairs-max-bridge-samples {bridge!r}",
            "must be a whole number >= 0",
            "give how many missing samples to bridge (3 is the default, 0 bridges none)",
        )


def read(path: str | Path, spec: PairsSpec | None = None) -> PairData:
    """Pairs from a CSV/Parquet file (one pair, or a long table with a pair id) or a folder of
    them."""
    spec = spec or PairsSpec()
    check_spec(spec)
    mapping = column_map(spec)
    files = pair_files(Path(path))
    frames = [load_file(f, mapping, spec) for f in files]
    table = pl.concat(frames, how="vertical_relaxed")
    if table.height == 0:
        raise EmptySelectionError(
            str(path),
            "no row has time, ego_v, lead_v and gap all filled",
            "check the files' contents",
        )
    step = table.select(pl.col("t").diff().over("source_file", "pair_id").median()).item()
    if step is None:
        raise EmptySelectionError(
            str(path),
            "no pair has two samples, so the sampling rate is unknown",
            "give at least two rows per pair",
        )
    check_step(step, spec, Path(path), mapping.get("time", "time"))
    hz = round(1.0 / step, 6)
    pairs = pl.concat([finish(f, file, spec, hz) for f, file in zip(frames, files, strict=True)])
    if pairs.height == 0:
        raise EmptySelectionError(
            str(path),
            "no run of samples is as long as the smoothing window",
            "shorten --pairs-accel-window-s or supply ego_a and lead_a columns",
        )
    return PairData(pairs=pairs.lazy(), source="pairs", hz=hz, inputs=tuple(files))


def check_step(step: float, spec: PairsSpec, path: Path, column: str) -> None:
    """InvalidValueError when the median time step [s] is outside bounds.TIME_STEP, with a hint at
    --pairs-time-unit where another time unit would make it plausible."""
    if TIME_STEP.holds(step):
        return
    hint = Units(SECONDS_PER, spec.time_unit, "--pairs-time-unit").hint(TIME_STEP, step, step)
    raise InvalidValueError(
        f"{path}: column {column!r}",
        f"the median time step of {step:g} s ({1 / step:g} Hz) is outside the plausible range "
        f"{TIME_STEP.describe()}",
        f"is the time column in {hint.split()[-1]}? pass {hint}"
        if hint
        else "give the time in seconds (or pass --pairs-time-unit ms), one row per sample",
    )


def bounds_fix(spec: PairsSpec) -> typing.Callable[[str, Bound, float, float], str]:
    """The fix of a value outside its bound (check_columns), naming a unit option where another
    unit would make every value of the column plausible."""
    speed = Units(
        {u: METRES_PER_SECOND_PER[u] for u in SPEED_HINTS}, spec.speed_unit, "--pairs-speed-unit"
    )
    length = Units(METRES_PER, spec.length_unit, "--pairs-length-unit")

    def fix(column: str, bound: Bound, low: float, high: float) -> str:
        units = speed if bound is SPEED else None if column == "t" else length
        hint = units.hint(bound, low, high) if units is not None else None
        if hint:
            return (
                f"{bound.quantity}s up to {high:g} {bound.unit}: is the file in "
                f"{hint.split()[-1]}? pass {hint}"
            )
        if column == "gap" and low < bound.low:
            return (
                "the gap is bumper to bumper, leader's rear minus follower's front: check its "
                "sign and --pairs-columns"
            )
        return (
            f"repair or remove that row, or map the right column with --pairs-columns "
            f"({column} must lie {bound.describe()})"
        )

    return fix


def pair_files(path: Path) -> list[Path]:
    """The file itself, or the folder's CSV and Parquet files sorted by name."""
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in SUFFIXES)
        if not files:
            raise MissingFileError(
                str(path), "folder holds no .csv or .parquet file", "check the path"
            )
        return files
    if not path.is_file():
        raise MissingFileError(str(path), "no such file or folder", "check the path")
    return [path]


def load_file(path: Path, mapping: dict[str, str], spec: PairsSpec) -> pl.DataFrame:
    """One file's rows under canonical names in SI units (time as `t` [s]), with `pair_id` (the
    pair column, or the file stem) and `source_file`; rows with an empty cell are dropped."""
    raw = read_strings(path)
    present = {c: mapping.get(c, c) for c in CANONICAL if mapping.get(c, c) in raw.columns}
    for name in CANONICAL:
        if name not in present and (name in REQUIRED or name in mapping):
            raise MissingColumnError(
                f"{path}, column {mapping.get(name, name)!r}",
                f"missing (canonical {name!r}); the file has {', '.join(raw.columns[:12])}",
                f"map it with --pairs-columns {name}=<your column name>",
            )
    numeric = [theirs for name, theirs in present.items() if name != "pair_id"]
    data = to_float(raw, numeric, str(path))
    pair = pl.col(present["pair_id"]).cast(pl.String) if "pair_id" in present else pl.lit(path.stem)
    length, speed = METRES_PER[spec.length_unit], METRES_PER_SECOND_PER[spec.speed_unit]
    scale = {"time": SECONDS_PER[spec.time_unit], "ego_v": speed, "lead_v": speed}
    table = data.select(
        pl.col(LINE),
        pl.lit(path.stem).alias("recording_id"),
        pair.alias("pair_id"),
        pl.lit(path.name).alias("source_file"),
        *[
            (pl.col(theirs) * scale.get(name, length)).alias("t" if name == "time" else name)
            for name, theirs in present.items()
            if name != "pair_id"
        ],
    )
    raise_first(
        table,
        pl.col("pair_id").is_null(),
        lambda row: InvalidValueError(
            f"{path}, line {row[LINE]}, column {present['pair_id']!r}",
            "pair id is empty",
            "fill every pair id",
        ),
    )
    check_columns(
        table,
        BOUNDS,
        lambda row, name: (
            f"{path}, line {row[LINE]}, column {present['time' if name == 't' else name]!r}"
        ),
        bounds_fix(spec),
    )
    check_increasing(table.drop_nulls("t"), ["pair_id"], "t", str(path))
    return table.drop_nulls()


def finish(table: pl.DataFrame, path: Path, spec: PairsSpec, hz: float) -> pl.DataFrame:
    """One file's frames, bridged holes, derived accelerations and positions, in PAIRS schema."""
    keys = ["source_file", "recording_id", "pair_id"]
    with_frame = table.with_columns(
        frame=((pl.col("t") - pl.col("t").min().over(keys)) * hz).round().cast(pl.Int64)
    )
    check_increasing(with_frame, keys, "frame", f"{path} (time rounded to {hz:g} Hz)")
    values = [c for c in with_frame.columns if c not in (*keys, "frame", LINE)]
    filled = fill_short_holes(with_frame.drop(LINE), keys, values, spec.max_bridge_samples)
    for speed, accel in (("ego_v", "ego_a"), ("lead_v", "lead_a")):
        if accel not in filled.columns:
            filled = add_acceleration(
                filled, keys, speed, accel, spec.accel_window_s, spec.accel_polyorder, hz
            )
            check_columns(
                filled,
                {accel: ACCELERATION},
                lambda row, name, speed=speed: (
                    f"{path}, pair {row['pair_id']!r}, time {row['t']:g} s, column {name!r} "
                    f"(derived from {speed})"
                ),
                lambda *_: (
                    "the speeds jump between samples: repair the spike, or supply "
                    "ego_a and lead_a columns"
                ),
            )
    return (
        conform(positions(filled.lazy(), spec), PAIRS)
        .select([*PAIRS, "pair_id", "source_file"])
        .collect()
    )


def positions(frame: pl.LazyFrame, spec: PairsSpec) -> pl.LazyFrame:
    """Fill lengths, ego_x (integrated speed when absent) and lead_x, and the pair's integer ids."""
    names = frame.collect_schema().names()
    keys = ["pair_id"]
    frame = frame.with_columns(
        [
            pl.lit(spec.vehicle_length).alias(c)
            for c in ("ego_length", "lead_length")
            if c not in names
        ]
    )
    half = (pl.col("ego_length") + pl.col("lead_length")) / 2
    if "ego_x" not in names:
        if "lead_x" in names:
            ego_x = pl.col("lead_x") - pl.col("gap") - half
        else:
            step = (pl.col("ego_v") + pl.col("ego_v").shift(1)) / 2 * pl.col("t").diff()
            ego_x = step.fill_null(0.0).cum_sum().over(keys)
        frame = frame.with_columns(ego_x=ego_x)
    if "lead_x" not in names:
        frame = frame.with_columns(lead_x=pl.col("ego_x") + pl.col("gap") + half)
    follower = pl.col("pair_id").rank("dense").cast(pl.Int64)
    return frame.with_columns(
        follower_id=follower,
        leader_id=-follower,
        lane_id=pl.lit(None, pl.Int32),
        vehicle_class=pl.lit(spec.vehicle_class),
    ).drop(RUN)
