"""OpenACC reader: the real fixture files parse with the counts and IVS ranges their PROVENANCE.md
records; acceleration smoothing is exact on ramps and never crosses a hole; bad files raise typed
errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.signal import savgol_filter

from data_adapters import openacc
from data_adapters.errors import (
    DtypeError,
    DuplicateKeyError,
    EmptySelectionError,
    InputError,
    InvalidValueError,
    MissingColumnError,
    MissingFileError,
    TimeOrderError,
)
from data_adapters.schema import PAIRS, TRACKS, require_columns
from data_adapters.signals import savgol_derivative

FIXTURES = Path(__file__).parent / "fixtures" / "openacc"
DYNAMIC = FIXTURES / "dynamic_part22.csv"
MANUAL_CUT = FIXTURES / "handling_part40_cut.csv"

# IVS<k> ranges [m] recorded in tests/fixtures/openacc/PROVENANCE.md (rounded to 0.1 m).
DYNAMIC_IVS = {
    1: (8.8, 22.5),
    2: (10.1, 23.9),
    3: (8.4, 19.5),
    4: (9.4, 22.7),
    5: (5.3, 13.9),
    6: (8.6, 15.7),
    7: (8.8, 15.0),
    8: (7.6, 21.1),
}
CUT_IVS = {2: (25.1, 30.4), 3: (17.1, 46.2), 4: (3.9, 12.9), 5: (11.3, 40.6)}


def campaign_csv(
    path: Path,
    speeds: dict[int, list],
    gaps: dict[int, list] | None = None,
    acc: str = "0",
    start: float = 100.0,
) -> Path:
    """Write a minimal campaign CSV: vehicles k with Speed<k>, E<k> (= along-path metres, sample
    index), N<k> = 0, plus IVS columns; None = empty cell."""
    n = len(next(iter(speeds.values())))
    cols = {"Time": [f"{start + i / 10:.1f}" for i in range(n)]}
    for k, v in speeds.items():
        cols[f"Speed{k}"] = ["" if x is None else repr(float(x)) for x in v]
        cols[f"E{k}"] = ["" if x is None else str(i - 20 * k) for i, x in enumerate(v)]
        cols[f"N{k}"] = ["" if x is None else "0.0" for x in v]
    for k, g in (gaps or {}).items():
        cols[f"IVS{k}"] = ["" if x is None else repr(float(x)) for x in g]
    names = ",".join(f"CAR{k}" for k in speeds)
    head = [
        "Date,8,10,2019",
        f"Vehicle_order,{names},",
        f"Number_of_vehicles,{len(speeds)}",
        f"ACC,{acc}",
        "Distance_setting,",
    ]
    rows = [",".join(cols)] + [",".join(c[i] for c in cols.values()) for i in range(n)]
    path.write_bytes(("\r\n".join(head + rows) + "\r\n").encode())
    return path


def follow(speeds: list) -> tuple[dict[int, list], dict[int, list]]:
    """Speeds of vehicle 2 behind a vehicle 1 at a constant 10 m/s, with a 12 m gap."""
    n = len(speeds)
    return {1: [10.0] * n, 2: speeds}, {1: [12.0] * n}


def test_dynamic_part22_counts_and_gap_ranges():
    data = openacc.read(DYNAMIC)
    pairs, tracks = data.pairs.collect(), data.tracks.collect()
    require_columns(pairs.schema, PAIRS, "pairs")
    require_columns(tracks.schema, TRACKS, "tracks")
    assert data.hz == 10.0 and data.source == "openacc"
    assert sorted(tracks["vehicle_id"].unique()) == list(range(1, 10))
    assert tracks["frame"].min() == 0 and tracks["frame"].max() == 328  # 329 samples at 10 Hz
    assert (tracks.filter(pl.col("vehicle_id") == 1)).height == 329
    ranges = pairs.group_by("leader_id").agg(pl.col("gap").min(), pl.col("gap").max().alias("hi"))
    got = {k: (round(lo, 1), round(hi, 1)) for k, lo, hi in ranges.iter_rows()}
    assert got == DYNAMIC_IVS
    assert (pairs["follower_id"] - pairs["leader_id"]).unique().to_list() == [1]


def test_dynamic_part22_metadata_per_pair():
    pairs = openacc.read(DYNAMIC).pairs.collect()
    meta = pairs.group_by("follower_id").agg(
        pl.col("acc_mode", "gap_setting", "vehicle_model", "source_file").unique()
    )
    assert meta.filter(pl.col("follower_id") == 2)["vehicle_model"].to_list() == [["MAZDA_3"]]
    assert meta.filter(pl.col("follower_id") == 9)["vehicle_model"].to_list() == [["AUDI_A4"]]
    assert pairs["acc_mode"].unique().to_list() == ["acc"]
    assert pairs["gap_setting"].unique().to_list() == ["S"]
    assert pairs["source_file"].unique().to_list() == ["dynamic_part22.csv"]
    assert pairs["recording_id"].unique().to_list() == ["dynamic_part22"]


def test_short_hole_bridged_long_hole_split():
    tracks = openacc.read(DYNAMIC).tracks.collect()
    # vehicle 9: rows 1-3 empty (edge: dropped), rows 24-26 empty (3 samples: bridged).
    nine = tracks.filter(pl.col("vehicle_id") == 9)["frame"]
    assert nine.to_list() == list(range(3, 329))
    cut = openacc.read(MANUAL_CUT)
    four = cut.tracks.collect().filter(pl.col("vehicle_id") == 4)["frame"].to_list()
    assert set(range(153, 160)).isdisjoint(four) and {152, 160} <= set(four)
    pairs = cut.pairs.collect()
    behind_four = pairs.filter(pl.col("follower_id").is_in([4, 5]))
    assert set(range(153, 160)).isdisjoint(behind_four["frame"].to_list())


def test_manual_cut_ranges_and_header():
    pairs = openacc.read(MANUAL_CUT).pairs.collect()
    got = {
        k: (round(lo, 1), round(hi, 1))
        for k, lo, hi in pairs.group_by("leader_id")
        .agg(pl.col("gap").min(), pl.col("gap").max().alias("h"))
        .iter_rows()
    }
    assert got == CUT_IVS
    assert pairs["acc_mode"].unique().to_list() == ["manual"]
    assert pairs["gap_setting"].null_count() == pairs.height


def test_pairs_identity_and_lengths():
    cfg = openacc.OpenACCConfig(vehicle_length=4.0)
    pairs = openacc.read(MANUAL_CUT, cfg).pairs.collect()
    np.testing.assert_allclose(pairs["lead_x"] - pairs["ego_x"], pairs["gap"] + 4.0, atol=1e-9)
    assert pairs["ego_length"].unique().to_list() == [4.0]


def test_speed_ramp_acceleration_equals_slope(tmp_path):
    n = 60
    follower = [10 + 0.05 * i for i in range(n)]  # +0.05 m/s per 0.1 s = 0.5 m/s^2
    leader = [20 - 0.1 * i for i in range(n)]  # -1.0 m/s^2
    data = openacc.read(
        campaign_csv(tmp_path / "ramp.csv", {1: leader, 2: follower}, gaps={1: [15.0] * n})
    )
    pairs = data.pairs.collect()
    assert pairs.height == n
    np.testing.assert_allclose(pairs["ego_a"], 0.5, atol=1e-9)
    np.testing.assert_allclose(pairs["lead_a"], -1.0, atol=1e-9)
    np.testing.assert_allclose(pairs["t"], np.arange(n) / 10)


def test_x_is_along_path_distance(tmp_path):
    n = 30  # E grows 1 m per sample, N constant: 1 m per sample along the path
    tracks = (
        openacc.read(
            campaign_csv(tmp_path / "x.csv", {1: [10.0] * n, 2: [10.0] * n}, gaps={1: [15.5] * n})
        )
        .tracks.collect()
        .sort("vehicle_id")
    )
    np.testing.assert_allclose(tracks["x"], np.tile(np.arange(n, dtype=float), 2))
    assert tracks["leader_id"].to_list() == [None] * n + [1] * n


def test_smoothing_never_crosses_a_missing_sample(tmp_path):
    up = [10 + 0.05 * i for i in range(40)]  # 0.5 m/s^2
    down = [30 - 0.1 * i for i in range(40)]  # -1.0 m/s^2, after a jump
    speeds = up + [None] * 5 + down
    tracks = openacc.read(campaign_csv(tmp_path / "hole.csv", *follow(speeds))).tracks.collect()
    tracks = tracks.filter(pl.col("vehicle_id") == 2)
    before, after = tracks.filter(pl.col("frame") < 40), tracks.filter(pl.col("frame") > 44)
    assert before.height == 40 and after.height == 40
    np.testing.assert_allclose(before["a"], 0.5, atol=1e-9)
    np.testing.assert_allclose(after["a"], -1.0, atol=1e-9)


def test_hole_of_max_bridge_samples_is_interpolated(tmp_path):
    speeds = [10 + 0.05 * i for i in range(40)]
    speeds[20:23] = [None] * 3
    tracks = openacc.read(campaign_csv(tmp_path / "b.csv", *follow(speeds))).tracks.collect()
    tracks = tracks.filter(pl.col("vehicle_id") == 2)
    assert tracks["frame"].to_list() == list(range(40))
    np.testing.assert_allclose(tracks["v"][20:23], [11.0, 11.05, 11.1])
    np.testing.assert_allclose(tracks["a"], 0.5, atol=1e-9)


def test_folder_and_manual_only():
    everything = openacc.read(FIXTURES).pairs.collect()
    assert sorted(everything["recording_id"].unique()) == ["dynamic_part22", "handling_part40_cut"]
    manual = openacc.read(FIXTURES, openacc.OpenACCConfig(manual_only=True)).pairs.collect()
    assert manual["recording_id"].unique().to_list() == ["handling_part40_cut"]


def test_attribution_says_what_changed():
    text = openacc.read(DYNAMIC).attribution
    assert "CC BY 4.0" in text and "changes were made" in text and "Savitzky" in text


def _lines(path: Path) -> list[str]:
    return path.read_bytes().decode().split("\r\n")


@pytest.mark.parametrize(
    ("edit", "error", "where"),
    [
        (lambda ls: ["Dates,8,10,2019", *ls[1:]], DtypeError, "line 1"),
        (
            lambda ls: [*ls[:5], "Time,Spd1,E1,N1,Spd2,E2,N2,IVS1", *ls[6:]],
            MissingColumnError,
            "line 6",
        ),
        (lambda ls: [*ls[:9], ls[9] + ",1.0", *ls[10:]], DtypeError, "line 10"),
        (lambda ls: [*ls[:7], ls[7].replace(",10.0,", ",ten,", 1), *ls[8:]], DtypeError, "line 8"),
        (
            lambda ls: [*ls[:7], ls[7].replace(",10.0,", ",nan,", 1), *ls[8:]],
            InvalidValueError,
            "Speed1",
        ),
        (lambda ls: [*ls[:8], ls[6], *ls[8:]], TimeOrderError, "line 9"),
        (lambda ls: [*ls[:7], ls[6], *ls[7:]], DuplicateKeyError, "line 8"),
        (lambda ls: [*ls[:3], "ACC,7", *ls[4:]], DtypeError, "line 4"),
    ],
)
def test_bad_files_raise_typed_errors(tmp_path, edit, error, where):
    good = campaign_csv(tmp_path / "good.csv", *follow([9.0] * 20))
    bad = tmp_path / "bad.csv"
    bad.write_bytes("\r\n".join(edit(_lines(good))).encode())
    with pytest.raises(error) as info:
        openacc.read(bad)
    assert "bad.csv" in str(info.value) and where in str(info.value)


def test_missing_inputs(tmp_path):
    with pytest.raises(MissingFileError):
        openacc.read(tmp_path / "nope.csv")
    with pytest.raises(MissingFileError):
        openacc.read(tmp_path)
    no_speed = tmp_path / "x.csv"
    no_speed.write_text(
        "Date,1\nVehicle_order,A,\nNumber_of_vehicles,1\nACC,0\nDistance_setting,\nTime,IVS1\n1.0,3\n"
    )
    with pytest.raises(MissingColumnError, match="Speed"):
        openacc.read(no_speed)
    with pytest.raises(EmptySelectionError):
        openacc.read(DYNAMIC, openacc.OpenACCConfig(manual_only=True))


def _mangle(text: str, data) -> str:
    """Apply a few random edits: delete, duplicate or replace a span, or insert junk."""
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        j = data.draw(st.integers(i, min(len(text), i + 40)))
        junk = data.draw(st.text(alphabet=',.-e\r\n0123456789naifNAx "', max_size=8))
        op = data.draw(st.sampled_from(["delete", "insert", "replace", "duplicate"]))
        text = {
            "delete": text[:i] + text[j:],
            "insert": text[:i] + junk + text[i:],
            "replace": text[:i] + junk + text[j:],
            "duplicate": text[:j] + text[i:j] + text[j:],
        }[op]
    return text


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mangled_campaign_csv_raises_only_input_errors(tmp_path, data):
    good = campaign_csv(
        tmp_path / "good.csv",
        {1: [10 + 0.1 * i for i in range(25)], 2: [9.0] * 25},
        gaps={1: [12.0] * 25},
    )
    bad = tmp_path / "mangled.csv"
    bad.write_bytes(_mangle(good.read_bytes().decode(), data).encode())
    try:
        result = openacc.read(bad)
        result.pairs.collect()
    except InputError:
        pass


def test_savgol_derivative_matches_scipy_per_run():
    rng = np.random.default_rng(1)
    runs = np.repeat(np.arange(6), [30, 11, 5, 50, 12, 40])
    speed = 15 + np.cumsum(rng.normal(0, 0.1, len(runs)))
    ours = savgol_derivative(speed, runs, 11, 2, 0.1)
    for r in range(6):
        part = speed[runs == r]
        want = (
            savgol_filter(part, 11, 2, deriv=1, delta=0.1, mode="interp")
            if len(part) >= 11
            else np.full(len(part), np.nan)
        )
        np.testing.assert_allclose(ours[runs == r], want, atol=1e-9)
