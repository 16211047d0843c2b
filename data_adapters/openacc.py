"""Reader for the OpenACC (JRC) ZalaZONE campaign CSVs: whole-platoon tracks and leader-follower
pairs (vehicle k leads k+1, gap IVS<k>) at 10 Hz, with acceleration derived from GNSS speed."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from data_adapters.bounds import (
    ACCELERATION,
    GAP,
    LENGTH,
    POSITION,
    SPEED,
    TIME,
    WIDTH,
    Bound,
    check_columns,
)
from data_adapters.errors import (
    DtypeError,
    EmptySelectionError,
    MissingColumnError,
    MissingFileError,
    OptionError,
    raise_first,
)
from data_adapters.schema import PAIRS, TRACKS, PairData, conform
from data_adapters.signals import RUN, add_acceleration, check_smoothing, fill_short_holes
from data_adapters.tabular import LINE, check_increasing, read_strings, to_float

HZ = 10.0
"""[Hz] the campaign's common time base (PROVENANCE.md: "10 Hz, Δt = 0.1 s in all 12 files")."""

HEADER_KEYS = ("Date", "Vehicle_order", "Number_of_vehicles", "ACC", "Distance_setting")
"""First cell of metadata rows 1-5 (PROVENANCE.md, "File format"); row 6 is the column header."""

ACC_MODES = {"0": "manual", "1": "acc", "2": "mixed"}
"""The `ACC` header flag: 0 whole run manual, 1 whole run with ACC, 2 mixed (JRC notes)."""

ATTRIBUTION = (
    "Contains data from the Open ACC Database, © European Union, European Commission Joint "
    "Research Centre (JRC), licensed under CC BY 4.0 "
    "(https://creativecommons.org/licenses/by/4.0/); "
    "changes were made: accelerations derived from GNSS speed by Savitzky–Golay smoothing, holes "
    "of a few samples bridged by linear interpolation, samples with missing cells dropped, and "
    "(downstream) filtered to car-following traces and resampled to the analysis step (0.08 s). "
    "Makridis, M., Mattas, K., Anesiadou, A., Ciuffo, B. (2021). OpenACC. An open database of "
    "car-following experiments to study the properties of commercial ACC systems. Transportation "
    "Research Part C 125, 103047."
)

_COLUMN = re.compile(r"^(Speed|E|N|Lon|Lat|Alt|IVS)(\d+)$")

BOUNDS: dict[str, Bound] = {"Time": TIME, "Speed": SPEED, "E": POSITION, "N": POSITION, "IVS": GAP}
"""The plausible range of the columns used (by family: Speed<k> [m/s], E<k> and N<k> [m], IVS<k>
[m]); see data_adapters.bounds. Lon, Lat and Alt are not used."""


@dataclass(frozen=True)
class OpenACCConfig:
    """How OpenACC campaign files become pairs and tracks."""

    accel_window_s: float = 1.1
    """[s] Savitzky–Golay window for acceleration from speed (11 samples at 10 Hz), applied per
    contiguous run, never across a missing sample. Our choice; PROVENANCE.md advises smoothing."""
    accel_polyorder: int = 2
    """polynomial order of the Savitzky–Golay fit (2: a local parabola in speed). Our choice."""
    max_bridge_samples: int = 3
    """[samples] holes of at most this many missing samples (0.3 s) are filled by linear
    interpolation; a longer hole splits the run. Matches FollowingConfig.max_gap_s."""
    manual_only: bool = False
    """keep only files whose `ACC` header is 0 (whole run driven manually)."""
    vehicle_length: float = 4.5
    """[m] length assumed for every car: IVS is bumper to bumper and about the centre distance
    minus 4-5 m (PROVENANCE.md), so lead_x = ego_x + gap + vehicle_length."""
    vehicle_width: float = 1.8
    """[m] width given to every car in `tracks` (drawing only; the files have none). Our choice."""

    def __post_init__(self) -> None:
        check_smoothing(self.accel_window_s, self.accel_polyorder, "openacc")
        bridge = self.max_bridge_samples
        if isinstance(bridge, bool) or not isinstance(bridge, int) or bridge < 0:
            raise OptionError(
                f"option --openacc-max-bridge-samples {bridge!r}",
                "must be a whole number >= 0",
                "give how many missing samples to bridge (3 is the default, 0 bridges none)",
            )
        for name, bound in (("vehicle_length", LENGTH), ("vehicle_width", WIDTH)):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not bound.holds(value)
            ):
                raise OptionError(
                    f"option --openacc-{name.replace('_', '-')} {value!r}",
                    f"is outside {bound.describe()}",
                    f"give the {bound.quantity} in metres",
                )


@dataclass(frozen=True)
class Header:
    """The five metadata rows of one campaign file."""

    vehicle_order: tuple[str, ...]
    acc_mode: str | None
    gap_setting: str | None


def read(path: str | Path, cfg: OpenACCConfig | None = None) -> PairData:
    """Pairs and tracks of one campaign CSV, or of every `*.csv` in a folder (sorted by name)."""
    cfg = cfg or OpenACCConfig()
    files = campaign_files(Path(path))
    headers = {f: read_header(f) for f in files}
    if cfg.manual_only:
        files = [f for f in files if headers[f].acc_mode == "manual"]
        if not files:
            raise EmptySelectionError(
                str(path),
                "no file has the header ACC,0 (manual driving)",
                "drop --openacc-manual-only or add manual runs",
            )
    parts = [read_file(f, headers[f], cfg) for f in files]
    pairs = pl.concat([p for p, _ in parts], how="vertical_relaxed")
    if pairs.height == 0:
        raise EmptySelectionError(
            str(path),
            "no leader-follower sample has follower speed, leader speed and IVS",
            "check that the files hold IVS<k> columns with data",
        )
    return PairData(
        pairs=pairs.lazy(),
        source="openacc",
        hz=HZ,
        inputs=tuple(files),
        attribution=ATTRIBUTION,
        tracks=pl.concat([t for _, t in parts]).lazy(),
    )


def campaign_files(path: Path) -> list[Path]:
    """The CSV itself, or the folder's `*.csv` files sorted by name."""
    if path.is_dir():
        files = sorted(path.glob("*.csv"))
        if not files:
            raise MissingFileError(
                str(path), "folder holds no .csv file", "point at OpenACC campaign CSVs"
            )
        return files
    if not path.is_file():
        raise MissingFileError(str(path), "no such file or folder", "check the path")
    return [path]


def read_header(path: Path) -> Header:
    """Parse metadata rows 1-5; DtypeError naming the line when the file is not a campaign CSV."""
    with open(path, encoding="utf-8", errors="replace", newline="") as f:
        lines = [f.readline().rstrip("\r\n").split(",") for _ in range(6)]
    for number, (cells, key) in enumerate(zip(lines, (*HEADER_KEYS, "Time"), strict=True), start=1):
        if cells[0].strip() != key:
            raise DtypeError(
                f"{path}, line {number}",
                f"starts with {cells[0][:40]!r}, expected {key!r}",
                "give an OpenACC campaign CSV (5 metadata rows, then the Time,Speed1,... header)",
            )
    acc, setting = _cell(lines[3]), _cell(lines[4])
    if acc and acc not in ACC_MODES:
        raise DtypeError(
            f"{path}, line 4 (ACC)", f"value {acc!r} is not 0, 1 or 2", "fix the header"
        )
    return Header(
        vehicle_order=tuple(c.strip() for c in lines[1][1:] if c.strip()),
        acc_mode=ACC_MODES.get(acc),
        gap_setting=setting or None,
    )


def _family(column: str) -> str:
    """ "Speed" for Speed3, "IVS" for IVS2, the name itself for Time."""
    match = _COLUMN.match(column)
    return match[1] if match else column


def _cell(cells: list[str]) -> str:
    return cells[1].strip() if len(cells) > 1 else ""


def read_file(path: Path, header: Header, cfg: OpenACCConfig) -> tuple[pl.DataFrame, pl.DataFrame]:
    """(pairs, tracks) of one campaign file."""
    raw = read_strings(path, skip_lines=5)
    groups = column_groups(raw.columns, path)
    numeric = [c for c in raw.columns if c == "Time" or _COLUMN.match(c)]
    data = to_float(raw, numeric, str(path))
    check_columns(
        data,
        {c: BOUNDS[_family(c)] for c in numeric if _family(c) in BOUNDS},
        lambda row, name: f"{path}, line {row[LINE]}, column {name!r}",
        lambda column, bound, low, high: (
            "repair or remove that row; campaign files hold s, m/s and m "
            f"({column} must lie {bound.describe()})"
        ),
    )
    raise_first(
        data,
        pl.col("Time").is_null(),
        lambda row: DtypeError(
            f"{path}, line {row[LINE]}, column 'Time'", "is empty", "every row needs a time"
        ),
    )
    data = data.with_columns(frame=(pl.col("Time") * HZ).round().cast(pl.Int64))
    check_increasing(data, [], "frame", str(path))
    start = data["Time"].min()
    data = data.with_columns(pl.col("frame") - pl.col("frame").min())
    tracks = vehicle_tracks(data, groups["Speed"], path.stem, cfg)
    check_columns(
        tracks,
        {"a": ACCELERATION},
        lambda row, name: (
            f"{path}, column 'Speed{row['vehicle_id']}', Time {start + row['t']:.1f} "
            "(the acceleration derived from it)"
        ),
        lambda *_: "the speed jumps between samples: repair or remove the spike",
    )
    pairs = follower_pairs(data, tracks, groups["IVS"], path, header, cfg)
    return pairs, conform(tracks.lazy(), TRACKS).select(list(TRACKS)).collect()


def column_groups(columns: list[str], path: Path) -> dict[str, list[int]]:
    """Vehicle indices k per column family (Speed, E, N, IVS); checks each vehicle has E and N."""
    groups: dict[str, list[int]] = {"Speed": [], "E": [], "N": [], "IVS": []}
    for name in columns:
        match = _COLUMN.match(name)
        if match and match[1] in groups:
            groups[match[1]].append(int(match[2]))
    if not groups["Speed"]:
        raise MissingColumnError(
            f"{path}, line 6",
            "has no Speed<k> column",
            "give a campaign CSV with per-vehicle columns",
        )
    for k in groups["Speed"]:
        for family in ("E", "N"):
            if k not in groups[family]:
                raise MissingColumnError(
                    f"{path}, column '{family}{k}'",
                    f"missing although Speed{k} is present",
                    "every recorded vehicle needs Speed, E and N columns",
                )
    return groups


def vehicle_tracks(
    data: pl.DataFrame, vehicles: list[int], recording: str, cfg: OpenACCConfig
) -> pl.DataFrame:
    """One row per recorded vehicle and sample: v (clipped at 0), a (smoothed), x along its path."""
    long = pl.concat(
        [
            data.select(
                pl.lit(k, pl.Int64).alias("vehicle_id"),
                "frame",
                pl.col(f"Speed{k}").alias("v"),
                pl.col(f"E{k}").alias("e"),
                pl.col(f"N{k}").alias("n"),
            )
            for k in vehicles
        ]
    ).drop_nulls(["v", "e", "n"])
    long = long.with_columns(pl.col("v").clip(lower_bound=0.0))
    filled = fill_short_holes(long, ["vehicle_id"], ["v", "e", "n"], cfg.max_bridge_samples)
    step = (pl.col("e").diff() ** 2 + pl.col("n").diff() ** 2).sqrt().fill_null(0.0)
    filled = filled.with_columns(x=step.cum_sum().over("vehicle_id"))
    smoothed = add_acceleration(
        filled, ["vehicle_id"], "v", "a", cfg.accel_window_s, cfg.accel_polyorder, HZ
    )
    has_leader = pl.col("vehicle_id").is_in([k for k in vehicles if k - 1 in vehicles])
    return smoothed.select(
        pl.lit(recording).alias("recording_id"),
        "vehicle_id",
        "frame",
        (pl.col("frame") / HZ).alias("t"),
        "x",
        pl.lit(0.0).alias("y"),
        "v",
        "a",
        pl.lit(cfg.vehicle_length).alias("length"),
        pl.lit(cfg.vehicle_width).alias("width"),
        pl.lit(None, pl.Int32).alias("lane_id"),
        pl.when(has_leader).then(pl.col("vehicle_id") - 1).alias("leader_id"),
        pl.lit("car").alias("vehicle_class"),
    )


META: dict[str, pl.DataType] = {
    "acc_mode": pl.String,  # "manual", "acc", "mixed" (the ACC header 0/1/2) or null
    "gap_setting": pl.String,  # the Distance_setting header: "S", "L", "SL" or null
    "vehicle_model": pl.String,  # the follower's name in Vehicle_order, e.g. "TESLA_MODEL3"
    "source_file": pl.String,  # campaign file name
}
"""Per-pair metadata columns added after the PAIRS columns."""


def follower_pairs(
    data: pl.DataFrame,
    tracks: pl.DataFrame,
    gaps: list[int],
    path: Path,
    header: Header,
    cfg: OpenACCConfig,
) -> pl.DataFrame:
    """One row per follower sample (vehicle k+1 behind k, gap IVS<k>) where all three are known."""
    recorded = set(tracks["vehicle_id"].unique().to_list())
    gaps = [k for k in gaps if k in recorded and k + 1 in recorded]
    if not gaps:
        return pl.DataFrame(schema={**PAIRS, **META})
    state = tracks.select("vehicle_id", "frame", "x", "v", "a")
    ego = state.rename({"vehicle_id": "follower_id", "x": "ego_x", "v": "ego_v", "a": "ego_a"})
    lead = state.drop("x").rename({"vehicle_id": "leader_id", "v": "lead_v", "a": "lead_a"})
    models = pl.DataFrame(
        {
            "follower_id": range(1, len(header.vehicle_order) + 1),
            "vehicle_model": header.vehicle_order,
        },
        schema={"follower_id": pl.Int64, "vehicle_model": pl.String},
    )
    joined = (
        gap_samples(data, gaps, cfg)
        .join(ego, on=["follower_id", "frame"])
        .join(lead, on=["leader_id", "frame"])
        .join(models, on="follower_id", how="left")
    )
    length = cfg.vehicle_length
    return (
        conform(
            joined.lazy().with_columns(
                recording_id=pl.lit(path.stem),
                t=pl.col("frame") / HZ,
                ego_length=pl.lit(length),
                lead_length=pl.lit(length),
                lead_x=pl.col("ego_x") + pl.col("gap") + length,
                lane_id=pl.lit(None, pl.Int32),
                vehicle_class=pl.lit("car"),
                acc_mode=pl.lit(header.acc_mode, pl.String),
                gap_setting=pl.lit(header.gap_setting, pl.String),
                source_file=pl.lit(path.name),
            ),
            PAIRS,
        )
        .select([*PAIRS, *META])
        .sort("follower_id", "frame")
        .collect()
    )


def gap_samples(data: pl.DataFrame, gaps: list[int], cfg: OpenACCConfig) -> pl.DataFrame:
    """follower_id = k+1, leader_id = k, frame, gap = IVS<k>; holes of a few samples bridged."""
    long = pl.concat(
        [
            data.select(
                pl.lit(k + 1, pl.Int64).alias("follower_id"),
                "frame",
                pl.col(f"IVS{k}").alias("gap"),
            )
            for k in gaps
        ]
    ).drop_nulls("gap")
    filled = fill_short_holes(long, ["follower_id"], ["gap"], cfg.max_bridge_samples)
    return filled.drop(RUN).with_columns(leader_id=pl.col("follower_id") - 1)
