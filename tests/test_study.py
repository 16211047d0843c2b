"""`aa-viz study` on Ray started in this process: the grid's options and cell keys, a tiny study's
tables against `train-agents` + `evaluate` of the same agents, resume (finished cells kept,
unfinished ones continued from their checkpoint to the uninterrupted result), a cell's own
failure naming it, the summary's interval against a hand-computed one, one-line errors of the
command, and the report's study section and the explorer's Study page."""

from __future__ import annotations

import dataclasses
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from explorer_run import write_tiny_run
from streamlit.testing.v1 import AppTest
from study_data import BASE, STYLES, ray_environment, study_run, write_study_summary

from aa_viz.config import AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.control.agent_evaluation import EVAL_COLUMNS, evaluate_controllers
from aa_viz.control.pool import train_agents
from aa_viz.control.safety_layer import RULE as LAYER_RULE
from aa_viz.errors import OptionError
from aa_viz.runs import Run
from aa_viz.sinks.studies import study_figure
from aa_viz.studies.cells import CellJob, run_segment, style_inputs
from aa_viz.studies.grid import Cell, cell_key, cells, parse_grid, setting_fields
from aa_viz.studies.runner import (
    CLUSTER_SWITCH,
    CellError,
    StudyOptions,
    cell_state,
    is_loopback,
    ray_session,
    read_state,
    run_study,
    state_layer_rule,
    write_cell_files,
    write_json,
)
from aa_viz.studies.tables import RESULT, RUN_COLUMNS, study_summary
from gallery import study_table

ROOT = Path(__file__).resolve().parents[1]
EXPLORER = ROOT / "apps" / "explorer.py"


# --- the grid ------------------------------------------------------------------------------------
def test_grid_values_take_their_fields_types():
    grid = parse_grid(
        [
            "cost_margin=0,0.05",
            "lambda_measure=episode,step",
            "episodes=100,3000",
            "actor-hidden=64x64x64",
        ]
    )
    assert grid == {
        "cost_margin": (0.0, 0.05),
        "violation_measure": ("episode", "step"),
        "episodes": (100, 3000),
        "actor_hidden": ((64, 64, 64),),
    }
    assert all(type(v) is float for v in grid["cost_margin"])


@pytest.mark.parametrize(
    ("item", "named"),
    [
        ("foo=1", "cost_margin"),  # an unknown name lists the valid ones
        ("episodes=1.5", "a whole number"),
        ("violation_measure=sometimes", "episode, step"),
        ("cost_margin", "NAME=V1,V2"),
        ("cost_margin=0,0", "twice"),
    ],
)
def test_a_bad_grid_option_is_an_option_error_naming_it(item, named):
    with pytest.raises(OptionError) as err:
        parse_grid([item])
    assert f"--grid {item}" in str(err.value) and named in str(err.value)


def test_unknown_grid_name_lists_every_setting_and_not_the_cell_axes():
    with pytest.raises(OptionError) as err:
        parse_grid(["foo=1"])
    valid = err.value.fix
    assert "omega" in valid and "cost_threshold" in valid and "lambda_measure" in valid
    assert "seeds" not in valid.split(": ")[1].split(", ")


def test_no_setting_name_is_shared_by_two_configs():
    names = [
        name
        for cls in (SACConfig, EnvConfig, AgentTrainingConfig)
        for name in cls.__dataclass_fields__
        if name in setting_fields()
    ]
    assert len(names) == len(set(names)) == len(setting_fields())


def test_cell_keys_are_readable_sorted_and_safe():
    settings = (("violation_measure", "step"), ("cost_margin", 0.05))
    key = cell_key("aggressive", "cdrl", 3, settings)
    assert key == "aggressive-cdrl-seed3__cost_margin=0.05__violation_measure=step"
    assert cell_key("aggressive", "cdrl", 3, settings[::-1]) == key
    assert cell_key("normal", "ego_drl", 0, ()) == "normal-ego_drl-seed0"
    assert cell_key("normal", "cdrl", 0, (("actor_hidden", (64, 128)),)).endswith("=64x128")
    long = cell_key("normal", "cdrl", 0, tuple((f"x{i}", float(i)) for i in range(40)))
    assert len(long) == 200 and long != cell_key("normal", "cdrl", 1, (("x0", 0.0),) * 40)


def test_cells_span_agents_seeds_and_every_combination():
    grid = parse_grid(["cost_margin=0,0.05", "omega=1,1.2"])
    found = cells(["aggressive", "normal"], ("aggressive",), [0, 1], grid)
    assert len(found) == 3 * 2 * 4  # (2 C-DRL + 1 Ego_DRL) x 2 seeds x 4 settings
    assert len({c.key for c in found}) == len(found)
    assert found[0].settings == (("cost_margin", 0.0), ("omega", 1.0))
    assert {c.controller for c in found if c.style == "normal"} == {"cdrl"}


def test_a_cells_configs_carry_its_settings_and_seed():
    cell = Cell("normal", "cdrl", 4, (("cost_margin", 0.05), ("lr", 1e-3), ("episodes", 24)))
    sac, env, train = cell.configs(BASE)
    assert (sac.lr, env.cost_margin, train.episodes, train.seed) == (1e-3, 0.05, 24, 4)
    assert sac.actor_hidden == BASE[0].actor_hidden and env.omega == BASE[1].omega
    with pytest.raises(OptionError) as err:
        Cell("normal", "cdrl", 0, (("cost_margin", -1.0),)).configs(BASE)
    assert "normal-cdrl-seed0__cost_margin=-1.0" in str(err.value)
    assert "--cost-margin" in str(err.value)


def test_a_cell_trains_with_its_styles_residual_bound():
    per_style = (
        BASE[0],
        dataclasses.replace(BASE[1], style_residual_bounds=(0.5, 2.0, 4.0)),
        BASE[2],
    )
    styles = ("aggressive", "normal", "conservative")
    bounds = {s: Cell(s, "cdrl", 0).configs(per_style)[1].residual_bound for s in styles}
    assert bounds == {"aggressive": 0.5, "normal": 2.0, "conservative": 4.0}
    one = Cell("conservative", "cdrl", 0, (("residual_bound", 1.0),)).configs(per_style)[1]
    assert (one.residual_bound, one.style_residual_bounds) == (1.0, ())
    grid = parse_grid(["style_residual_bounds=0.5x0.5x4"])
    assert grid == {"style_residual_bounds": ((0.5, 0.5, 4.0),)}
    (cell,) = cells(["conservative"], (), [0], grid)
    assert cell.configs(BASE)[1].residual_bound == 4.0
    assert cell.key.endswith("__style_residual_bounds=0.5x0.5x4.0")


def test_loopback_addresses():
    assert is_loopback(None) and is_loopback("127.0.0.1:6379") and is_loopback("localhost:1")
    assert not is_loopback("10.0.0.5:6379")


# --- studies on Ray in this process -------------------------------------------------------------
@pytest.fixture(scope="module")
def ray_here():
    """Ray on this machine for the module's studies (started once; run_study uses it)."""
    temp = Path(tempfile.mkdtemp(prefix="rs", dir="/tmp"))
    with pytest.MonkeyPatch.context() as patch:
        for name, value in {**ray_environment(temp), CLUSTER_SWITCH: "0"}.items():
            patch.setenv(name, value)
        with ray_session(None) as session:
            yield session
    shutil.rmtree(temp, ignore_errors=True)


def study(run, found, name, **options):
    return run_study(run, found, BASE, StudyOptions(name=name, progress=False, **options))


def test_a_study_equals_train_agents_and_evaluate(ray_here, tmp_path):
    run = study_run(tmp_path / "study")
    found = cells(list(STYLES), (), [0, 1], {})
    result = study(run, found, "seeds")
    assert result.trained == 4
    table = result.table
    assert table.height == 4  # one test trace per style
    # the same agents, trained by the process pool and scored by `evaluate`
    plain = study_run(tmp_path / "plain")
    train = dataclasses.replace(BASE[2], seeds=2, workers=1)
    train_agents(plain, list(STYLES), BASE[0], BASE[1], train, progress=False)
    expected = evaluate_controllers(plain, STYLES)
    columns = list(EVAL_COLUMNS)
    got = table.select(columns).sort("style", "seed", "trace_id")
    assert got.equals(expected.select(columns).sort("style", "seed", "trace_id"))
    assert set(table["settings"]) == {"base"} and table["node_id"].n_unique() == 1
    assert result.summary["seeds"].to_list() == [2, 2]
    for cell in found:
        folder = result.folder / cell.key
        assert {p.name for p in folder.iterdir()} >= {
            "best.json",
            "checkpoint.json",
            "training_metrics.parquet",
            "result.parquet",
        }


def test_tables_have_one_row_per_cell_and_test_trace(ray_here, tmp_path):
    run = study_run(tmp_path / "grid")
    grid = parse_grid(["cost_margin=0,0.05"])
    found = cells(["normal"], (), [0, 1], grid)
    result = study(run, found, "margins")
    test_traces = 1  # the normal style's test trace
    assert result.table.height == len(found) * test_traces
    assert result.table["cell"].to_list() == [c.key for c in found]
    assert result.table.columns[:3] == ["cell", "settings", "cost_margin"]
    assert result.table.columns[-len(RUN_COLUMNS) :] == list(RUN_COLUMNS)
    assert result.table["cost_margin"].to_list() == [0.0, 0.05, 0.0, 0.05]
    summary = result.summary
    assert summary.select("settings", "cost_margin", "seeds").rows() == [
        ("cost_margin=0.0", 0.0, 2),
        ("cost_margin=0.05", 0.05, 2),
    ]
    for name in ("rmse_to_regressor_after", "avoidable_violations", "final_lambda", "rms_jerk"):
        assert f"{name}_ci" in summary.columns
    written = pl.read_parquet(result.folder / "study_summary.parquet")
    assert written.equals(summary)


def test_finished_cells_are_never_trained_again(ray_here, tmp_path):
    run = study_run(tmp_path / "resume")
    first = cells(["normal"], (), [0], parse_grid(["omega=1"]))
    result = study(run, first, "omega")
    done = result.folder / first[0].key / RESULT
    stamp = done.stat().st_mtime_ns
    again = study(run, first, "omega")
    assert again.trained == 0 and done.stat().st_mtime_ns == stamp
    assert again.table.equals(result.table)
    wider = cells(["normal"], (), [0], parse_grid(["omega=1,1.1"]))
    grown = study(run, wider, "omega")
    assert grown.trained == 1 and done.stat().st_mtime_ns == stamp
    assert grown.table.height == 2


def test_an_interrupted_cell_resumes_to_the_uninterrupted_result(ray_here, tmp_path):
    whole_run, cut_run = study_run(tmp_path / "whole"), study_run(tmp_path / "cut")
    found = cells(["normal"], (), [0], {})
    whole = study(whole_run, found, "base")
    # an interrupted study: the cell's first segment written, then the driver stopped
    cell = found[0]
    job = CellJob(cell, *cell.configs(BASE))
    first = run_segment(job, style_inputs(cut_run, "normal"), {})
    folder = cut_run.path / "studies" / "base" / cell.key
    folder.mkdir(parents=True)
    state = cell_state(cell, job)
    state["segments"].append({"episodes": first.episodes, "seconds": 0.0, "node_id": "here"})
    write_json(folder / "cell.json", state)
    write_cell_files(folder, first.files)
    assert first.episodes == 8 and first.metrics is None
    resumed = study(cut_run, found, "base", resume=True)
    columns = list(EVAL_COLUMNS)
    assert resumed.table.select(columns).equals(whole.table.select(columns))
    assert resumed.table["nodes"][0].to_list() == sorted({"here", whole.table["node_id"][0]})


def test_a_cell_that_fails_names_itself_and_keeps_the_finished_ones(ray_here, tmp_path):
    run = study_run(tmp_path / "fail")
    good = cells(["normal"], (), [0], parse_grid(["a_min=-4"]))
    result = study(run, good, "range")
    done = result.folder / good[0].key / RESULT
    before = (done.read_bytes(), done.stat().st_mtime_ns)
    both = cells(["normal"], (), [0], parse_grid(["a_min=-4,-3"]))
    with pytest.raises(CellError) as err:
        study(run, both, "range")
    assert "study cell normal-cdrl-seed0__a_min=-3.0" in str(err.value)
    assert "symmetric" in str(err.value)
    assert (done.read_bytes(), done.stat().st_mtime_ns) == before
    assert pl.read_parquet(result.folder / "study.parquet").equals(result.table)


def test_the_same_name_with_other_options_is_refused(ray_here, tmp_path):
    run = study_run(tmp_path / "other")
    found = cells(["normal"], (), [0], {})
    study(run, found, "base")
    longer = (BASE[0], BASE[1], dataclasses.replace(BASE[2], episodes=24))
    with pytest.raises(OptionError) as err:
        run_study(run, found, longer, StudyOptions(name="base", progress=False))
    assert "episodes = 16" in str(err.value) and "--name" in err.value.fix


def test_a_cell_trained_under_an_earlier_safety_layer_rule_is_refused(tmp_path):
    layered = (BASE[0], dataclasses.replace(BASE[1], safety_layer=True), BASE[2])
    cell = cells(["normal"], (), [0], {})[0]
    job = CellJob(cell, *cell.configs(layered))
    state = cell_state(cell, job)
    assert state_layer_rule(state) == LAYER_RULE
    write_json(tmp_path / "cell.json", state)
    assert read_state(tmp_path, job) == state
    del state["safety_layer_rule"]  # a cell from before the rule was written: rule 1
    write_json(tmp_path / "cell.json", state)
    with pytest.raises(OptionError, match="safety layer's rule 1") as err:
        read_state(tmp_path, job)
    assert "--name" in err.value.fix
    plain = CellJob(cell, *cell.configs(BASE))
    assert state_layer_rule(cell_state(cell, plain)) is None  # no layer, no rule


# --- the summary ---------------------------------------------------------------------------------
def test_summary_interval_is_the_t_interval_over_seeds():
    # three seeds of one setting, two test traces each: the per-seed RMSE is the mean over the
    # traces, 1, 2 and 3 m/s^2; mean 2, sd 1, t(0.975, 2) = 4.302653, half width 4.302653 / 3^0.5
    rows = []
    for seed, (a, b) in enumerate([(0.5, 1.5), (2.0, 2.0), (2.5, 3.5)]):
        for trace, value in (("t1", a), ("t2", b)):
            rows.append(
                {
                    "controller": "cdrl",
                    "style": "normal",
                    "settings": "omega=1.0",
                    "omega": 1.0,
                    "seed": seed,
                    "trace_id": trace,
                    "rmse_to_regressor_after": value,
                    "avoidable_violations": seed,
                    "final_lambda": 0.1 * seed,
                    "seconds": 1.0,
                }
            )
    table = pl.DataFrame(rows).with_columns(
        *(
            pl.lit(None, dtype).alias(name)
            for name, dtype in EVAL_COLUMNS.items()
            if name not in rows[0]
        )
    )
    out = study_summary(table, ("omega",)).row(0, named=True)
    assert out["seeds"] == 3 and out["rmse_to_regressor_after"] == pytest.approx(2.0)
    assert out["rmse_to_regressor_after_ci"] == pytest.approx(4.302653 / np.sqrt(3), rel=1e-6)
    # avoidable violations: per-seed sums 0, 2, 4 -> mean 2, sd 2
    assert out["avoidable_violations"] == pytest.approx(2.0)
    assert out["avoidable_violations_ci"] == pytest.approx(2 * 4.302653 / np.sqrt(3), rel=1e-6)
    assert out["final_lambda_ci"] == pytest.approx(0.1 * 4.302653 / np.sqrt(3), rel=1e-6)


# --- the command line ----------------------------------------------------------------------------
def test_cli_bad_grid_name_is_a_one_line_error(tmp_path):
    run = study_run(tmp_path / "cli")
    done = subprocess.run(
        [sys.executable, "-m", "aa_viz.cli", "study", str(run.path), "--grid", "foo=1", "--quiet"],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "--grid foo=1" in done.stderr and "cost_margin" in done.stderr
    assert not (run.path / "studies").exists()


def test_nothing_imports_ray_before_a_study_runs():
    code = (
        "import sys; from aa_viz.cli import build_parser; build_parser(); "
        "import aa_viz.studies.runner, aa_viz.studies.cells, aa_viz.sinks.studies; "
        "print('ray' in sys.modules)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.stdout.strip() == "False", done.stderr


def test_a_missing_input_is_an_error_before_anything_is_written(tmp_path):
    run = study_run(tmp_path / "cli")  # no conservative regressor
    done = subprocess.run(
        [sys.executable, "-m", "aa_viz.cli", "study", str(run.path), "--styles", "all"],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "dnn_conservative" in done.stderr
    assert not (run.path / "studies").exists()


@pytest.mark.parametrize("address", ["127.0.0.1:{port}", "nohost"])
def test_an_address_without_a_cluster_is_a_one_line_error(tmp_path, address):
    run = study_run(tmp_path / "cli")
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = address.format(port=port)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "aa_viz.cli",
            "study",
            str(run.path),
            "--styles",
            "normal",
            "--address",
            address,
        ],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"--address {address}: " in done.stderr


# --- the report and the explorer ---------------------------------------------------------------
def test_the_report_section_tables_and_plots_each_study(tmp_path):
    run = study_run(tmp_path / "report")
    summary = write_study_summary(run, "margins")
    paths = study_table.make(run)
    assert sorted(p.name for p in paths) == [
        "study_margins.csv",
        "study_margins.pdf",
        "study_margins.png",
    ]
    table = pl.read_csv(run.path / "figures" / "study_margins.csv")
    assert table.height == summary.height == 4
    assert table["rmse_to_regressor_after_ci"].to_list() == pytest.approx(
        summary["rmse_to_regressor_after_ci"].to_list()
    )
    figure = study_figure(summary)
    first = figure.axes[0]  # after-recovery RMSE against the setting
    normal = summary.filter(pl.col("style") == "normal")
    (bars,) = [c for c in first.containers if c.get_label() == "normal, C-DRL"]
    np.testing.assert_allclose(bars.lines[0].get_ydata(), normal["rmse_to_regressor_after"])
    assert [t.get_text() for t in first.get_xticklabels()] == [
        "cost_margin=0.0",
        "cost_margin=0.05",
    ]


def test_the_explorer_shows_a_studys_summary(tmp_path):
    path = write_tiny_run(tmp_path / "tiny")
    at = AppTest.from_file(EXPLORER, default_timeout=60)
    at.session_state["run_path"] = str(path)
    at.run()
    at.switch_page("app_pages/study.py").run()
    assert not at.exception and "holds no study" in at.info[0].value
    summary = write_study_summary(Run(path), "margins")
    at.run()
    assert not at.exception, at.exception
    assert at.selectbox(key="study_name").value == "margins"
    shown = at.dataframe[0].value
    assert len(shown) == summary.height
    first = summary.row(0, named=True)
    cell = shown.iloc[0]["After-recovery RMSE (m/s²)"]
    assert (
        cell
        == f"{first['rmse_to_regressor_after']:.3f} ± {first['rmse_to_regressor_after_ci']:.3f}"
    )
