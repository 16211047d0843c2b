"""highD reader on the hand-written fixture (tests/fixtures/highd): bounding box to centre, both
driving directions normalised, leaders, selection, and mangled files raising only our errors."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from data_adapters import highd
from data_adapters.errors import DtypeError, DuplicateKeyError, InputError, MissingFileError
from data_adapters.schema import TRACKS

FIXTURE = Path(__file__).parent / "fixtures" / "highd"


@pytest.fixture(scope="module")
def tracks() -> pl.DataFrame:
    return highd.read_tracks(FIXTURE).collect()


def _row(tracks: pl.DataFrame, rec: str, vehicle: int, frame: int) -> dict:
    return tracks.filter(recording_id=rec, vehicle_id=vehicle, frame=frame).row(0, named=True)


def test_schema_is_tracks_plus_source_columns(tracks):
    assert dict(tracks.schema) == {
        **TRACKS,
        "src_dhw": pl.Float64,
        "src_thw": pl.Float64,
        "src_ttc": pl.Float64,
        "direction": pl.Int32,
    }
    assert tracks.height == 50 + 60
    assert tracks["recording_id"].unique().sort().to_list() == ["01", "02"]


def test_direction_2_centre_and_signs(tracks):
    # 01_tracks.csv line of id 2, frame 1: x=70, y=25.2, width=4 (length), height=2, xVelocity=16
    row = _row(tracks, "01", 2, 1)
    assert row["x"] == pytest.approx(72.0)  # 70 + 4 / 2
    assert row["y"] == pytest.approx(26.2)  # 25.2 + 2 / 2
    assert (row["v"], row["a"]) == pytest.approx((16.0, -0.2))
    assert (row["length"], row["width"]) == (4.0, 2.0)
    assert (row["leader_id"], row["lane_id"], row["vehicle_class"]) == (1, 5, "car")
    assert row["src_dhw"] == 26.0 and row["t"] == 0.0
    assert _row(tracks, "01", 2, 10)["t"] == pytest.approx(9 / 25)


def test_direction_1_rotated_so_x_grows_forward(tracks):
    # id 4, frame 1: x=330, y=12.3, width=4.5, height=1.8, xVelocity=-20, xAcceleration=+0.1
    row = _row(tracks, "01", 4, 1)
    assert row["x"] == pytest.approx(-332.25)  # -(330 + 4.5 / 2)
    assert row["y"] == pytest.approx(-13.2)  # -(12.3 + 1.8 / 2)
    assert (row["v"], row["a"]) == pytest.approx((20.0, -0.1))
    assert row["direction"] == 1 and row["vehicle_class"] == "car"
    later = _row(tracks, "01", 4, 10)
    assert later["x"] - row["x"] == pytest.approx(9 * 0.8)  # moved 7.2 m forward
    assert tracks["v"].min() > 0


def test_preceding_id_zero_is_a_null_leader(tracks):
    assert tracks.filter(recording_id="01", vehicle_id=1)["leader_id"].null_count() == 10
    truck = _row(tracks, "01", 3, 1)
    assert truck["leader_id"] is None and truck["vehicle_class"] == "truck"


def test_choose_recordings_by_id():
    chosen = highd.read_tracks(FIXTURE, ["2"]).collect()
    assert chosen["recording_id"].unique().to_list() == ["02"]
    assert highd.list_recordings(FIXTURE) == ["01", "02"]
    with pytest.raises(MissingFileError, match=r"07_tracks\.csv"):
        highd.read_tracks(FIXTURE, ["07"])


def test_meta_carries_frame_rate_and_class():
    meta = highd.read_meta(FIXTURE, ["01"])
    assert meta.height == 5 and set(meta["frameRate"]) == {25.0}
    assert meta.filter(id=3)["class"].item() == "Truck"


def _mangle(text: str, edits: list[tuple[int, str]]) -> str:
    for pos, piece in edits:
        at = pos % (len(text) + 1)
        text = text[:at] + piece + text[at + 1 :]
    return text


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    edits=st.lists(
        st.tuples(
            st.integers(0, 5000),
            st.sampled_from(
                ["", ",", "\n", "x", "-", ".", "nan", "inf", "9", "0", " ", "1e999", "Car"]
            ),
        ),
        min_size=1,
        max_size=4,
    ),
    kind=st.sampled_from(["tracks", "tracksMeta", "recordingMeta"]),
)
def test_mangled_files_raise_only_input_errors(edits, kind):
    with tempfile.TemporaryDirectory() as tmp:
        for f in FIXTURE.glob("01_*.csv"):
            shutil.copy(f, tmp)
        target = Path(tmp) / f"01_{kind}.csv"
        target.write_text(_mangle(target.read_text(), edits))
        try:
            highd.read_tracks(tmp).collect()
        except InputError as err:
            assert str(target.name) in str(err) or tmp in str(err)


def test_rows_sorted_by_frame_read_the_same_and_duplicates_still_found(tmp_path):
    for f in FIXTURE.glob("01_*.csv"):
        shutil.copy(f, tmp_path)
    file = tmp_path / "01_tracks.csv"
    by_frame = pl.read_csv(file).sort("frame", "id")  # vehicles' rows interleaved
    by_frame.write_csv(file)
    key = ["vehicle_id", "frame"]
    expected = highd.read_tracks(FIXTURE, ["01"]).collect().sort(key)
    assert highd.read_tracks(tmp_path).collect().sort(key).equals(expected)
    pl.concat([by_frame, by_frame.slice(3, 1)]).write_csv(file)
    with pytest.raises(DuplicateKeyError, match="line 52"):
        highd.read_tracks(tmp_path)


def test_without_lateral_columns_the_rest_reads_the_same_and_y_is_not_read(tmp_path):
    full = highd.read_tracks(FIXTURE).collect()
    slim = highd.read_tracks(FIXTURE, lateral=False).collect()
    assert slim.equals(full.drop("y", "width"))
    for f in FIXTURE.glob("01_*.csv"):
        shutil.copy(f, tmp_path)
    file = tmp_path / "01_tracks.csv"
    pl.read_csv(file).with_columns(pl.col("y").cast(pl.String).replace("25.2", "abc")).write_csv(
        file
    )
    assert highd.read_tracks(tmp_path, lateral=False).collect().height == 50
    with pytest.raises(DtypeError, match="column 'y'"):
        highd.read_tracks(tmp_path)
