"""Scenes from tracks + tags and from rollouts (hand-checked boxes, groups, lanes), their save/load
round trip, and the dataset scene recording read back with RrdReader."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import recording_tables as tables
from hypothesis import given, settings
from hypothesis import strategies as st
from recording_tables import verify
from rerun.chunk import RrdReader

from aa_viz.commands import record
from aa_viz.errors import OptionError
from aa_viz.runs import Run
from aa_viz.sinks.palette import STYLE_COLORS, UNLABELLED_COLOR, hex_to_rgb
from aa_viz.sinks.rerun_streams import recording_id
from aa_viz.sinks.scene import (
    LEAD,
    UNTAGGED,
    Scene,
    lane_lines,
    scene_from_rollouts,
    scene_from_tracks,
)
from aa_viz.sinks.scene_recording import record_scene
from data_adapters.errors import EmptySelectionError, MissingColumnError


def dataset_scene(start: float = 0.0, duration: float = 1.0) -> Scene:
    return scene_from_tracks(tables.tracks().lazy(), tables.tags().lazy(), "01", start, duration)


def test_tracks_scene_groups_each_frame_by_the_nearest_tag():
    scene = dataset_scene()
    v1 = scene.boxes.filter(pl.col("vehicle") == "1").sort("frame")
    # samples at .02, .10, .18 s are aggressive, .26 and .34 s normal; frame k (t = k/25) takes the
    # nearest: frames 0-5 (0-0.20 s) an aggressive one, frames 6-9 (0.24-0.36 s) a normal one.
    assert v1["group"].to_list() == ["aggressive"] * 6 + ["normal"] * 4
    assert set(scene.boxes.filter(pl.col("vehicle") != "1")["group"]) == {UNTAGGED}
    truck = scene.boxes.filter(pl.col("vehicle") == "3")
    assert truck["frame"].to_list() == [5, 6, 7, 8, 9] and set(truck["height"]) == {3.5}
    assert scene.groups == ("aggressive", "normal", "conservative", UNTAGGED)


def test_tracks_scene_window_and_named_errors():
    assert dataset_scene(0.1, 0.1).boxes["frame"].unique().sort().to_list() == [3, 4, 5]
    with pytest.raises(EmptySelectionError, match=r"01: 0-0 s"):
        dataset_scene(100.0, 5.0)
    with pytest.raises(MissingColumnError, match="lane_id"):
        scene_from_tracks(tables.tracks().drop("lane_id").lazy(), None, "01", 0, 1)


def test_lane_lines_lie_between_lane_centres():
    lanes = lane_lines(tables.tracks())
    np.testing.assert_allclose(lanes["y"].to_numpy(), [0.0, 3.5, 7.0])  # centres 1.75 and 5.25
    assert set(lanes["x_min"]) == {0.0} and set(lanes["x_max"]) == {40.0 + 30 * 9 / 25}


def test_rollout_scene_is_in_the_leader_frame_with_a_row_per_controller():
    scene = scene_from_rollouts(tables.rollouts(), tables.lengths(), tables.TRACE_A)
    assert scene.groups == ("human", "dnn", "cdrl", LEAD)
    dnn = scene.boxes.filter(pl.col("vehicle") == "dnn/ego").sort("frame")
    # ego centre - lead centre = -(gap + (4 + 5) / 2)
    np.testing.assert_allclose(dnn["x"].to_numpy(), -(np.array(tables.GAPS_A["dnn"]) + 4.5))
    assert set(dnn["y"]) == {3.5} and set(dnn["length"]) == {4.0}
    lead = scene.boxes.filter(pl.col("vehicle") == "cdrl/lead")
    assert set(lead["x"]) == {0.0} and set(lead["y"]) == {7.0} and lead.height == 5
    np.testing.assert_allclose(scene.lanes["y"].to_numpy(), [-1.75, 1.75, 5.25, 8.75])
    with pytest.raises(EmptySelectionError, match="nope"):
        scene_from_rollouts(tables.rollouts(), tables.lengths(), "nope")


def test_positions_mark_absent_vehicles():
    xy, group, frames = dataset_scene().positions()
    assert xy.shape == (10, 3, 2) and frames.tolist() == list(range(10))
    assert np.isnan(xy[:5, 2]).all() and not np.isnan(xy[5:, 2]).any()
    assert (group[:5, 2] == -1).all() and (group[5:, 2] == 3).all()  # the truck is untagged
    np.testing.assert_allclose(xy[9, 0], [30 * 9 / 25, 1.75])


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 6), st.integers(0, 4), st.floats(-1e3, 1e3)),
        min_size=1,
        max_size=30,
        unique_by=lambda r: (r[0], r[1]),
    )
)
def test_positions_scatter_every_box_to_its_cell(rows):
    boxes = pl.DataFrame(
        [(f, f * 0.04, str(v), "normal", x, float(v), 4.0, 2.0, 1.5) for f, v, x in rows],
        orient="row",
        schema={
            "frame": pl.Int64,
            "t": pl.Float64,
            "vehicle": pl.String,
            "group": pl.String,
            "x": pl.Float64,
            "y": pl.Float64,
            "length": pl.Float64,
            "width": pl.Float64,
            "height": pl.Float64,
        },
    )
    scene = Scene(boxes=boxes, lanes=pl.DataFrame(), title="t", kind="dataset", groups=("normal",))
    xy, group, frames = scene.positions()
    vehicles = scene.vehicles()["vehicle"].to_list()
    assert int((~np.isnan(xy[..., 0])).sum()) == len(rows) == int((group == 0).sum())
    for f, v, x in rows:
        i, j = frames.tolist().index(f), vehicles.index(str(v))
        assert xy[i, j, 0] == x and xy[i, j, 1] == float(v)


def test_scene_save_load_round_trip(tmp_path):
    scene = dataset_scene()
    loaded = Scene.load(scene.save(tmp_path / "s"))
    assert loaded.boxes.equals(scene.boxes) and loaded.lanes.equals(scene.lanes)
    assert (loaded.title, loaded.kind, loaded.groups) == (scene.title, scene.kind, scene.groups)


def test_scene_recording_holds_every_vehicle_of_each_frame(tmp_path):
    scene = scene_from_tracks(
        tables.tracks().lazy(), tables.tags().lazy(), "01", 0, 1, attribution="highD, cite it"
    )
    path = record_scene(scene, tmp_path / "scene.rrd", key="runs/x")
    (store,) = RrdReader(path).recordings()
    assert store.recording_id == recording_id("runs/x", "scene", scene.title)
    assert len(RrdReader(path).blueprints()) == 1
    vehicles = tables.read_rrd(path)["/scene/vehicles"]
    assert vehicles["frame"] == list(range(10))
    assert [len(c) for c in vehicles["Boxes2D:centers"]] == [2] * 5 + [3] * 5
    expected = scene.boxes.sort("frame", "vehicle")
    assert [lab for frame in vehicles["Boxes2D:labels"] for lab in frame] == expected[
        "vehicle"
    ].to_list()
    np.testing.assert_allclose(
        [h for frame in vehicles["Boxes2D:half_sizes"] for h in frame],
        expected.select(pl.col("length") / 2, pl.col("width") / 2).to_numpy(),
    )
    colors = [c for frame in vehicles["Boxes2D:colors"] for c in frame]
    palette = {**STYLE_COLORS, UNTAGGED: UNLABELLED_COLOR}
    want = [int.from_bytes(bytes([*hex_to_rgb(palette[g]), 255]), "big") for g in expected["group"]]
    assert colors == want
    static = tables.read_static(path)
    assert "highD, cite it" in static["/info"]["TextDocument:text"][0][0]
    assert len(static["/scene/lanes"]["LineStrips2D:strips"][0]) == 3
    verify(path)


def test_record_scene_command_from_a_run(tmp_path):
    run = Run.create(tmp_path / "run")
    run.write_table("tracks", tables.tracks())
    run.write_table("tags", tables.tags())
    parser = argparse.ArgumentParser()
    record.register(parser.add_subparsers())
    args = parser.parse_args(
        ["record-scene", str(run.path), "--recording", "01", "--start", "0.2", "--duration", "0.2"]
    )
    assert args.func(args) == 0
    path = run.path / "recordings" / "scene-01-0.2s-0.2s.rrd"
    assert tables.read_rrd(path)["/scene/vehicles"]["frame"] == [5, 6, 7, 8, 9]
    assert run.last_step("record-scene")["config"]["recording"] == "01"


def test_record_scene_command_from_raw_highd(tmp_path):
    fixture = Path(__file__).parent / "fixtures" / "highd"
    parser = argparse.ArgumentParser()
    record.register(parser.add_subparsers())
    out = tmp_path / "s.rrd"
    args = parser.parse_args(
        [
            "record-scene",
            str(tmp_path / "run"),
            "--source",
            "highd",
            "--path",
            str(fixture),
            "--recording",
            "01",
            "--duration",
            "0.22",
            "--out",
            str(out),
        ]
    )
    assert args.func(args) == 0
    data = tables.read_rrd(out)["/scene/vehicles"]
    assert data["frame"] == list(range(1, 7))  # t = (frame - 1) / 25 in [0, 0.22] s
    assert "highD dataset" in tables.read_static(out)["/info"]["TextDocument:text"][0][0]
    with pytest.raises(OptionError, match="--path"):
        args = parser.parse_args(["record-scene", "--source", "highd", "--recording", "01"])
        args.func(args)
