"""Generic pairs reader: unit conversions against hand-computed values, one-file-per-pair and
long-table layouts, derived accelerations and positions, column-map and bad-input errors."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aa_viz.commands._options import add_config_options, config_from_args
from data_adapters import pairs
from data_adapters.errors import (
    DtypeError,
    DuplicateKeyError,
    EmptySelectionError,
    InputError,
    InvalidValueError,
    MissingColumnError,
    MissingFileError,
    OptionError,
    TimeOrderError,
)
from data_adapters.pairs import PairsSpec
from data_adapters.schema import PAIRS, require_columns

N = 40


def pair_table(n: int = N, step: float = 0.1, **columns) -> pl.DataFrame:
    """A pair at constant speeds: follower 10, leader 12 (file units), gap 20, plus `columns`."""
    base = {
        "time": np.arange(n) * step,
        "ego_v": np.full(n, 10.0),
        "lead_v": np.full(n, 12.0),
        "gap": np.full(n, 20.0),
    }
    return pl.DataFrame({**base, **columns})


def write(frame: pl.DataFrame, path: Path) -> Path:
    if path.suffix == ".parquet":
        frame.write_parquet(path)
    else:
        frame.write_csv(path)
    return path


def read_one(tmp_path: Path, frame: pl.DataFrame, **spec) -> pl.DataFrame:
    return pairs.read(write(frame, tmp_path / "p.csv"), PairsSpec(**spec)).pairs.collect()


@pytest.mark.parametrize(
    ("unit", "metres_per_second"),
    [
        ("m/s", 10.0),
        ("km/h", 10 / 3.6),
        ("ft/s", 3.048),
        ("mph", 4.4704),
    ],
)
def test_speed_units(tmp_path, unit, metres_per_second):
    out = read_one(tmp_path, pair_table(), speed_unit=unit)
    np.testing.assert_allclose(out["ego_v"], metres_per_second)
    np.testing.assert_allclose(out["lead_v"], 1.2 * metres_per_second)


def test_sixty_mph_is_26_8224_m_per_s(tmp_path):
    out = read_one(tmp_path, pair_table(ego_v=np.full(N, 60.0)), speed_unit="mph")
    np.testing.assert_allclose(out["ego_v"], 26.8224)


def test_feet_and_milliseconds(tmp_path):
    frame = pair_table(step=100.0, ego_a=np.full(N, 1.0), lead_a=np.full(N, -2.0))
    data = pairs.read(
        write(frame, tmp_path / "p.csv"),
        PairsSpec(length_unit="ft", time_unit="ms", speed_unit="ft/s"),
    )
    out = data.pairs.collect()
    assert data.hz == 10.0
    np.testing.assert_allclose(out["gap"], 6.096)  # 20 ft
    np.testing.assert_allclose(out["ego_a"], 0.3048)
    np.testing.assert_allclose(out["lead_a"], -0.6096)
    np.testing.assert_allclose(out["t"], np.arange(N) * 0.1)


def test_column_map_and_schema(tmp_path):
    frame = pair_table().rename({"time": "Time", "ego_v": "v_f", "lead_v": "v_l", "gap": "s"})
    out = read_one(
        tmp_path,
        frame,
        columns=("time=Time", "ego_v=v_f", "lead_v=v_l", "gap=s"),
        speed_unit="km/h",
    )
    require_columns(out.schema, PAIRS, "pairs")
    np.testing.assert_allclose(out["ego_v"], 10 / 3.6)
    assert out["vehicle_class"].unique().to_list() == ["car"]


def test_derived_acceleration_and_positions(tmp_path):
    t = np.arange(N) * 0.1
    out = read_one(tmp_path, pair_table(ego_v=10 + 0.5 * t, lead_v=12 - 1.0 * t))
    np.testing.assert_allclose(out["ego_a"], 0.5, atol=1e-9)
    np.testing.assert_allclose(out["lead_a"], -1.0, atol=1e-9)
    # ego_x integrates speed (trapezoid): x(t) = 10 t + 0.25 t^2, exact for a linear speed.
    np.testing.assert_allclose(out["ego_x"], 10 * t + 0.25 * t**2, atol=1e-9)
    np.testing.assert_allclose(out["lead_x"] - out["ego_x"], out["gap"] + 4.5)


def test_given_positions_and_lengths_kept(tmp_path):
    frame = pair_table(
        lead_x=np.arange(N) + 100.0, ego_length=np.full(N, 5.0), lead_length=np.full(N, 3.0)
    )
    out = read_one(tmp_path, frame)
    np.testing.assert_allclose(out["lead_x"], np.arange(N) + 100.0)
    np.testing.assert_allclose(out["ego_x"], np.arange(N) + 100.0 - 20.0 - 4.0)


def test_folder_of_one_file_per_pair(tmp_path):
    write(pair_table(), tmp_path / "alpha.csv")
    write(pair_table(n=30, gap=np.full(30, 8.0)), tmp_path / "beta.parquet")
    data = pairs.read(tmp_path)
    out = data.pairs.collect()
    assert data.hz == 10.0 and data.source == "pairs" and len(data.inputs) == 2
    counts = dict(out.group_by("pair_id").len().iter_rows())
    assert counts == {"alpha": N, "beta": 30}
    assert out.filter(pl.col("pair_id") == "beta")["gap"].unique().to_list() == [8.0]


def test_long_table_with_pair_id(tmp_path):
    long = pl.concat(
        [
            pair_table().with_columns(run=pl.lit("b")),
            pair_table(gap=np.full(N, 9.0)).with_columns(run=pl.lit("a")),
        ]
    )
    out = read_one(tmp_path, long, columns=("pair_id=run",))
    assert out.height == 2 * N
    by_pair = out.group_by("pair_id").agg(pl.col("follower_id").first(), pl.col("gap").first())
    assert sorted(by_pair.iter_rows()) == [("a", 1, 9.0), ("b", 2, 20.0)]
    assert (out["frame"].min(), out["frame"].max()) == (0, N - 1)


def test_missing_rows_split_or_bridge(tmp_path):
    t = np.arange(N) * 0.1
    frame = pair_table(ego_v=10 + 0.5 * t).filter(~pl.col("time").is_between(1.55, 1.75))
    out = read_one(tmp_path, frame)  # 2 rows missing: bridged
    assert out["frame"].to_list() == list(range(N))
    frame = pair_table(ego_v=10 + 0.5 * t).filter(~pl.col("time").is_between(1.55, 2.05))
    out = read_one(tmp_path, frame)  # 5 rows missing: split, nothing interpolated
    assert 17 not in out["frame"].to_list() and out.height == N - 5
    np.testing.assert_allclose(out["ego_a"], 0.5, atol=1e-9)


def test_cli_options_build_the_spec():
    parser = argparse.ArgumentParser()
    add_config_options(parser, PairsSpec, prefix="pairs")
    args = parser.parse_args(
        ["--pairs-columns", "time=Time,ego_v=v_f,lead_v=v_l,gap=s", "--pairs-speed-unit", "km/h"]
    )
    spec = config_from_args(PairsSpec, args, prefix="pairs")
    assert spec.columns == ("time=Time", "ego_v=v_f", "lead_v=v_l", "gap=s")
    assert pairs.column_map(spec) == {"time": "Time", "ego_v": "v_f", "lead_v": "v_l", "gap": "s"}
    assert spec.speed_unit == "km/h"


@pytest.mark.parametrize("entry", ["speed=v", "time", "=Time", "gap=s"])
def test_bad_column_map_entries(tmp_path, entry):
    with pytest.raises(OptionError, match="--pairs-columns"):
        pairs.read(write(pair_table(), tmp_path / "p.csv"), PairsSpec(columns=("gap=x", entry)))


def test_unknown_unit_is_an_option_error(tmp_path):
    with pytest.raises(OptionError, match="speed-unit"):
        pairs.read(write(pair_table(), tmp_path / "p.csv"), PairsSpec(speed_unit="knots"))


def test_missing_and_misspelt_columns(tmp_path):
    with pytest.raises(MissingColumnError, match="'gap'"):
        read_one(tmp_path, pair_table().drop("gap"))
    with pytest.raises(MissingColumnError, match="'v_f'"):
        read_one(tmp_path, pair_table(), columns=("ego_v=v_f",))


def _csv(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "error", "where"),
    [
        ("time,ego_v,lead_v,gap\n0,1,1,5\n0.1,fast,1,5\n", DtypeError, "line 3"),
        ("time,ego_v,lead_v,gap\n0,1,1,5\n0.1,1,inf,5\n", InvalidValueError, "'lead_v'"),
        ("time,ego_v,lead_v,gap\n0,1,1,5\n0.1,1,1,NaN\n", InvalidValueError, "line 3"),
        ("time,ego_v,lead_v,gap\n0.1,1,1,5\n0.0,1,1,5\n", TimeOrderError, "line 3"),
        ("time,ego_v,lead_v,gap\n0.1,1,1,5\n0.1,1,1,5\n", DuplicateKeyError, "line 3"),
        ("time,ego_v,lead_v,gap\n0,1,1,5\n0.1,1,1,5,7\n", DtypeError, "line 3"),
        ("time,ego_v,lead_v,gap\n", EmptySelectionError, "bad.csv"),
        ("time,ego_v,lead_v,gap\n0,1,1,5\n", EmptySelectionError, "bad.csv"),
    ],
)
def test_bad_input_raises_typed_errors(tmp_path, text, error, where):
    with pytest.raises(error) as info:
        pairs.read(_csv(tmp_path, text)).pairs.collect()
    assert where in str(info.value)


def test_missing_paths(tmp_path):
    with pytest.raises(MissingFileError):
        pairs.read(tmp_path / "none.csv")
    with pytest.raises(MissingFileError):
        pairs.read(tmp_path)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mangled_pairs_csv_raises_only_input_errors(tmp_path, data):
    text = write(pair_table(n=20), tmp_path / "good.csv").read_text()
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        j = data.draw(st.integers(i, min(len(text), i + 30)))
        junk = data.draw(st.text(alphabet=',.-e\n0123456789naifx "', max_size=6))
        text = text[:i] + junk + text[j:]
    bad = tmp_path / "mangled.csv"
    bad.write_text(text)
    try:
        pairs.read(bad).pairs.collect()
    except InputError:
        pass


def test_empty_pair_id_is_named(tmp_path):
    text = "run,time,ego_v,lead_v,gap\na,0,1,1,5\n,0.1,1,1,5\n"
    with pytest.raises(InvalidValueError, match="line 3"):
        pairs.read(_csv(tmp_path, text), PairsSpec(columns=("pair_id=run",)))
