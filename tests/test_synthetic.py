"""Synthetic highD generator: exact highD format, consistency of every derived column with the
simulated state (checked independently), determinism by seed, and read-back through the highD
reader."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from data_adapters.errors import OptionError
from data_adapters.synthetic import SyntheticConfig, generate

HIGHD_TRACKS = (
    "frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,"
    "backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,"
    "leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId"
).split(",")
HIGHD_TRACKS_META = (
    "id,width,height,initialFrame,finalFrame,numFrames,class,drivingDirection,traveledDistance,"
    "minXVelocity,maxXVelocity,meanXVelocity,minDHW,minTHW,minTTC,numLaneChanges"
).split(",")
HIGHD_RECORDING_META = (
    "id,frameRate,locationId,speedLimit,month,weekDay,startTime,duration,totalDrivenDistance,"
    "totalDrivenTime,numVehicles,numCars,numTrucks,upperLaneMarkings,lowerLaneMarkings"
).split(",")
SMALL = SyntheticConfig(duration_s=60.0, warmup_s=40.0, seed=3)
TINY = SyntheticConfig(duration_s=8.0, warmup_s=20.0, lanes_per_direction=2, seed=5)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pl.DataFrame]:
    folder = tmp_path_factory.mktemp("synthetic")
    (tracks_file,) = generate(folder, SMALL)
    assert tracks_file == folder / "01_tracks.csv"
    return {
        kind: pl.read_csv(folder / f"01_{kind}.csv")
        for kind in ("tracks", "tracksMeta", "recordingMeta")
    } | {"folder": folder}


@pytest.fixture(scope="module")
def along(recording: dict) -> pl.DataFrame:
    """Tracks with front/rear bumper positions along the driving direction, from x and width."""
    t = recording["tracks"].join(recording["tracksMeta"].select("id", "drivingDirection"), on="id")
    d2 = pl.col("drivingDirection") == 2
    return t.with_columns(
        front=pl.when(d2).then(pl.col("x") + pl.col("width")).otherwise(-pl.col("x")),
        rear=pl.when(d2).then(pl.col("x")).otherwise(-pl.col("x") - pl.col("width")),
    )


def test_files_have_every_highd_column_in_order(recording: dict) -> None:
    assert recording["tracks"].columns == HIGHD_TRACKS
    assert recording["tracksMeta"].columns == HIGHD_TRACKS_META
    assert recording["recordingMeta"].columns == HIGHD_RECORDING_META
    assert recording["tracks"].null_count().sum_horizontal().item() == 0


def test_recording_meta_says_synthetic_and_matches_the_tracks(recording: dict) -> None:
    rec = recording["recordingMeta"].row(0, named=True)
    meta = recording["tracksMeta"]
    assert (rec["id"], rec["frameRate"], rec["locationId"], rec["month"]) == (1, 25, 0, "synthetic")
    assert rec["duration"] == 60.0
    assert rec["numVehicles"] == meta.height == rec["numCars"] + rec["numTrucks"]
    assert rec["numTrucks"] == (meta["class"] == "Truck").sum() > 0
    assert rec["upperLaneMarkings"] == "8.00;11.75;15.50;19.25"
    assert rec["totalDrivenTime"] == pytest.approx(recording["tracks"].height / 25, abs=0.01)
    assert recording["tracks"]["frame"].max() == 60 * 25 and recording["tracks"]["frame"].min() == 1


def test_meta_aggregates_match_the_tracks(recording: dict) -> None:
    per_id = (
        recording["tracks"]
        .group_by("id")
        .agg(
            n=pl.len(),
            first=pl.col("frame").min(),
            last=pl.col("frame").max(),
            changes=(pl.col("laneId").diff() != 0).sum(),
            vmax=pl.col("xVelocity").abs().max(),
            min_dhw=pl.col("dhw").filter(pl.col("dhw") > 0).min().fill_null(-1.0),
        )
    )
    m = recording["tracksMeta"].join(per_id, on="id")
    assert m.height == recording["tracksMeta"].height
    assert (m["numFrames"] == m["n"]).all()
    assert (m["initialFrame"] == m["first"]).all() and (m["finalFrame"] == m["last"]).all()
    assert (m["finalFrame"] - m["initialFrame"] + 1 == m["numFrames"]).all()  # contiguous
    assert (m["numLaneChanges"] == m["changes"]).all()
    assert np.allclose(m["maxXVelocity"], m["vmax"]) and np.allclose(m["minDHW"], m["min_dhw"])
    assert m["id"].sort().to_list() == list(range(1, m.height + 1))
    # ids are numbered in order of appearance, as in highD
    assert m.sort("id")["initialFrame"].is_sorted()


def test_vehicles_are_in_view_about_15_to_25_seconds(recording: dict) -> None:
    m = recording["tracksMeta"]
    whole = m.filter((pl.col("initialFrame") > 1) & (pl.col("finalFrame") < 1500))
    seconds = whole["numFrames"] / 25
    assert 12.0 < seconds.median() < 25.0
    assert (whole["traveledDistance"] > 400).all()  # crossed the 420 m segment


def test_directions_lanes_and_velocity_signs(recording: dict, along: pl.DataFrame) -> None:
    d1 = along.filter(pl.col("drivingDirection") == 1)
    d2 = along.filter(pl.col("drivingDirection") == 2)
    assert d1.height > 0 and d2.height > 0
    assert (d1["xVelocity"] < 0).all() and (d2["xVelocity"] > 0).all()
    assert set(d1["laneId"].unique()) == {2, 3, 4} and set(d2["laneId"].unique()) == {6, 7, 8}
    # a direction-1 vehicle moves toward -x: its x shrinks from frame to frame
    dx = d1.sort("id", "frame").select(pl.col("x").diff().over("id")).drop_nulls()
    assert (dx["x"] < 0).all()
    assert ((along["frontSightDistance"] + along["backSightDistance"] - 420).abs() < 0.011).all()


def test_positions_speeds_and_accelerations_integrate_frame_to_frame(recording: dict) -> None:
    """x(f) - x(f-1) = mean xVelocity * dt and
    xVelocity(f) - xVelocity(f-1) = xAcceleration(f) * dt, up to the 0.01 rounding of the files
    (dt = 1/25 s)."""
    t = (
        recording["tracks"]
        .sort("id", "frame")
        .with_columns(
            dx=pl.col("x").diff().over("id"),
            dv=pl.col("xVelocity").diff().over("id"),
            v_mean=((pl.col("xVelocity") + pl.col("xVelocity").shift(1)) / 2).over("id"),
        )
        .drop_nulls()
    )
    assert ((t["dx"] - t["v_mean"] * 0.04).abs() <= 0.0101).all()
    assert ((t["dv"] - t["xAcceleration"] * 0.04).abs() <= 0.0101).all()
    assert t["xAcceleration"].abs().max() > 0.5  # not a constant-speed trivial case


def test_dhw_is_the_bumper_gap_to_the_preceding_vehicle(along: pl.DataFrame) -> None:
    lead = along.select(
        "frame",
        pl.col("id").alias("precedingId"),
        lead_rear="rear",
        lead_lane="laneId",
        lead_xv="xVelocity",
    )
    f = along.filter(pl.col("precedingId") > 0).join(lead, on=["frame", "precedingId"], how="left")
    assert f["lead_rear"].null_count() == 0  # the preceding vehicle is there at that frame
    assert (f["lead_lane"] == f["laneId"]).all()
    assert np.allclose(f["dhw"], f["lead_rear"] - f["front"], atol=1e-6)
    assert (f["dhw"] > 0).all()
    assert np.allclose(f["precedingXVelocity"], f["lead_xv"])
    free = along.filter(pl.col("precedingId") == 0)
    assert (free["dhw"] == 0).all() and (free["thw"] == 0).all() and (free["ttc"] == 0).all()


def test_thw_and_ttc_follow_from_dhw_and_speeds(along: pl.DataFrame) -> None:
    f = along.filter(pl.col("precedingId") > 0)
    speed = f["xVelocity"].abs()
    assert np.allclose(f["thw"], (f["dhw"] / speed).round(2), atol=1e-9)
    closing = speed - f["precedingXVelocity"].abs()
    expected_ttc = np.where(closing > 0, (f["dhw"] / closing).round(2), 0.0)
    assert np.allclose(f["ttc"], expected_ttc, atol=1e-9)


def _expected_neighbours(along: pl.DataFrame, frames: int = 200) -> pl.DataFrame:
    """Brute force over every pair of vehicles at the same frame, for the first `frames` frames."""
    t = along.filter(pl.col("frame") <= frames).select(
        "frame", "id", "laneId", "drivingDirection", "front", "rear"
    )
    o = t.select("frame", o_id="id", o_lane="laneId", o_front="front", o_rear="rear")
    pairs = t.join(o, on="frame").filter(pl.col("id") != pl.col("o_id"))
    left = pl.when(pl.col("drivingDirection") == 1).then(1).otherwise(-1)
    out = t.select("frame", "id")
    for side, offset in (("", 0), ("left", left), ("right", -left)):
        lane = pairs.filter(pl.col("o_lane") == pl.col("laneId") + offset)
        ahead = lane.filter(pl.col("o_rear") > pl.col("front")).sort("o_rear")
        behind = lane.filter(pl.col("o_front") < pl.col("rear")).sort("o_front", descending=True)
        names = {
            k: f"{side}{k}Id" if side else f"{k.lower()}Id"
            for k in ("Preceding", "Following", "Alongside")
        }
        parts = [(ahead, names["Preceding"]), (behind, names["Following"])]
        if side:
            beside = lane.filter(
                (pl.col("o_rear") <= pl.col("front")) & (pl.col("o_front") >= pl.col("rear"))
            )
            parts.append((beside.sort("o_rear", descending=True), names["Alongside"]))
        for frame, col in parts:
            nearest = frame.group_by("frame", "id").agg(pl.col("o_id").first().alias(col))
            out = out.join(nearest, on=["frame", "id"], how="left").with_columns(
                pl.col(col).fill_null(0)
            )
    return out


def test_every_neighbour_id_matches_a_brute_force_search(along: pl.DataFrame) -> None:
    expected = _expected_neighbours(along)
    columns = [c for c in expected.columns if c.endswith("Id")]
    assert len(columns) == 8
    got = along.select("frame", "id", *columns).join(expected, on=["frame", "id"], suffix="_bf")
    assert got.height == expected.height > 1000
    for c in columns:
        assert (got[c] == got[f"{c}_bf"]).all(), c
    assert (got["leftAlongsideId"] > 0).any() and (got["rightPrecedingId"] > 0).any()


def test_lane_changes_and_leader_changes_happen(recording: dict, along: pl.DataFrame) -> None:
    assert (recording["tracksMeta"]["numLaneChanges"] > 0).sum() >= 2
    t = along.sort("id", "frame").with_columns(
        prev_leader=pl.col("precedingId").shift(1).over("id")
    )
    switches = t.filter(
        (pl.col("prev_leader") > 0)
        & (pl.col("precedingId") > 0)
        & (pl.col("prev_leader") != pl.col("precedingId"))
    )
    assert switches.height > 0
    # a vehicle changing into a lane becomes the new leader of the vehicle behind it there
    moved = t.with_columns(prev_lane=pl.col("laneId").shift(1).over("id")).filter(
        pl.col("prev_lane").is_not_null() & (pl.col("prev_lane") != pl.col("laneId"))
    )
    cut_in = switches.join(moved.select("frame", precedingId="id"), on=["frame", "precedingId"])
    assert cut_in.height > 0


def test_trucks_are_longer_and_keep_to_the_two_rightmost_lanes(
    along: pl.DataFrame, recording: dict
) -> None:
    meta = recording["tracksMeta"]
    trucks, cars = meta.filter(pl.col("class") == "Truck"), meta.filter(pl.col("class") == "Car")
    assert trucks["width"].min() > cars["width"].max()
    lanes = along.filter(pl.col("id").is_in(trucks["id"].implode()))["laneId"].unique().to_list()
    assert set(lanes) <= {2, 3, 7, 8}


def test_same_seed_gives_byte_identical_files(tmp_path: Path) -> None:
    a = generate(tmp_path / "a", TINY)[0].parent
    b = generate(tmp_path / "b", TINY)[0].parent
    c = generate(tmp_path / "c", SyntheticConfig(**{**TINY.__dict__, "seed": 6}))[0].parent
    for name in ("01_tracks.csv", "01_tracksMeta.csv", "01_recordingMeta.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    assert (a / "01_tracks.csv").read_bytes() != (c / "01_tracks.csv").read_bytes()


def test_a_recording_does_not_depend_on_how_many_are_generated(tmp_path: Path) -> None:
    one = generate(tmp_path / "one", TINY)
    two = generate(tmp_path / "two", SyntheticConfig(**{**TINY.__dict__, "n_recordings": 2}))
    assert [p.name for p in two] == ["01_tracks.csv", "02_tracks.csv"]
    assert one[0].read_bytes() == two[0].read_bytes() != two[1].read_bytes()
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == [
        "01_recordingMeta.csv",
        "01_tracks.csv",
        "01_tracksMeta.csv",
        "02_recordingMeta.csv",
        "02_tracks.csv",
        "02_tracksMeta.csv",
    ]


@pytest.mark.parametrize(
    "change",
    [
        {"n_recordings": 0},
        {"duration_s": -1.0},
        {"duration_s": 0.01},
        {"lanes_per_direction": 0},
        {"lanes_per_direction": 9},
        {"demand_veh_h_lane": float("nan")},
        {"demand_veh_h_lane": 0.0},
        {"road_length_m": 5000.0},
        {"time_gap_normal": (1.7, 1.3)},
        {"style_shares": (0.0, 0.0, 0.0)},
        {"car_length_m": (4.0,)},
    ],
)
def test_bad_config_raises_option_error_naming_the_field(change: dict) -> None:
    with pytest.raises(OptionError, match="SyntheticConfig"):
        SyntheticConfig(**change)


def test_generated_files_read_back_through_the_highd_reader(recording: dict) -> None:
    from data_adapters import highd
    from data_adapters.pairing import pairs_from_tracks
    from data_adapters.schema import TRACKS

    tracks = highd.read_tracks(recording["folder"])
    table = tracks.collect()
    assert table.height == recording["tracks"].height
    assert all(table.schema[c] == t for c, t in TRACKS.items())
    assert (table["v"] > 0).all()
    assert set(table["vehicle_class"].unique()) == {"car", "truck"}
    pairs = pairs_from_tracks(tracks).filter(pl.col("lead_x").is_not_null()).collect()
    assert pairs.height == (recording["tracks"]["precedingId"] > 0).sum()
    assert np.allclose(pairs["gap"], pairs["src_dhw"], atol=1e-6)


@settings(max_examples=6, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    lanes=st.integers(1, 4),
    demand=st.floats(600.0, 2500.0),
    lane_change_rate=st.floats(0.0, 1.0),
)
def test_any_config_gives_gaps_lanes_and_meta_that_agree(
    seed: int, lanes: int, demand: float, lane_change_rate: float
) -> None:
    cfg = SyntheticConfig(
        duration_s=4.0,
        warmup_s=30.0,
        lanes_per_direction=lanes,
        seed=seed,
        demand_veh_h_lane=demand,
        lane_change_rate=lane_change_rate,
    )
    with tempfile.TemporaryDirectory() as tmp:
        generate(tmp, cfg)
        t = pl.read_csv(Path(tmp) / "01_tracks.csv")
        meta = pl.read_csv(Path(tmp) / "01_tracksMeta.csv")
    t = t.join(meta.select("id", "drivingDirection"), on="id")
    d1 = t.filter(pl.col("drivingDirection") == 1)
    d2 = t.filter(pl.col("drivingDirection") == 2)
    assert set(d1["laneId"].unique()) <= set(range(2, lanes + 2))
    assert set(d2["laneId"].unique()) <= set(range(lanes + 3, 2 * lanes + 3))
    assert (d1["xVelocity"] <= 0).all() and (d2["xVelocity"] >= 0).all()
    assert (t.filter(pl.col("precedingId") > 0)["dhw"] > 0).all()
    counts = t.group_by("id").len().join(meta, on="id")
    assert counts.height == meta.height and (counts["len"] == counts["numFrames"]).all()
