"""Trace extraction: hand-computed gaps and headways from the highD fixture, the paper's filters
(lane change, leader change, speed, duration), resampling (exact at 25 Hz, interpolated at
10 Hz, never across a gap), lag features and the per-filter counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aa_viz.config import FollowingConfig
from aa_viz.data import extract as following
from aa_viz.data import ingest as ingest_module
from aa_viz.data.extract import extract_batches, extract_following
from aa_viz.errors import OptionError
from data_adapters import highd, pairing
from data_adapters.errors import DuplicateKeyError, EmptySelectionError, InvalidValueError
from data_adapters.pairing import pairs_from_tracks
from data_adapters.schema import FOLLOWING, PAIRS, PairData, conform

FIXTURE = Path(__file__).parent / "fixtures" / "highd"
SHORT = FollowingConfig(min_duration_s=0.16)  # the fixture's traces are 10 and 20 frames long


def make_pairs(t: np.ndarray, hz: float, **columns) -> pl.LazyFrame:
    """A follower (id 1) behind a leader (id 2): frame = t * hz; defaults give a steady 20 m/s
    follower 30 m (bumper to bumper) behind a 4.5 m leader."""
    ego_x = columns.pop("ego_x", 20.0 * t)
    base = {
        "recording_id": "r",
        "follower_id": 1,
        "leader_id": 2,
        "frame": np.rint(t * hz).astype(int),
        "t": t,
        "ego_x": ego_x,
        "ego_v": 20.0,
        "ego_a": 0.0,
        "ego_length": 4.5,
        "lead_x": ego_x + 34.5,
        "lead_v": 20.0,
        "lead_a": 0.0,
        "lead_length": 4.5,
        "gap": 30.0,
        "lane_id": 1,
        "vehicle_class": "car",
    }
    base.update(columns)
    return conform(pl.DataFrame(base).lazy(), PAIRS)


def extract(pairs: pl.LazyFrame, hz: float, **cfg):
    return extract_following(PairData(pairs=pairs, source="test", hz=hz), FollowingConfig(**cfg))


@pytest.fixture(scope="module")
def fixture_result():
    tracks = highd.read_tracks(FIXTURE)
    return extract_following(
        PairData(pairs=pairs_from_tracks(tracks), source="highd", hz=25.0), SHORT
    )


def test_pairs_join_leader_at_same_frame():
    pairs = pairs_from_tracks(highd.read_tracks(FIXTURE, ["01"])).collect()
    first = pairs.filter(frame=1).sort("follower_id")
    # follower 2: leader rear at 100, own front at 70 + 4 -> 26 m; follower 4 (toward -x):
    # own front at 330, leader rear at 300 + 10 -> 20 m; follower 5 (truck): 70 - (40 + 12) = 18 m
    assert first.filter(follower_id=2)["gap"].item() == pytest.approx(26.0)
    assert first.filter(follower_id=4)["gap"].item() == pytest.approx(20.0)
    assert first.filter(follower_id=5)["gap"].item() == pytest.approx(18.0)
    assert first.filter(follower_id=1)["lead_x"].item() is None  # no leader: kept, null lead
    assert list(pairs.columns[: len(PAIRS)]) == list(PAIRS)


def test_pairs_same_by_row_arithmetic_and_by_join():
    tracks = highd.read_tracks(FIXTURE).collect()
    key = ["recording_id", "follower_id", "frame"]
    fast = pairs_from_tracks(tracks.lazy()).collect().sort(key)
    shuffled = tracks.sample(fraction=1.0, shuffle=True, seed=3)  # not contiguous: hash join
    assert pairs_from_tracks(shuffled.lazy()).collect().sort(key).equals(fast)
    holed = tracks.filter(
        ~((pl.col("recording_id") == "01") & (pl.col("vehicle_id") == 1) & (pl.col("frame") == 5))
    )
    pairs = pairs_from_tracks(holed.lazy()).collect().filter(recording_id="01", follower_id=2)
    assert pairs.filter(frame=5)["lead_x"].item() is None  # the leader is absent there
    assert pairs.filter(frame=6)["gap"].item() == pytest.approx(26.8)


def test_fixture_gaps_and_headways_by_hand(fixture_result):
    out = fixture_result.following
    assert list(out.columns[: len(FOLLOWING)]) == list(FOLLOWING)
    two = out.filter(trace_id="highd:01:0002:0").sort("step")
    # every 2nd frame from frame 1; steps 0..2 are frames 5, 7, 9 (k = frame - 1 = 4, 6, 8)
    assert two["t"].to_list() == pytest.approx([4 / 25, 6 / 25, 8 / 25])
    assert two["gap"].to_list() == pytest.approx([26.64, 26.96, 27.28])  # 26 + 0.16 k
    assert two["headway"].to_list() == pytest.approx([26.64 / 16, 26.96 / 16, 27.28 / 16])
    assert two["rel_v"].to_list() == pytest.approx([4.0] * 3)
    four = out.filter(trace_id="highd:01:0004:0").sort("step")
    assert four["gap"].to_list() == pytest.approx([20.8, 21.2, 21.6])  # 20 + 0.2 k
    assert four["headway"].to_list() == pytest.approx([1.04, 1.06, 1.08])
    assert four["ego_a"].to_list() == pytest.approx([-0.1] * 3)


def test_fixture_counts_per_filter(fixture_result):
    counts = {r["filter"]: r for r in fixture_result.counts.iter_rows(named=True)}
    assert list(counts) == [
        "input",
        "vehicle_class",
        "lane_change",
        "no_leader",
        "leader_change",
        "data_gap",
        "min_speed",
        "resample",
        "lag_warmup",
        "max_duration",
        "min_duration",
    ]
    assert (counts["input"]["vehicles_left"], counts["input"]["rows_left"]) == (8, 110)
    assert counts["vehicle_class"]["vehicles_removed"] == 2  # the two trucks of recording 01
    assert counts["lane_change"]["vehicles_removed"] == 1  # 02/3 moves from lane 6 to lane 5
    assert counts["no_leader"]["rows_removed"] == 30  # 01/1 and 02/1 lead their lanes
    assert counts["leader_change"]["traces_left"] == 4  # 02/2: leader 1, then 3
    assert counts["resample"]["rows_left"] == 20 and counts["lag_warmup"]["rows_left"] == 12


def test_leader_change_splits_and_lane_change_policy(fixture_result):
    ids = fixture_result.following["trace_id"].unique().sort().to_list()
    assert ids == ["highd:01:0002:0", "highd:01:0004:0", "highd:02:0002:0", "highd:02:0002:1"]
    pieces = fixture_result.following.filter(follower_id=2, recording_id="02")
    assert pieces.group_by("trace_id").agg(pl.col("leader_id").unique()).sort("trace_id")[
        "leader_id"
    ].to_list() == [[1], [3]]
    assert pieces.filter(trace_id="highd:02:0002:1")["gap"].to_list() == pytest.approx([26.0] * 3)
    tracks = highd.read_tracks(FIXTURE, ["02"])
    split = extract_following(
        PairData(pairs=pairs_from_tracks(tracks), source="highd", hz=25.0),
        FollowingConfig(min_duration_s=0.16, lane_change="split"),
    )
    three = split.following.filter(follower_id=3)
    assert three["trace_id"].unique().to_list() == ["highd:02:0003:0"]  # the part in lane 5
    assert three["gap"].to_list() == pytest.approx([16.0] * 3)


def test_resampling_25hz_takes_every_second_frame_exactly():
    t = np.arange(300) / 25
    noise = np.random.default_rng(0).normal(size=300)
    out = extract(make_pairs(t, 25.0, ego_a=noise), 25.0).following
    assert out["ego_a"].to_list() == noise[4::2].tolist()  # exact copies, steps from frame 4
    assert out["t"].to_list() == t[4::2].tolist()
    assert out["step"].to_list() == list(range(len(out)))


def test_resampling_10hz_interpolates_onto_the_grid():
    t = np.arange(200) / 10
    speed = 20 + np.sin(t)
    out = extract(make_pairs(t, 10.0, ego_v=speed), 10.0).following
    grid = 0.16 + 0.08 * np.arange(len(out))
    assert out["t"].to_numpy() == pytest.approx(grid)
    expected = np.interp(grid, t, speed)  # linear between the two samples around each point
    assert out["ego_v"].to_numpy() == pytest.approx(expected, abs=1e-12)
    assert out["ego_x"].to_numpy() == pytest.approx(20 * grid)


def test_no_interpolation_across_a_gap_but_short_holes_are_bridged():
    t = np.concatenate([np.arange(0, 12, 0.1), np.arange(12.5, 25, 0.1)])  # 0.5 s hole at 12 s
    out = extract(make_pairs(t, 10.0), 10.0).following
    assert out["trace_id"].unique().sort().to_list() == ["test:r:0001:0", "test:r:0001:1"]
    assert not ((out["t"] > 11.9 + 1e-9) & (out["t"] < 12.5 - 1e-9)).any()
    assert out.filter(trace_id="test:r:0001:1")["t"].min() == pytest.approx(12.5 + 0.16)
    t = np.concatenate([np.arange(0, 12, 0.1), np.arange(12.2, 25, 0.1)])  # 0.3 s: bridged
    bridged = extract(make_pairs(t, 10.0), 10.0).following
    assert bridged["trace_id"].n_unique() == 1
    assert np.diff(bridged["t"].to_numpy()) == pytest.approx(0.08)


def test_speed_dip_splits_and_short_pieces_are_dropped():
    t = np.arange(0, 40, 0.04)
    speed = np.where((t >= 15) & (t < 16), 5.0, 20.0)  # below 6 m/s for one second
    out = extract(make_pairs(t, 25.0, ego_v=speed), 25.0)
    assert out.following["ego_v"].min() >= 6.0
    assert out.following["trace_id"].n_unique() == 2
    counts = {r["filter"]: r for r in out.counts.iter_rows(named=True)}
    assert counts["min_speed"]["rows_removed"] == 25
    assert counts["min_speed"]["traces_removed"] == -1  # one trace became two
    with pytest.raises(EmptySelectionError, match="'min_duration'"):  # 5 s left at speed
        extract(make_pairs(t, 25.0, ego_v=np.where(t < 5, 20.0, 3.0)), 25.0)


def test_lags_are_the_lead_state_one_and_two_steps_back():
    t = np.arange(300) / 25
    lead_a = np.cos(t)
    out = extract(make_pairs(t, 25.0, lead_a=lead_a, lead_v=20 + t), 25.0).following
    grid_a = lead_a[::2]
    assert out["lead_a_lag1"].to_list() == grid_a[1:-1].tolist()
    assert out["lead_a_lag2"].to_list() == grid_a[:-2].tolist()
    assert out["lead_v_lag1"].to_numpy() == pytest.approx(out["lead_v"].to_numpy() - 0.08)


def test_empty_selection_names_the_filter():
    t = np.arange(300) / 25
    with pytest.raises(EmptySelectionError, match="'vehicle_class'") as err:
        extract(make_pairs(t, 25.0), 25.0, vehicle_classes=("bus",))
    assert "--vehicle-classes" in err.value.fix


@settings(max_examples=25, deadline=None)
@given(
    hz=st.sampled_from([10.0, 12.5, 20.0, 25.0, 30.0]),
    seconds=st.floats(10.5, 30.0),
    gap=st.floats(1.0, 80.0),
    speed=st.floats(6.0, 40.0),
)
def test_grid_is_regular_and_headway_is_gap_over_speed(hz, seconds, gap, speed):
    t = np.arange(int(seconds * hz)) / hz
    out = extract(make_pairs(t, hz, gap=gap, ego_v=speed), hz).following
    for _, trace in out.group_by("trace_id"):
        assert np.diff(trace["t"].to_numpy()) == pytest.approx(0.08)
        assert trace["step"].to_list() == list(range(trace.height))
    assert (out["headway"] * out["ego_v"]).to_numpy() == pytest.approx(out["gap"].to_numpy())
    assert (out["t"].max() - out["t"].min()) >= 10.0 - 1e-9


def test_row_order_of_the_source_does_not_matter():
    t = np.arange(300) / 25
    pairs = pl.concat(
        [make_pairs(t, 25.0, ego_a=np.sin(t)), make_pairs(t, 25.0, follower_id=7, ego_a=np.cos(t))]
    )
    ordered = extract(pairs, 25.0).following
    shuffled = extract(pairs.collect().sample(fraction=1.0, shuffle=True, seed=1).lazy(), 25.0)
    assert shuffled.following.equals(ordered)
    assert ordered["trace_id"].unique().sort().to_list() == ["test:r:0001:0", "test:r:0007:0"]


def test_slices_give_the_same_result_as_one_pass(fixture_result, monkeypatch):
    monkeypatch.setattr(following, "CHUNK_ROWS", 7)  # every vehicle in a slice of its own
    tracks = highd.read_tracks(FIXTURE)
    sliced = extract_following(
        PairData(pairs=pairs_from_tracks(tracks), source="highd", hz=25.0), SHORT
    )
    assert sliced.following.equals(fixture_result.following)
    assert sliced.counts.equals(fixture_result.counts)


def test_empty_source_names_input():
    empty = make_pairs(np.arange(10) / 25, 25.0).head(0)
    with pytest.raises(EmptySelectionError, match="'input'"):
        extract(empty, 25.0)


def test_bad_pairs_name_column_follower_and_frame():
    t = np.arange(300) / 25
    speed = np.full(300, 20.0)
    speed[17] = np.nan
    with pytest.raises(InvalidValueError, match=r"'ego_v' .*follower 1, frame 17"):
        extract(make_pairs(t, 25.0, ego_v=speed), 25.0)
    twice = pl.concat([make_pairs(t, 25.0), make_pairs(t[5:6], 25.0)])
    with pytest.raises(DuplicateKeyError, match="frame 5"):
        extract(twice, 25.0)


def test_impossible_step_is_an_option_error():
    with pytest.raises(OptionError, match="--dt"):
        extract(make_pairs(np.arange(10) / 25, 25.0), 25.0, dt=0.0)


def test_windows_cut_long_traces_renumber_steps_and_keep_lags():
    t = np.arange(1125) / 25  # 45 s: 561 steps after the warm-up = windows of 250, 250, 61
    lead_a = np.sin(t)
    whole = extract(make_pairs(t, 25.0, lead_a=lead_a), 25.0).following
    out = extract(make_pairs(t, 25.0, lead_a=lead_a), 25.0, max_duration_s=20.0)
    windows = out.following.partition_by("trace_id", as_dict=True, maintain_order=True)
    assert [k[0] for k in windows] == ["test:r:0001:0", "test:r:0001:1"]  # 4.8-s tail dropped
    for trace in windows.values():
        assert trace["step"].to_list() == list(range(250))
    second = windows[("test:r:0001:1",)]
    assert second["t"][0] == pytest.approx(whole["t"][250])  # consecutive, no gap between windows
    assert second["lead_a_lag1"][0] == whole["lead_a"][249]  # lags from before the window start
    assert second["lead_a_lag2"][0] == whole["lead_a"][248]
    assert out.following.drop("trace_id", "step").equals(whole.head(500).drop("trace_id", "step"))
    counts = {r["filter"]: r for r in out.counts.iter_rows(named=True)}
    assert (
        counts["max_duration"]["traces_removed"] == -2
        and counts["max_duration"]["rows_removed"] == 0
    )
    assert (
        counts["min_duration"]["traces_removed"] == 1
        and counts["min_duration"]["rows_removed"] == 61
    )


def test_windows_off_by_default_or_inf_and_too_short_is_an_option_error():
    t = np.arange(1125) / 25
    whole = extract(make_pairs(t, 25.0), 25.0)
    assert whole.following["trace_id"].n_unique() == 1
    assert extract(make_pairs(t, 25.0), 25.0, max_duration_s=float("inf")).following.equals(
        whole.following
    )
    with pytest.raises(OptionError, match="--max-duration-s"):  # 5-s windows, 10-s minimum
        extract(make_pairs(t, 25.0), 25.0, max_duration_s=5.0)


def test_recordings_in_batches_give_the_same_traces_and_counts(fixture_result, monkeypatch):
    assert pairing._lead_by_row(highd.read_tracks(FIXTURE).collect()) is not None  # fast path
    monkeypatch.setattr(ingest_module, "BATCH_RECORDINGS", 1)  # 01, then 02, read ahead
    batched = extract_batches(ingest_module.read_highd_batches(FIXTURE), SHORT)
    assert batched.following.equals(fixture_result.following)
    assert batched.counts.equals(fixture_result.counts)


def test_following_alone_reads_no_tracks_and_gives_the_same_traces(fixture_result):
    batches = list(ingest_module.read_highd_batches(FIXTURE, keep_tracks=False))
    assert all(data.tracks is None for data in batches)
    alone = extract_batches(batches, SHORT)
    assert alone.following.equals(fixture_result.following)
    assert alone.counts.equals(fixture_result.counts)
