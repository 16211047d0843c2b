"""`aa-viz ingest` and `aa-viz info` in-process: a highD run folder with its manifest, and every
kind of bad input giving exit code 2, one line naming the file/column, and no output at all."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import polars as pl
import pytest

from aa_viz.cli import main

FIXTURE = Path(__file__).parent / "fixtures" / "highd"
SHORT = ["--min-duration-s", "0.16", "--no-progress"]


@pytest.fixture
def data(tmp_path: Path) -> Path:
    """A writable copy of the highD fixture."""
    folder = tmp_path / "data"
    shutil.copytree(FIXTURE, folder)
    return folder


def ingest(data: Path, out: Path, *extra: str) -> int:
    return main(
        ["ingest", "--source", "highd", "--path", str(data), "--out", str(out), *SHORT, *extra]
    )


def edit_line(file: Path, line: int, column: str, value: str) -> None:
    """Set `column` on 1-based file `line` (line 1 is the header)."""
    lines = file.read_text().splitlines()
    index = lines[0].split(",").index(column)
    cells = lines[line - 1].split(",")
    cells[index] = value
    lines[line - 1] = ",".join(cells)
    file.write_text("\n".join(lines) + "\n")


def test_ingest_highd_writes_run_and_info_summarises(data, tmp_path, capsys):
    out = tmp_path / "runs" / "hd"
    assert ingest(data, out) == 0
    printed = capsys.readouterr().out
    assert "| lane_change" in printed and "4 traces of 3 followers" in printed
    following = pl.read_parquet(out / "following.parquet")
    assert following["trace_id"].n_unique() == 4 and following.height == 12
    assert pl.read_parquet(out / "tracks.parquet").height == 110
    step = json.loads((out / "manifest.json").read_text())["steps"][-1]
    assert step["command"] == "ingest" and step["source"] == "highd"
    assert step["config"]["following"]["min_duration_s"] == 0.16
    assert len(step["inputs"]) == 6 and all(len(h) == 64 for h in step["inputs"].values())
    assert [c["filter"] for c in step["counts"]][-1] == "min_duration"
    assert "highD" in step["attribution"]
    assert sorted(p.name for p in out.parent.iterdir()) == ["hd"]  # no staging folder left
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "| following | 12   | 4      |" in info and "| tracks    | 110  | null   |" in info


def test_recordings_option_selects(data, tmp_path):
    out = tmp_path / "r"
    assert ingest(data, out, "--recordings", "2") == 0
    assert pl.read_parquet(out / "following.parquet")["recording_id"].unique().to_list() == ["02"]


def _missing_meta(data: Path) -> None:
    (data / "01_tracksMeta.csv").unlink()


def _misspelt(data: Path) -> None:
    file = data / "01_tracks.csv"
    file.write_text(file.read_text().replace("xVelocity", "xVelocty", 1))


def _dropped_column(data: Path) -> None:
    file = data / "02_tracks.csv"
    pl.read_csv(file).drop("laneId").write_csv(file)


def _backwards(data: Path) -> None:
    file = data / "01_tracks.csv"
    lines = file.read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]  # id 1: frames 3 and 4 swapped
    file.write_text("\n".join(lines) + "\n")


def _duplicate(data: Path) -> None:
    file = data / "01_tracks.csv"
    lines = file.read_text().splitlines()
    file.write_text("\n".join([*lines[:5], lines[4], *lines[5:]]) + "\n")


BAD_INPUTS = {
    "missing folder": (lambda d: shutil.rmtree(d), ["does not exist"]),
    "tracks without meta": (_missing_meta, ["01_tracksMeta.csv", "missing"]),
    "misspelt column": (_misspelt, ["01_tracks.csv", "'xVelocity'", "xVelocty"]),
    "missing column": (_dropped_column, ["02_tracks.csv", "'laneId'"]),
    "wrong dtype": (
        lambda d: edit_line(d / "01_tracks.csv", 5, "x", "abc"),
        ["01_tracks.csv", "column 'x', line 5", "'abc'"],
    ),
    "wrong int": (
        lambda d: edit_line(d / "01_tracks.csv", 7, "precedingId", "1.5"),
        ["column 'precedingId', line 7"],
    ),
    "nan": (
        lambda d: edit_line(d / "01_tracks.csv", 9, "y", "NaN"),
        ["01_tracks.csv", "column 'y', line 9", "nan"],
    ),
    "inf": (
        lambda d: edit_line(d / "02_tracks.csv", 12, "xVelocity", "inf"),
        ["02_tracks.csv", "column 'xVelocity', line 12", "inf"],
    ),
    "empty value": (
        lambda d: edit_line(d / "01_tracks.csv", 4, "width", ""),
        ["column 'width', line 4", "empty"],
    ),
    "time backwards": (_backwards, ["01_tracks.csv", "line 5", "backwards"]),
    "duplicate id frame": (_duplicate, ["01_tracks.csv", "line 6", "(id 1, frame 4)", "repeats"]),
    "bad class meta": (
        lambda d: edit_line(d / "01_tracksMeta.csv", 2, "drivingDirection", "3"),
        ["01_tracksMeta.csv", "'drivingDirection', line 2"],
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_exit_2_one_line_no_output(case, data, tmp_path, capsys):
    mangle, words = BAD_INPUTS[case]
    mangle(data)
    out = tmp_path / "runs" / "bad"
    assert ingest(data, out) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("aa-viz ingest: error: ")
    for word in words:
        assert word in err
    assert "Fix:" in err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_empty_selection_names_the_filter(data, tmp_path, capsys):
    out = tmp_path / "runs" / "empty"
    assert ingest(data, out, "--vehicle-classes", "bus") == 2
    err = capsys.readouterr().err
    assert "filter 'vehicle_class'" in err and "--vehicle-classes" in err
    assert not any((tmp_path / "runs").iterdir())


def test_failed_reingest_keeps_the_previous_run(data, tmp_path, capsys):
    out = tmp_path / "run"
    assert ingest(data, out) == 0
    before = (out / "following.parquet").read_bytes()
    assert ingest(data, out, "--min-duration-s", "99") == 2
    assert (out / "following.parquet").read_bytes() == before
    assert len(json.loads((out / "manifest.json").read_text())["steps"]) == 1


def test_missing_path_and_unknown_run(tmp_path, capsys):
    assert main(["ingest", "--source", "highd", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "--path" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "nowhere")]) == 2
    assert "nowhere" in capsys.readouterr().err


def test_default_source_is_the_bundled_sample(tmp_path, capsys):
    out = tmp_path / "sample"
    assert main(["ingest", "--out", str(out), "--no-progress"]) == 0
    following = pl.read_parquet(out / "following.parquet")
    assert following["trace_id"].str.starts_with("sample:").all()
    steps = following.group_by("trace_id").agg(dt=pl.col("t").diff().drop_nulls())
    assert steps["dt"].explode().to_numpy() == pytest.approx(0.08)  # 10 Hz onto the 80 ms grid
    step = json.loads((out / "manifest.json").read_text())["steps"][-1]
    assert step["source"] == "sample" and step["attribution"]
    assert not (out / "tracks.parquet").exists()


def test_sample_is_cut_into_20_s_windows_unless_the_option_says_otherwise(tmp_path, capsys):
    def run(name: str, *extra: str) -> tuple[pl.DataFrame, dict]:
        assert main(["ingest", "--out", str(tmp_path / name), "--no-progress", *extra]) == 0
        step = json.loads((tmp_path / name / "manifest.json").read_text())["steps"][-1]
        return pl.read_parquet(tmp_path / name / "following.parquet"), step

    windows, step = run("default")
    assert step["config"]["following"]["max_duration_s"] == 20.0
    assert windows["step"].max() == 249  # 250 steps of 0.08 s per window
    assert "max_duration" in [c["filter"] for c in step["counts"]]
    longer, step = run("longer", "--max-duration-s", "40")
    assert step["config"]["following"]["max_duration_s"] == 40.0
    assert longer["step"].max() == 499
    whole, step = run("whole", "--max-duration-s", "inf")
    assert (
        whole["trace_id"].n_unique()
        < longer["trace_id"].n_unique()
        < windows["trace_id"].n_unique()
    )
    assert windows.height <= longer.height <= whole.height  # only the short tails are dropped


def test_highd_keeps_whole_traces_by_default(data, tmp_path):
    assert ingest(data, tmp_path / "run") == 0
    step = json.loads((tmp_path / "run" / "manifest.json").read_text())["steps"][-1]
    assert step["config"]["following"]["max_duration_s"] is None


def test_window_default_per_source_and_explicit_values_win():
    from aa_viz.config import FollowingConfig
    from aa_viz.data.ingest import source_following

    unset = FollowingConfig()
    assert source_following("openacc", unset).max_duration_s == 20.0
    assert source_following("sample", unset).max_duration_s == 20.0
    assert source_following("highd", unset).max_duration_s is None
    assert source_following("pairs", unset).max_duration_s is None
    assert source_following("openacc", FollowingConfig(max_duration_s=35.0)).max_duration_s == 35.0
