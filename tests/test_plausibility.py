"""Plausibility bounds (data_adapters.bounds) on every reader and every config: finite but absurd
values (issue 13, item 4) give the typed one-line error naming the file, column, line or option
and the fix, with a unit hint where the values look like another unit; real data pass."""

from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aa_viz.commands._options import add_config_options, config_from_args
from aa_viz.config import (
    AgentTrainingConfig,
    CalibrationConfig,
    EnvConfig,
    FollowingConfig,
    RegressorConfig,
    SACConfig,
    StylesConfig,
    TraceLabelConfig,
)
from aa_viz.errors import OptionError
from aa_viz.pipeline import PipelineConfig
from aa_viz.sinks.rollout_recording import RecordingConfig
from aa_viz.sinks.scene import SceneConfig
from data_adapters import bounds, highd, openacc, pairs, sample
from data_adapters.errors import InputError, InvalidValueError
from data_adapters.pairs import PairsSpec
from data_adapters.schema import STYLES

FIXTURES = Path(__file__).parent / "fixtures"
HIGHD = FIXTURES / "highd"
OPENACC = FIXTURES / "openacc" / "handling_part40_cut.csv"
N = 40


def edit_cell(file: Path, line: int, column: str, value: str) -> None:
    """Set `column` on 1-based file `line` of a CSV (line 1 is the header)."""
    lines = file.read_text().splitlines()
    index = lines[0].split(",").index(column)
    cells = lines[line - 1].split(",")
    cells[index] = value
    lines[line - 1] = ",".join(cells)
    file.write_text("\n".join(lines) + "\n")


@pytest.fixture
def highd_copy(tmp_path: Path) -> Path:
    for f in HIGHD.glob("01_*.csv"):
        shutil.copy(f, tmp_path)
    return tmp_path


def pair_csv(path: Path, **columns) -> Path:
    """A pair file at constant speeds (10 and 12, file units), gap 20, time step 0.1, plus
    `columns` (replacing those)."""
    base = {
        "time": np.arange(N) * 0.1,
        "ego_v": np.full(N, 10.0),
        "lead_v": np.full(N, 12.0),
        "gap": np.full(N, 20.0),
    }
    pl.DataFrame({**base, **columns}).write_csv(path)
    return path


# --- highD -------------------------------------------------------------------------------
def test_highd_position_of_1e300_is_named(highd_copy):
    edit_cell(highd_copy / "01_tracks.csv", 7, "x", "1e300")
    with pytest.raises(InvalidValueError) as info:
        highd.read_tracks(highd_copy)
    text = str(info.value)
    assert "01_tracks.csv: column 'x', line 7" in text and "position 1e+300 m" in text
    assert "Fix:" in text and "\n" not in text


@pytest.mark.parametrize(
    ("column", "value", "what"),
    [("height", "-1.80", "vehicle width -1.8 m"), ("width", "0", "vehicle length 0 m")],
)
def test_highd_negative_width_or_zero_length_is_named(highd_copy, column, value, what):
    edit_cell(highd_copy / "01_tracks.csv", 12, column, value)
    with pytest.raises(InvalidValueError) as info:
        highd.read_tracks(highd_copy)
    assert f"column {column!r}, line 12" in str(info.value) and what in str(info.value)


def test_highd_speeds_in_km_per_h_get_a_unit_hint(highd_copy):
    edit_cell(highd_copy / "01_tracks.csv", 3, "xVelocity", "120.00")
    with pytest.raises(InvalidValueError, match=r"line 3.*km/h"):
        highd.read_tracks(highd_copy)


def test_highd_absurd_frame_rate(highd_copy):
    edit_cell(highd_copy / "01_recordingMeta.csv", 2, "frameRate", "25000")
    with pytest.raises(InvalidValueError, match=r"frameRate.*25000 Hz"):
        highd.read_tracks(highd_copy)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    column=st.sampled_from(sorted(highd.BOUNDS)),
    line=st.integers(2, 51),
    data=st.data(),
)
def test_any_out_of_bound_highd_value_is_a_typed_error_naming_it(highd_copy, column, line, data):
    bound = highd.BOUNDS[column]
    value = data.draw(absurd(bound))
    file = highd_copy / "01_tracks.csv"
    original = file.read_text()
    edit_cell(file, line, column, repr(value))
    try:
        with pytest.raises(InvalidValueError) as info:
            highd.read_tracks(highd_copy)
        assert f"column {column!r}, line {line}" in str(info.value)
    finally:
        file.write_text(original)


def absurd(bound: bounds.Bound) -> st.SearchStrategy[float]:
    """Finite floats outside `bound` (above its high end, or below its low end)."""
    above = st.floats(bound.high * 1.01 + 1e-3, 1e300)
    below = st.floats(-1e300, min(bound.low * 1.01, bound.low) - 1e-3)
    return st.one_of(above, below)


# --- pairs -------------------------------------------------------------------------------
def test_pairs_negative_gap_is_named_with_the_sign_fix(tmp_path):
    gap = np.full(N, 20.0)
    gap[9:] = -15.0
    with pytest.raises(InvalidValueError) as info:
        pairs.read(pair_csv(tmp_path / "p.csv", gap=gap))
    text = str(info.value)
    assert "p.csv, line 11, column 'gap'" in text and "gap -15 m" in text and "sign" in text


def test_pairs_in_km_per_h_read_as_m_per_s_hint_the_speed_unit(tmp_path):
    path = pair_csv(tmp_path / "p.csv", ego_v=np.full(N, 100.0), lead_v=np.full(N, 101.0))
    with pytest.raises(InvalidValueError) as info:
        pairs.read(path)
    text = str(info.value)
    assert "column 'ego_v'" in text and "line 2" in text
    assert "speeds up to 100 m/s: is the file in km/h? pass --pairs-speed-unit km/h" in text
    out = pairs.read(path, PairsSpec(speed_unit="km/h")).pairs.collect()  # the hint works
    np.testing.assert_allclose(out["ego_v"], 100 / 3.6)


def test_pairs_in_ms_read_as_s_hint_the_time_unit(tmp_path):
    path = pair_csv(tmp_path / "p.csv", time=np.arange(N) * 100.0)  # 10 Hz in milliseconds
    with pytest.raises(InvalidValueError) as info:
        pairs.read(path)
    text = str(info.value)
    assert "column 'time'" in text and "100 s" in text and "min-duration" not in text
    assert "is the time column in ms? pass --pairs-time-unit ms" in text
    assert pairs.read(path, PairsSpec(time_unit="ms")).hz == 10.0


def test_pairs_in_s_read_as_ms_hint_the_time_unit(tmp_path):
    path = pair_csv(tmp_path / "p.csv")
    with pytest.raises(InvalidValueError, match="pass --pairs-time-unit s"):
        pairs.read(path, PairsSpec(time_unit="ms"))


@pytest.mark.parametrize("column", ["ego_x", "lead_x", "time"])
def test_pairs_position_or_time_of_1e300_is_named(tmp_path, column):
    values = np.arange(N) * 0.1 if column == "time" else np.arange(N) * 1.0
    values[5] = 1e300
    with pytest.raises(InvalidValueError, match=f"line 7, column '{column}'"):
        pairs.read(pair_csv(tmp_path / "p.csv", **{column: values}))


def test_pairs_lengths_must_be_positive(tmp_path):
    path = pair_csv(tmp_path / "p.csv", ego_length=np.full(N, -4.5))
    with pytest.raises(InvalidValueError, match=r"column .ego_length.*vehicle length -4\.5 m"):
        pairs.read(path)
    with pytest.raises(OptionError, match="--pairs-vehicle-length"):
        PairsSpec(vehicle_length=0.0)


@pytest.mark.parametrize("order", [0, 6, 50])
def test_pairs_accel_polyorder_out_of_range_is_an_option_error(tmp_path, order):
    parser = argparse.ArgumentParser()
    add_config_options(parser, PairsSpec, prefix="pairs")
    args = parser.parse_args(["--pairs-accel-polyorder", str(order)])
    with pytest.raises(OptionError, match="--pairs-accel-polyorder") as info:
        config_from_args(PairsSpec, args, prefix="pairs")
    assert "1e-61" in str(info.value)


def test_polyorder_within_range_gives_real_accelerations(tmp_path):
    t = np.arange(N) * 0.1
    path = pair_csv(tmp_path / "p.csv", ego_v=10 + 0.5 * t)
    out = pairs.read(path, PairsSpec(accel_polyorder=5)).pairs.collect()
    np.testing.assert_allclose(out["ego_a"], 0.5, atol=1e-6)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    column=st.sampled_from(["ego_v", "lead_v", "gap", "ego_a", "lead_a", "ego_x", "ego_length"]),
    row=st.integers(0, N - 1),
    data=st.data(),
)
def test_any_out_of_bound_pairs_value_is_a_typed_error_never_nan(tmp_path, column, row, data):
    bound = pairs.BOUNDS[column]
    values = {
        "ego_a": np.zeros(N),
        "lead_a": np.zeros(N),
        "ego_x": np.arange(N) * 1.0,
        "ego_length": np.full(N, 4.5),
    }
    values[column] = values.get(column, np.full(N, 15.0)).copy()
    values[column][row] = data.draw(absurd(bound))
    path = pair_csv(tmp_path / "p.csv", **values)
    with pytest.raises(InvalidValueError, match=f"line {row + 2}, column '{column}'"):
        pairs.read(path)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    column=st.sampled_from(["time", "ego_v", "lead_v", "gap", "ego_a"]),
    row=st.integers(0, N - 1),
    value=st.floats(-1e300, 1e300),
)
def test_any_finite_value_gives_a_typed_error_or_plausible_pairs(tmp_path, column, row, value):
    """A random finite value anywhere: either a typed error, or pairs whose every value is finite
    and within its bound (never NaN output, never a traceback)."""
    values = {"time": np.arange(N) * 0.1, "ego_a": np.zeros(N)}
    values[column] = values.get(column, np.full(N, 15.0)).copy()
    values[column][row] = value
    try:
        out = pairs.read(pair_csv(tmp_path / "p.csv", **values)).pairs.collect()
    except InputError:
        return
    for name, bound in bounds.PAIRS_BOUNDS.items():
        assert out[name].is_finite().all() and bound.holds(out[name].min()), name
        assert bound.holds(out[name].max()), name


# --- OpenACC and the bundled sample -----------------------------------------------------
@pytest.mark.parametrize(
    ("column", "value", "what"),
    [("Speed3", "1e300", "speed 1e+300 m/s"), ("IVS2", "-40.0", "gap -40 m"), ("E4", "1e9", "")],
)
def test_openacc_absurd_cells_are_named(tmp_path, column, value, what):
    path = tmp_path / OPENACC.name
    shutil.copy(OPENACC, path)
    edit_cell_after_header(path, 5, 12, column, value)
    with pytest.raises(InvalidValueError) as info:
        openacc.read(path)
    assert f"line 12, column {column!r}" in str(info.value) and what in str(info.value)


def edit_cell_after_header(file: Path, skip: int, line: int, column: str, value: str) -> None:
    """edit_cell for a CSV whose header is on line skip + 1 (OpenACC: 5 metadata rows)."""
    lines = file.read_text().splitlines()
    index = lines[skip].split(",").index(column)
    cells = lines[line - 1].split(",")
    cells[index] = value
    lines[line - 1] = ",".join(cells)
    file.write_text("\n".join(lines) + "\n")


def test_openacc_options_are_checked():
    with pytest.raises(OptionError, match="--openacc-accel-polyorder"):
        openacc.OpenACCConfig(accel_polyorder=50)
    with pytest.raises(OptionError, match="--openacc-vehicle-width"):
        openacc.OpenACCConfig(vehicle_width=-1.8)
    with pytest.raises(OptionError, match="--openacc-accel-window-s"):
        openacc.OpenACCConfig(accel_window_s=float("nan"))


def test_real_data_pass_every_bound(tmp_path):
    """The bundled OpenACC sample (negative GNSS gaps down to -2.5 m included), the fixtures, and
    the sample re-read as a generic pairs file all pass."""
    table = sample.read().pairs.collect()
    for name, bound in bounds.PAIRS_BOUNDS.items():
        assert bound.holds(table[name].min()) and bound.holds(table[name].max()), name
    assert table["gap"].min() < 0  # the bound tolerates real negative gaps
    highd.read_tracks(HIGHD).collect()
    openacc.read(FIXTURES / "openacc").pairs.collect()
    long = table.select(
        time="t",
        ego_v="ego_v",
        lead_v="lead_v",
        gap="gap",
        ego_a="ego_a",
        lead_a="lead_a",
        run=pl.format("{}-{}", "recording_id", "follower_id"),
    )
    long.write_csv(tmp_path / "sample_pairs.csv")
    read = pairs.read(tmp_path / "sample_pairs.csv", PairsSpec(columns=("pair_id=run",)))
    assert read.hz == 10.0 and read.pairs.collect().height == table.height


def test_units_hint_only_repairs_in_the_right_direction():
    speeds = bounds.Units({"m/s": 1.0, "km/h": 1 / 3.6}, "m/s", "--u")
    assert speeds.hint(bounds.SPEED, 0.0, 130.0) == "--u km/h"
    assert speeds.hint(bounds.SPEED, -200.0, 10.0) is None  # a sign error, not a unit
    lengths = bounds.Units({"m": 1.0, "ft": 0.3048}, "m", "--l")
    assert lengths.hint(bounds.GAP, -10.0, 20.0) is None  # -3 m in feet would "fit": no hint


# --- configs -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("cls", "change", "option"),
    [
        (EnvConfig, {"dt": -1.0}, "--dt"),
        (EnvConfig, {"a_min": 4.0, "a_max": -4.0}, "--a-min"),
        (EnvConfig, {"omega": float("nan")}, "--omega"),
        (EnvConfig, {"max_delta_a": 0.0}, "--max-delta-a"),
        (EnvConfig, {"style_residual_bounds": (0.5, 4.0)}, "--style-residual-bounds"),
        (EnvConfig, {"style_residual_bounds": (0.5, 0.0, 4.0)}, "--style-residual-bounds"),
        (SACConfig, {"gamma": 1.0}, "--gamma"),
        (SACConfig, {"initial_lambda": "0.5"}, "--initial-lambda"),
        (SACConfig, {"actor_hidden": (60000,) * 3}, "--actor-hidden"),
        (SACConfig, {"buffer_size": 10**12}, "--buffer-size"),
        (SACConfig, {"tau": -0.1}, "--tau"),
        (AgentTrainingConfig, {"episodes": 0}, "--episodes"),
        (AgentTrainingConfig, {"ego_drl_styles": ("reckless",)}, "--ego-drl-styles"),
        (RegressorConfig, {"hidden": (20000, 20000, 8)}, "--dnn-hidden"),
        (RegressorConfig, {"lr": float("nan")}, "--dnn-lr"),
        (RegressorConfig, {"dropout": (0.2,)}, "--dnn-dropout"),
        (RegressorConfig, {"split": (0.5, 0.5, 0.5)}, "--dnn-split"),
        (RegressorConfig, {"max_epochs": 0}, "--dnn-max-epochs"),
        (CalibrationConfig, {"population": 0}, "--fit-population"),
        (CalibrationConfig, {"generations": -1}, "--fit-generations"),
        (CalibrationConfig, {"seed": -3}, "--fit-seed"),
        (FollowingConfig, {"dt": float("nan")}, "--dt"),
        (FollowingConfig, {"min_speed": -1.0}, "--min-speed"),
        (FollowingConfig, {"max_duration_s": float("nan")}, "--max-duration-s"),
        (StylesConfig, {"horizon": float("inf")}, "--styles-horizon"),
        (TraceLabelConfig, {"min_share": float("nan")}, "min_share"),
        (PipelineConfig, {"seeds": 0}, "--seeds"),
        (PipelineConfig, {"max_traces": 3}, "max_traces"),
        (SceneConfig, {"vehicle_width": -1.8}, "--vehicle-width"),
        (SceneConfig, {"truck_height": float("inf")}, "--truck-height"),
        (SceneConfig, {"tag_tolerance": -0.08}, "--tag-tolerance"),
        (RecordingConfig, {"omega": 0.0}, "--omega"),
        (RecordingConfig, {"max_traces": 0}, "--max-traces"),
    ],
)
def test_absurd_config_values_raise_option_errors_naming_the_option(cls, change, option):
    with pytest.raises(OptionError) as info:
        cls(**change)
    text = str(info.value)
    assert option in text and "Fix:" in text and "\n" not in text


def test_option_errors_come_from_the_command_line_parser_too():
    parser = argparse.ArgumentParser()
    add_config_options(parser, EnvConfig)
    with pytest.raises(OptionError, match=r"option --dt \(EnvConfig\.dt\): is -1\.0"):
        config_from_args(EnvConfig, parser.parse_args(["--dt", "-1"]))
    with pytest.raises(OptionError, match="--a-min"):
        config_from_args(EnvConfig, parser.parse_args(["--a-min", "5", "--a-max", "4"]))


def test_one_residual_bound_on_the_command_line_holds_for_every_style():
    parser = argparse.ArgumentParser()
    add_config_options(parser, EnvConfig)
    profile = EnvConfig(residual_bound=0.5, style_residual_bounds=(0.5, 0.5, 4.0))
    given = config_from_args(EnvConfig, parser.parse_args(["--residual-bound", "1"]), base=profile)
    assert [given.for_style(s).residual_bound for s in STYLES] == [1.0, 1.0, 1.0]
    per_style = parser.parse_args(["--style-residual-bounds", "1,2,3", "--residual-bound", "1"])
    given = config_from_args(EnvConfig, per_style, base=profile)
    assert given.style_residual_bounds == (1.0, 2.0, 3.0)
    assert all(type(b) is float for b in given.style_residual_bounds)
    assert [given.for_style(s).residual_bound for s in STYLES] == [1.0, 2.0, 3.0]
    kept = config_from_args(EnvConfig, parser.parse_args(["--omega", "1.2"]), base=profile)
    assert kept.style_residual_bounds == (0.5, 0.5, 4.0)


def test_a_style_takes_its_own_residual_bound():
    cfg = EnvConfig(residual_bound=0.5, style_residual_bounds=(0.5, 2.0, 4.0))
    conservative = cfg.for_style("conservative")
    assert (conservative.residual_bound, conservative.style_residual_bounds) == (4.0, ())
    assert cfg.for_style("normal").residual_bound == 2.0
    # the others' agents train as under one bound: the same configs, so the same agents
    assert cfg.for_style("aggressive") == EnvConfig(residual_bound=0.5)
    assert EnvConfig(residual_bound=1.0).for_style("aggressive") == EnvConfig(residual_bound=1.0)


def test_an_agent_takes_no_config_with_a_bound_per_style():
    from aa_viz.control.env import action_bound

    cfg = EnvConfig(
        action_space="shielded_residual", residual_bound=0.5, style_residual_bounds=(0.5, 2.0, 4.0)
    )
    # the shared 0.5 would be a silently wrong bound for normal and conservative
    with pytest.raises(ValueError, match="for_style"):
        action_bound(cfg)
    assert [action_bound(cfg.for_style(s)) for s in STYLES] == [0.5, 2.0, 4.0]


def test_a_switch_takes_true_or_false_and_refuses_anything_else(capsys):
    parser = argparse.ArgumentParser()
    add_config_options(parser, EnvConfig)
    for text, value in (("true", True), ("On", True), ("0", False), ("false", False)):
        assert (
            config_from_args(EnvConfig, parser.parse_args(["--safety-layer", text])).safety_layer
            is value
        )
    with pytest.raises(SystemExit):
        parser.parse_args(["--safety-layer", "maybe"])
    err = capsys.readouterr().err
    assert "--safety-layer" in err and "'maybe': expected true or false" in err


def test_config_errors_pickle_with_their_field():
    import pickle

    with pytest.raises(OptionError) as info:
        EnvConfig(dt=-1.0)
    again = pickle.loads(pickle.dumps(info.value))
    assert str(again) == str(info.value) and again.field == "dt"


CONFIGS = (
    FollowingConfig,
    StylesConfig,
    RegressorConfig,
    CalibrationConfig,
    EnvConfig,
    SACConfig,
    AgentTrainingConfig,
    SceneConfig,
    RecordingConfig,
)
ABSURD = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, -1e300, 1e300, 1e9]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**12), 10**12),
)


@settings(max_examples=150, deadline=None)
@given(cls=st.sampled_from(CONFIGS), data=st.data())
def test_any_number_in_any_config_field_is_accepted_finite_or_an_option_error(cls, data):
    import dataclasses

    numeric = [
        f.name
        for f in dataclasses.fields(cls)
        if isinstance(f.default, int | float) and not isinstance(f.default, bool)
    ]
    name = data.draw(st.sampled_from(numeric))
    value = data.draw(ABSURD)
    if isinstance(getattr(cls(), name), int) and isinstance(value, float):
        value = data.draw(st.integers(-(10**12), 10**12))
    try:
        cfg = cls(**{name: value})
    except OptionError as err:
        assert name.replace("_", "-") in str(err) or name in str(err)
        return
    assert math.isfinite(getattr(cfg, name))
