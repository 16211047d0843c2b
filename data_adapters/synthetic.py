"""Synthetic highD: writes recordings in the exact highD release-1.0 format (NN_tracks.csv,
NN_tracksMeta.csv, NN_recordingMeta.csv at 25 Hz) from the micro-simulation in `traffic_sim`.

The data are synthetic, not measured: every recordingMeta says so (locationId 0, month
"synthetic"). Same config and seed give byte-identical files; recording k depends only on
(seed, k), not on how many recordings are generated.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
from tqdm import tqdm

from data_adapters.bounds import ACCELERATION, FRAME_RATE, LENGTH, SPEED, WIDTH
from data_adapters.errors import OptionError
from data_adapters.io import atomic_path
from data_adapters.traffic_sim import lane_markings, simulate

TRACKS_COLUMNS = (
    "frame",
    "id",
    "x",
    "y",
    "width",
    "height",
    "xVelocity",
    "yVelocity",
    "xAcceleration",
    "yAcceleration",
    "frontSightDistance",
    "backSightDistance",
    "dhw",
    "thw",
    "ttc",
    "precedingXVelocity",
    "precedingId",
    "followingId",
    "leftPrecedingId",
    "leftAlongsideId",
    "leftFollowingId",
    "rightPrecedingId",
    "rightAlongsideId",
    "rightFollowingId",
    "laneId",
)
TRACKS_META_COLUMNS = (
    "id",
    "width",
    "height",
    "initialFrame",
    "finalFrame",
    "numFrames",
    "class",
    "drivingDirection",
    "traveledDistance",
    "minXVelocity",
    "maxXVelocity",
    "meanXVelocity",
    "minDHW",
    "minTHW",
    "minTTC",
    "numLaneChanges",
)
RECORDING_META_COLUMNS = (
    "id",
    "frameRate",
    "locationId",
    "speedLimit",
    "month",
    "weekDay",
    "startTime",
    "duration",
    "totalDrivenDistance",
    "totalDrivenTime",
    "numVehicles",
    "numCars",
    "numTrucks",
    "upperLaneMarkings",
    "lowerLaneMarkings",
)
BATCH = 12
"""[recordings] simulated together as one vectorised batch (bounds memory to ~0.5 GB). Our
choice."""
SYNTHETIC_LOCATION_ID = 0
"""locationId of every synthetic recording (real highD sites are 1..6)."""
HIGHD_RECORDINGS = 60
"""[recordings] highD's count (Krajewski et al. 2018; paper Sec. IV-A): the full-scale set."""
SYNTHETIC_MONTH = "synthetic"
"""month field of every synthetic recording (real highD: e.g. "09.2017")."""


@dataclass(frozen=True)
class SyntheticConfig:
    """Synthetic highD recordings: road, demand, drivers and vehicles of the micro-simulation.
    One recording (~220 k track rows) by default; n_recordings=HIGHD_RECORDINGS gives highD's full
    size, about 13 M track rows."""

    n_recordings: int = 1
    """[recordings] how many to write; highD has HIGHD_RECORDINGS = 60 (paper Sec. IV-A). Our
    choice."""
    duration_s: float = 300.0
    """[s] recorded time per recording. highD averages 17 min (Sec. IV-A); ours is shorter with a
    higher demand so that 60 recordings give highD's ~13 M track rows. Our choice."""
    warmup_s: float = 60.0
    """[s] simulated before frame 1 so the road is already in traffic. Our choice."""
    frame_rate: int = 25
    """[Hz] highD's frame rate (Krajewski et al. 2018)."""
    road_length_m: float = 420.0
    """[m] recorded segment length; highD covers about 420 m (Sec. IV-A)."""
    upstream_m: float = 150.0
    """[m] simulated road before the recorded segment, where vehicles enter. Our choice."""
    downstream_m: float = 100.0
    """[m] simulated road after the recorded segment, where vehicles leave. Our choice."""
    lanes_per_direction: int = 3
    """[lanes] highD sites have 2 or 3 lanes per direction (Krajewski et al. 2018)."""
    lane_width_m: float = 3.75
    """[m] lane width; German motorway standard. Our choice."""
    road_top_m: float = 8.0
    """[m] image y of the outermost upper lane marking. Our choice (highD: about 8 to 14 m)."""
    median_m: float = 4.0
    """[m] image y distance between the upper and lower carriageways. Our choice."""
    demand_veh_h_lane: float = 1100.0
    """[veh/h/lane] mean arrival rate (Poisson) per lane; queued arrivals enter as platoons at their
    desired gap. Our choice (dense but uncongested, as highD mostly is)."""
    truck_share: float = 0.15
    """[-] share of trucks among arrivals; trucks enter the rightmost lane and use only the two
    rightmost. Our choice, of the order of highD's."""
    style_shares: tuple[float, ...] = (0.3, 0.45, 0.25)
    """[-] shares of aggressive, normal and conservative drivers (relative weights). Our choice."""
    time_gap_aggressive: tuple[float, ...] = (0.6, 1.0)
    """[s] uniform range of an aggressive driver's IDM time gap: at or below 1 s (Kesting et al.
    2008; paper Sec. III-A)."""
    time_gap_normal: tuple[float, ...] = (1.3, 1.7)
    """[s] uniform range of a normal driver's IDM time gap: about 1.5 s (Kesting et al. 2008)."""
    time_gap_conservative: tuple[float, ...] = (1.8, 2.5)
    """[s] uniform range of a conservative driver's IDM time gap: 1.8 s and above
    (Kesting et al. 2008)."""
    desired_speed_car: tuple[float, ...] = (33.0, 4.0)
    """[m/s] mean and standard deviation of a car's IDM desired speed (no speed limit). Our
    choice."""
    desired_speed_truck: tuple[float, ...] = (24.0, 1.5)
    """[m/s] mean and standard deviation of a truck's IDM desired speed. Our choice."""
    max_accel_car: tuple[float, ...] = (1.0, 2.0)
    """[m/s^2] uniform range of a car's IDM maximum acceleration
    (Treiber & Kesting 2013: 1 to 2)."""
    max_accel_truck: tuple[float, ...] = (0.5, 1.0)
    """[m/s^2] uniform range of a truck's IDM maximum acceleration (Treiber & Kesting 2013)."""
    comfort_decel: tuple[float, ...] = (1.5, 2.5)
    """[m/s^2] uniform range of the IDM comfortable deceleration b (Treiber & Kesting 2013)."""
    min_gap_m: tuple[float, ...] = (1.5, 2.5)
    """[m] uniform range of the IDM minimum gap s0 (Treiber & Kesting 2013: 2 m)."""
    car_length_m: tuple[float, ...] = (4.0, 5.2)
    """[m] uniform range of car lengths. Our choice."""
    car_width_m: tuple[float, ...] = (1.7, 2.0)
    """[m] uniform range of car widths. Our choice."""
    truck_length_m: tuple[float, ...] = (10.0, 18.0)
    """[m] uniform range of truck lengths. Our choice."""
    truck_width_m: tuple[float, ...] = (2.45, 2.55)
    """[m] uniform range of truck widths. Our choice."""
    lateral_offset_sd_m: float = 0.15
    """[m] standard deviation of a driver's offset from the lane centre (clipped to +-0.4 m). Our
    choice."""
    accel_noise: float = 0.2
    """[m/s^2] standard deviation of the Ornstein-Uhlenbeck acceleration noise. Our choice."""
    noise_time_s: float = 1.0
    """[s] correlation time of the acceleration noise. Our choice."""
    lane_change_rate: float = 0.1
    """[1/s] how often a driver considers a lane change (taken when MOBIL says so). Our choice."""
    lane_change_duration_s: float = 4.0
    """[s] lateral move of one lane change, also the least time between two. Our choice
    (highD: ~4-6 s)."""
    politeness: float = 0.25
    """[-] MOBIL politeness p (Kesting et al. 2007: 0 to 0.5)."""
    lane_change_threshold: float = 0.2
    """[m/s^2] MOBIL switching threshold (Kesting et al. 2007)."""
    keep_right_bias: float = 0.3
    """[m/s^2] MOBIL keep-right bias (Kesting et al. 2007)."""
    safe_decel: float = 4.0
    """[m/s^2] MOBIL safe deceleration b_safe for the new follower (Kesting et al. 2007)."""
    seed: int = 0
    """seed of the generator; recording k uses numpy's default_rng([seed, k])."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            problem = _config_problem(f.name, getattr(self, f.name))
            if problem:
                raise OptionError(
                    f"SyntheticConfig.{f.name}", f"is {getattr(self, f.name)!r}", problem
                )
        if self.duration_s * self.frame_rate < 1:
            raise OptionError(
                "SyntheticConfig.duration_s",
                f"is {self.duration_s}, less than one frame",
                f"give at least {1 / self.frame_rate} s",
            )


def _config_problem(name: str, value: object) -> str | None:
    """What to give instead of a bad SyntheticConfig value, or None when it is fine."""
    if name in ("n_recordings", "frame_rate") and not value >= 1:
        return "give a whole number of at least 1"
    if name == "frame_rate" and not FRAME_RATE.holds(value):
        return f"give a frame rate {FRAME_RATE.describe()} (highD: 25)"
    if name == "safe_decel" and not 0 < value <= ACCELERATION.high:
        return f"give a deceleration above 0 and at most {ACCELERATION.high:g} m/s^2"
    if name == "lanes_per_direction" and not 1 <= value <= 8:
        return "give 1 to 8 lanes (highD: 2 or 3)"
    if name == "road_length_m" and not 0 < value < 1500:
        return "give a length above 0 and under 1500 m"
    if (
        name in ("demand_veh_h_lane", "noise_time_s", "lane_change_duration_s")
        and not 0 < value < np.inf
    ):
        return "give a positive, finite value"
    if isinstance(value, float):
        return None if np.isfinite(value) and value >= 0 else "give a finite value of at least 0"
    if name == "style_shares":
        ok = len(value) == 3 and min(value) >= 0 and sum(value) > 0
        return None if ok else "give three non-negative weights (aggressive, normal, conservative)"
    if isinstance(value, tuple):
        ok = len(value) == 2 and all(np.isfinite(value)) and 0 <= value[0]
        ok = ok and (name.startswith("desired_speed") or value[0] <= value[1])
        if not ok:
            return "give two finite values, low,high (speeds: mean,sd), not negative"
        return _physical_problem(name, value)
    return None


def _physical_problem(name: str, value: tuple[float, ...]) -> str | None:
    """What to give instead of a range whose vehicles would leave the plausible bounds of the
    highD reader (data_adapters.bounds), or None."""
    if name.startswith("desired_speed") and value[0] + 5 * value[1] > SPEED.high:
        return f"give a mean + 5 sd of at most {SPEED.high:g} m/s (bounds.SPEED)"
    for suffix, bound in (("_length_m", LENGTH), ("_width_m", WIDTH)):
        if name.endswith(suffix) and not (bound.holds(value[0]) and bound.holds(value[1])):
            return f"give a low,high {bound.quantity} {bound.describe()}"
    if name.startswith(("max_accel", "comfort_decel")) and value[1] > ACCELERATION.high:
        return f"give at most {ACCELERATION.high:g} m/s^2 (bounds.ACCELERATION)"
    return None


def _lane_ids(y_centre: np.ndarray, cfg: SyntheticConfig) -> np.ndarray:
    """highD laneId from the image y of a centre: 1 above the first marking, counted downwards."""
    upper, lower = lane_markings(cfg)
    return np.searchsorted(np.concatenate([upper, lower]), y_centre).astype(np.int64) + 1


def _kinematics(states: pl.DataFrame, vehicles: pl.DataFrame, cfg: SyntheticConfig) -> pl.DataFrame:
    """highD ids (by first frame), frames from 1, image coordinates and signed x-motion, rounded to
    the 0.01 of the files so every derived column is exact on the written values."""
    order = (
        states.group_by("vid")
        .agg(pl.col("frame").min().alias("first"))
        .sort("first", "vid")
        .with_row_index("id", offset=1)
        .select("vid", "id")
    )
    sign = pl.when(pl.col("drivingDirection") == 1).then(-1.0).otherwise(1.0)

    def r2(e: pl.Expr) -> pl.Expr:  # to the written 0.01, without "-0.00"
        return e.round(2) + 0.0

    centre_x = (
        pl.when(pl.col("drivingDirection") == 1)
        .then(cfg.road_length_m - pl.col("u"))
        .otherwise(pl.col("u"))
    )
    return (
        states.join(vehicles, on="vid")
        .join(order, on="vid")
        .with_columns((pl.col("road") + 1).alias("drivingDirection"))
        .select(
            (pl.col("frame") + 1).alias("frame"),
            pl.col("id").cast(pl.Int64),
            r2(centre_x - pl.col("length") / 2).alias("x"),
            r2(pl.col("y") - pl.col("width") / 2).alias("y"),
            pl.col("length").alias("width"),
            pl.col("width").alias("height"),
            r2(sign * pl.col("v")).alias("xVelocity"),
            r2(pl.col("vy")).alias("yVelocity"),
            r2(sign * pl.col("a")).alias("xAcceleration"),
            r2(pl.col("ay")).alias("yAcceleration"),
            "drivingDirection",
            pl.when(pl.col("truck")).then(pl.lit("Truck")).otherwise(pl.lit("Car")).alias("class"),
        )
        .sort("frame", "id")
    )


_KEY = 4096.0  # [m] spacing of (frame, lane) groups in the position keys; > 2 road lengths


def _sorted(group: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row order, sorted keys) of positions keyed by (frame, lane) group."""
    keys = group * _KEY + _KEY / 2 + pos
    order = np.argsort(keys, kind="stable")
    return order, keys[order]


def _find(
    index: tuple[np.ndarray, np.ndarray], group: np.ndarray, pos: np.ndarray, side: str, step: int
) -> np.ndarray:
    """Row found by searchsorted of `pos` in the sorted index (step 0: at, -1: before); -1 when that
    row lies in another (frame, lane) group or there is none."""
    order, keys = index
    if len(keys) == 0:
        return np.full(len(pos), -1)
    query = group * _KEY + _KEY / 2 + pos
    idx = np.searchsorted(keys, query, side=side) + step
    ok = (idx >= 0) & (idx < len(keys))
    idx = np.clip(idx, 0, len(keys) - 1)
    ok &= np.floor(keys[idx] / _KEY) == np.floor(query / _KEY)
    return np.where(ok, order[idx], -1)


def _neighbour_rows(t: pl.DataFrame) -> dict[str, np.ndarray]:
    """Row index of each highD neighbour (-1: none) per frame and lane, by sorted search on the
    front and rear bumpers along the driving direction (x grows for direction 2): preceding = the
    nearest rear ahead of our front, following = the nearest front behind our rear, alongside =
    an overlapping one. Left is the driver's left: laneId + 1 for direction 1, - 1 for
    direction 2."""
    d2 = t["drivingDirection"].to_numpy() == 2
    x, w = t["x"].to_numpy(), t["width"].to_numpy()
    front, rear = np.where(d2, x + w, -x), np.where(d2, x, -(x + w))
    group = t["frame"].to_numpy() * 64 + t["laneId"].to_numpy()
    by_rear, by_front = _sorted(group, rear), _sorted(group, front)
    rows = {
        "precedingId": _find(by_rear, group, front, "right", 0),
        "followingId": _find(by_front, group, rear, "left", -1),
    }
    for side, lane_step in (("left", 1), ("right", -1)):
        g = group + np.where(d2, -lane_step, lane_step)
        rows[f"{side}PrecedingId"] = _find(by_rear, g, front, "right", 0)
        last = _find(by_rear, g, front, "right", -1)
        rows[f"{side}AlongsideId"] = np.where((last >= 0) & (front[last] >= rear), last, -1)
        rows[f"{side}FollowingId"] = _find(by_front, g, rear, "left", -1)
    return rows


def _tracks(states: pl.DataFrame, vehicles: pl.DataFrame, cfg: SyntheticConfig) -> pl.DataFrame:
    """The NN_tracks.csv table: every highD column, derived from the rounded written state, so dhw
    is the bumper gap to precedingId, thw = dhw / |xVelocity| and ttc = dhw / closing speed
    (0: none)."""
    t = _kinematics(states, vehicles, cfg)
    t = t.with_columns(pl.Series("laneId", _lane_ids((t["y"] + t["height"] / 2).to_numpy(), cfg)))
    rows = _neighbour_rows(t)
    ids = t["id"].to_numpy()
    prec = rows["precedingId"]
    has = prec >= 0
    d2 = t["drivingDirection"].to_numpy() == 2
    x, w, xv = t["x"].to_numpy(), t["width"].to_numpy(), t["xVelocity"].to_numpy()
    gap = np.where(d2, x[prec] - (x + w), x - (x[prec] + w[prec]))
    speed, closing = np.abs(xv), np.abs(xv) - np.abs(xv[prec])
    dhw = np.where(has, np.round(gap, 2), 0.0)
    centre = x + w / 2
    return t.with_columns(
        pl.Series(
            "frontSightDistance", np.round(np.where(d2, cfg.road_length_m - centre, centre), 2)
        ),
        pl.Series(
            "backSightDistance", np.round(np.where(d2, centre, cfg.road_length_m - centre), 2)
        ),
        pl.Series("dhw", dhw),
        pl.Series(
            "thw", np.where(has & (speed > 0), np.round(dhw / np.maximum(speed, 0.01), 2), 0.0)
        ),
        pl.Series(
            "ttc", np.where(has & (closing > 0), np.round(dhw / np.maximum(closing, 0.01), 2), 0.0)
        ),
        pl.Series("precedingXVelocity", np.where(has, xv[prec], 0.0)),
        *(pl.Series(name, np.where(r >= 0, ids[r], 0)) for name, r in rows.items()),
    ).sort("id", "frame")


def _tracks_meta(tracks: pl.DataFrame) -> pl.DataFrame:
    """NN_tracksMeta.csv: one row per id, aggregated from the tracks (speeds as magnitudes, as in
    highD; minDHW/minTHW/minTTC over the frames where they are defined, -1 when never)."""
    speed = pl.col("xVelocity").abs()

    def positive_min(name: str) -> pl.Expr:
        return (
            pl.col(name).filter(pl.col(name) > 0).min().fill_null(-1.0).alias("min" + name.upper())
        )

    return (
        tracks.group_by("id")
        .agg(
            pl.col("width", "height").first(),
            pl.col("frame").min().alias("initialFrame"),
            pl.col("frame").max().alias("finalFrame"),
            pl.len().cast(pl.Int64).alias("numFrames"),
            pl.col("class", "drivingDirection").first(),
            (pl.col("x").last() - pl.col("x").first()).abs().round(2).alias("traveledDistance"),
            speed.min().alias("minXVelocity"),
            speed.max().alias("maxXVelocity"),
            speed.mean().round(2).alias("meanXVelocity"),
            positive_min("dhw"),
            positive_min("thw"),
            positive_min("ttc"),
            (pl.col("laneId").diff() != 0).sum().cast(pl.Int64).alias("numLaneChanges"),
        )
        .sort("id")
        .select(TRACKS_META_COLUMNS)
    )


def _recording_meta(index: int, meta: pl.DataFrame, cfg: SyntheticConfig) -> pl.DataFrame:
    """NN_recordingMeta.csv: one row; locationId 0 and month "synthetic" mark it as synthetic."""
    upper, lower = lane_markings(cfg)
    return pl.DataFrame(
        {
            "id": [index],
            "frameRate": [cfg.frame_rate],
            "locationId": [SYNTHETIC_LOCATION_ID],
            "speedLimit": [-1.0],
            "month": [SYNTHETIC_MONTH],
            "weekDay": ["Mon"],
            "startTime": ["00:00"],
            "duration": [float(cfg.duration_s)],
            "totalDrivenDistance": [round(float(meta["traveledDistance"].sum()), 2)],
            "totalDrivenTime": [round(float(meta["numFrames"].sum()) / cfg.frame_rate, 2)],
            "numVehicles": [meta.height],
            "numCars": [int((meta["class"] == "Car").sum())],
            "numTrucks": [int((meta["class"] == "Truck").sum())],
            "upperLaneMarkings": [";".join(f"{m:.2f}" for m in upper)],
            "lowerLaneMarkings": [";".join(f"{m:.2f}" for m in lower)],
        }
    )


def _write_csv(frame: pl.DataFrame, path: Path) -> Path:
    with atomic_path(path) as tmp:
        frame.write_csv(tmp, float_precision=2)
    return path


def _write_recording(
    out_dir: Path, index: int, states: pl.DataFrame, vehicles: pl.DataFrame, cfg: SyntheticConfig
) -> Path:
    """Write recording `index` (1-based) as its three highD files; return NN_tracks.csv."""
    tracks = _tracks(states, vehicles, cfg)
    meta = _tracks_meta(tracks)
    _write_csv(meta, out_dir / f"{index:02d}_tracksMeta.csv")
    _write_csv(_recording_meta(index, meta, cfg), out_dir / f"{index:02d}_recordingMeta.csv")
    return _write_csv(tracks.select(TRACKS_COLUMNS), out_dir / f"{index:02d}_tracks.csv")


def generate(
    out_dir: str | Path, cfg: SyntheticConfig = SyntheticConfig(), progress: bool = False
) -> list[Path]:
    """Write cfg.n_recordings synthetic highD recordings (01_tracks.csv, 01_tracksMeta.csv,
    01_recordingMeta.csv, 02_...) into `out_dir`, each file atomically, and return the tracks files.
    Recordings are simulated BATCH at a time; recording k uses default_rng([seed, k]) and does not
    depend on the others. An interrupted call keeps the recordings already written."""
    out = Path(out_dir)
    numbers = list(range(1, cfg.n_recordings + 1))
    written = []
    with tqdm(
        total=len(numbers), desc="synthetic highD", unit="recording", disable=not progress
    ) as bar:
        for first in range(0, len(numbers), BATCH):
            batch = numbers[first : first + BATCH]
            results = simulate(cfg, [np.random.default_rng([cfg.seed, k]) for k in batch])
            for k, (states, vehicles) in zip(batch, results, strict=True):
                written.append(_write_recording(out, k, states, vehicles, cfg))
                bar.update()
    return written
