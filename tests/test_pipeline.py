"""End to end: `aa-viz demo` on a tiny subset of the bundled sample leaves every artefact and each
opens (tables, models, agents, .rrd files, report, manifest); resume, refusal and option checks."""

from __future__ import annotations

import contextlib
import io
import json
import shutil

import polars as pl
import pytest
import torch
from rerun.chunk import RrdReader

from aa_viz.cli import main
from aa_viz.config import STYLES
from aa_viz.control.agent_evaluation import load_agent
from aa_viz.control.env import OBS_NAMES
from aa_viz.errors import OptionError
from aa_viz.pipeline import STEPS, PipelineConfig, agent_configs, prepare, run_pipeline
from aa_viz.predictors.calibrate import load_calibration
from aa_viz.predictors.regressor import FEATURES, Regressor
from aa_viz.predictors.shield import load_shield
from aa_viz.runs import Run
from aa_viz.sinks.rerun_streams import APPLICATION_ID

TINY = [
    "--max-traces",
    "7",
    "--regressor-epochs",
    "2",
    "--agent-episodes",
    "16",
    "--calibration-generations",
    "2",
    "--record-traces",
    "2",
]
TABLES = (
    "following",
    "tags",
    "trace_styles",
    "style_summary",
    "splits",
    "eval_open_loop",
    "eval_closed_loop",
    "eval_closed_loop_summary",
    "eval_cross_style",
    "rollouts",
    "eval_controllers",
    "training_metrics",
    *(f"regressor_history_{s}" for s in STYLES),
)
TRAINING_RECORDINGS = (
    "training_aggressive",
    "training_normal",
    "training_conservative",
    "training_aggressive_ego_drl",
)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """(run, stdout) of one tiny `aa-viz demo`."""
    out = tmp_path_factory.mktemp("demo") / "run"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(["demo", "--out", str(out), "--quiet", *TINY]) == 0
    return Run.open(out), stdout.getvalue()


@pytest.mark.slow
def test_every_table_reads_back_with_rows(demo):
    run, _ = demo
    for name in TABLES:
        assert pl.read_parquet(run.table_path(name)).height > 0, name
    assert pl.read_parquet(run.table_path("following"))["trace_id"].n_unique() == 7
    controllers = pl.read_parquet(run.table_path("eval_controllers"))
    assert set(controllers["style"]) == set(STYLES)
    assert {"shielded_dnn", "cdrl", "ego_drl"} <= set(controllers["controller"])
    results = json.loads((run.path / "results.json").read_text())
    assert {r["controller"] for r in results["controllers"]} == set(controllers["controller"])


@pytest.mark.slow
def test_models_and_agents_load_and_predict(demo):
    run, _ = demo
    features = torch.ones(3, len(FEATURES), dtype=torch.float64)
    obs = torch.ones(3, len(OBS_NAMES), dtype=torch.float64)
    for style in STYLES:
        regressor = Regressor.load(run.path / "models" / f"dnn_{style}.json")
        assert torch.isfinite(regressor(features)).all() and regressor(features).shape == (3,)
        for stem in ("idm_mae", "gipps"):
            assert load_calibration(run.path / "models" / f"{stem}_{style}.json").loss >= 0.0
        assert load_shield(run.path / "models" / f"shield_{style}.json").omega >= 1.0
        agent, lam = load_agent(run, style, "cdrl")
        assert 0.0 < lam < 1.0
        assert agent.act(obs, deterministic=True).abs().max() <= agent.env_cfg.a_max
    assert load_agent(run, "aggressive", "ego_drl")[1] == 0.0
    assert (
        load_agent(run, "normal", "ego_drl") is None
    )  # the quick profile trains Ego_DRL for aggressive only


@pytest.mark.slow
def test_recordings_read_back(demo):
    run, _ = demo
    names = sorted(p.stem for p in (run.path / "recordings").glob("*.rrd"))
    assert names == sorted(["rollouts", *TRAINING_RECORDINGS])
    for name in names:
        reader = RrdReader(run.path / "recordings" / f"{name}.rrd")
        (store,) = reader.recordings()
        assert store.application_id == APPLICATION_ID
        assert len(list(reader.stream(store=store).to_chunks())) > 0, name


@pytest.mark.slow
def test_manifest_lists_every_step_and_the_report_every_section(demo):
    from gallery.build_report import SECTIONS

    run, _ = demo
    commands = [step["command"] for step in run.manifest()["steps"]]
    assert commands == [
        "demo",
        "ingest",
        "subset",
        "classify",
        "fit",
        "train-regressors",
        "train-agents",
        "evaluate",
        "evaluate-cut-ins",
        "record",
        "report",
        "demo",
    ]
    finished = run.manifest()["steps"][-1]
    assert finished["status"] == "finished"
    assert list(finished["steps"]) == [*(name for name, _ in STEPS), "report"]
    assert all(s["status"] == "done" for s in finished["steps"].values())
    html = (run.path / "report.html").read_text(encoding="utf-8")
    for section in ("data", *SECTIONS, "recordings", "manifest"):
        assert f'<section id="{section}">' in html, section


@pytest.mark.slow
def test_summary_says_how_to_open_each_artefact(demo):
    run, stdout = demo
    assert f"rerun {run.path}/recordings/rollouts.rrd" in stdout
    assert f"aa-viz app {run.path}" in stdout
    assert f"aa-viz replay {run.path}" in stdout
    assert f"{run.path}/report.html" in stdout
    assert "total wall time:" in stdout
    for name, _ in STEPS:
        assert f"  {name} " in stdout


@pytest.mark.slow
def test_resume_keeps_finished_steps(demo, tmp_path):
    run, _ = demo
    copy = tmp_path / "run"
    shutil.copytree(run.path, copy)
    before = pl.read_parquet(Run(copy).table_path("rollouts"))
    result = run_pipeline(
        copy, PipelineConfig(max_traces=7), report=None, resume=True, progress=False
    )
    assert [s.status for s in result.steps] == ["kept"] * len(STEPS) + [
        "skipped: no report builder"
    ]
    assert pl.read_parquet(result.run.table_path("rollouts")).equals(before)


def test_a_new_demo_replaces_an_earlier_one_but_no_other_folder(tmp_path):
    earlier = Run.create(tmp_path / "demo")
    earlier.record_step("demo")
    (earlier.path / "stale.parquet").write_text("x")
    assert not any(prepare(earlier.path, resume=False).path.iterdir())
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(OptionError, match="no demo wrote"):
        prepare(other, resume=False)
    assert (other / "notes.txt").read_text() == "keep me"


def test_a_new_demo_keeps_the_studies_run_on_an_earlier_one(tmp_path, capsys):
    earlier = Run.create(tmp_path / "demo")
    earlier.record_step("demo")
    cell = earlier.path / "studies" / "seeds" / "normal-cdrl-seed0"
    cell.mkdir(parents=True)
    (cell / "result.parquet").write_text("hours of training")
    with pytest.raises(OptionError, match="holds studies"):
        prepare(earlier.path, resume=False)
    assert (cell / "result.parquet").read_text() == "hours of training"
    assert main(["demo", "--out", str(earlier.path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0] and "studies" in err[0]
    assert prepare(earlier.path, resume=True).path == earlier.path
    assert (cell / "result.parquet").is_file()


def test_bad_options_exit_2_with_one_line(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "x"), "--source", "nope"]) == 2
    assert main(["demo", "--out", str(tmp_path / "x"), "--max-traces", "3"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2
    assert "nope" in lines[0] and "use one of sample" in lines[0]
    assert "at least 7" in lines[1]
    assert not (tmp_path / "x").exists()


def test_agent_episode_cap_scales_the_quick_profile():
    sac, env, train = agent_configs(PipelineConfig(agent_episodes=16, seed=3))
    assert (sac.random_episodes, env.limit_start_episode, env.limit_ramp_episodes) == (8, 8, 4)
    assert (train.episodes, train.n_envs, train.eval_every, train.checkpoint_every, train.seed) == (
        16,
        4,
        8,
        16,
        3,
    )
    sac, env, train = agent_configs(PipelineConfig())
    assert (sac.random_episodes, train.episodes, train.n_envs, train.eval_every) == (
        40,
        600,
        16,
        100,
    )
