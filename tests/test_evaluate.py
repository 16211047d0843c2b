"""Evaluation: metrics against hand-computed cases, the whole fit -> train -> evaluate pipeline on a
tiny synthetic run through the CLI, and one-line errors for runs that lack inputs."""

from __future__ import annotations

import polars as pl
import pytest

from aa_viz.cli import main
from aa_viz.config import STYLES, EnvConfig
from aa_viz.predictors.evaluation import open_loop_metrics, summarize, trace_metrics
from aa_viz.predictors.synthetic_traces import idm_tags
from aa_viz.runs import Run

TINY_FIT = ["--fit-population", "8", "--fit-generations", "3", "--fit-polish-iterations", "10"]
TINY_DNN = ["--dnn-hidden", "16,16,8", "--dnn-max-epochs", "2", "--dnn-lr", "0.003"]


def test_open_loop_metrics_hand_computed():
    frame = pl.DataFrame(
        {"style": "normal", "model": "dnn", "ego_a": [0.0] * 4, "pred": [0.1, -0.2, 0.3, -0.5]}
    )
    row = open_loop_metrics(frame).row(0, named=True)
    # |err| = 0.1, 0.2, 0.3, 0.5: mean 0.275; two of four under 0.21;
    # linear 80th percentile 0.3 + 0.4 * 0.2
    assert row["mae"] == pytest.approx(0.275) and row["share_under_0_21"] == 0.5
    assert (
        row["p80_error"] == pytest.approx(0.38)
        and row["paper_mae"] == 0.1413
        and row["n_rows"] == 4
    )


def test_trace_metrics_hand_computed():
    base = {"trace_id": "a", "style": "normal", "step": [0, 1], "jerk": [0.0, 2.0]}
    rollouts = pl.concat(
        [
            pl.DataFrame(
                {
                    **base,
                    "controller": "human",
                    "gap": [10.0, 10.0],
                    "ego_v": [20.0, 20.0],
                    "headway": [0.5, 0.5],
                }
            ),
            pl.DataFrame(
                {
                    **base,
                    "controller": "idm",
                    "gap": [11.0, -1.0],
                    "ego_v": [21.0, 19.0],
                    "headway": [0.55, -0.05],
                }
            ),
        ]
    )
    m = trace_metrics(rollouts).filter(pl.col("controller") == "idm").row(0, named=True)
    assert m["spacing_rmse"] == pytest.approx(((1 + 121) / 2) ** 0.5) and m[
        "speed_rmse"
    ] == pytest.approx(1.0)
    assert (
        m["collision_steps"] == 1
        and m["min_headway"] == -0.05
        and m["rms_jerk"] == pytest.approx(2**0.5)
    )
    assert m["headway_bias"] == pytest.approx((0.05 - 0.55) / 2)
    s = summarize(trace_metrics(rollouts)).filter(pl.col("controller") == "idm").row(0, named=True)
    assert s["traces_collided"] == 1 and s["n_traces"] == 1


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run = Run.create(tmp_path_factory.mktemp("eval") / "run")
    tags, trace_styles = idm_tags(n_traces=60, steps=50, noise=0.05, seed=3)
    run.write_table("following", tags)
    run.write_table("tags", tags)
    run.write_table("trace_styles", trace_styles)
    return run


def test_evaluate_without_models_is_one_line_exit_2(run, capsys):
    assert main(["evaluate", str(run.path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "train-regressors" in err


def test_fit_on_run_without_tags_is_one_line_exit_2(tmp_path, capsys):
    Run.create(tmp_path / "empty")
    assert main(["fit", str(tmp_path / "empty"), "--quiet"]) == 2
    assert "aa-viz classify" in capsys.readouterr().err


def test_fit_train_evaluate_pipeline(run, capsys):
    assert main(["fit", str(run.path), "--quiet", *TINY_FIT]) == 0
    assert (
        main(["train-regressors", str(run.path), "--quiet", "--profile", "quick", *TINY_DNN]) == 0
    )
    assert main(["evaluate", str(run.path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "Open loop" in out and "Cross-style" in out
    models = {p.name for p in (run.path / "models").iterdir()}
    for style in STYLES:
        assert {
            f"dnn_{style}.safetensors",
            f"dnn_{style}.json",
            f"idm_mae_{style}.json",
            f"gipps_{style}.json",
        } <= models

    splits = run.read("splits")
    assert set(splits["split"]) == {"train", "val", "test"} and splits["trace_id"].is_unique().all()
    open_loop = run.read("eval_open_loop")
    assert open_loop.select("style", "model").sort("style", "model").rows() == sorted(
        (s, m) for s in STYLES for m in ("dnn", "idm", "idm_mae", "gipps")
    )
    assert (
        open_loop["mae"].is_finite().all()
        and ((open_loop["share_under_0_21"] >= 0) & (open_loop["share_under_0_21"] <= 1)).all()
    )
    # the data are IDM-driven with the presets' parameters, so the preset IDM is as good as the
    # noise allows
    idm = open_loop.filter(pl.col("model") == "idm")
    assert idm["mae"].max() < 0.06

    rollouts = run.read("rollouts")
    test_ids = set(splits.filter(pl.col("split") == "test")["trace_id"])
    assert set(rollouts["trace_id"]) == test_ids
    assert set(rollouts["controller"]) == {
        "human",
        "idm",
        "idm_mae",
        "gipps",
        "dnn",
        "shielded_dnn",
    }
    assert (
        rollouts.group_by("controller").len()["len"].n_unique() == 1
    )  # every controller drives every step
    closed = run.read("eval_closed_loop")
    assert closed.height == len(test_ids) * 6
    assert (
        closed.filter(pl.col("controller") == "idm")["spacing_rmse"].max() < 1e-9
    )  # the generating model
    cross = run.read("eval_cross_style")
    assert cross.select("regressor_style", "trace_style").n_unique() == 9
    manifest = run.manifest()
    assert [s["command"] for s in manifest["steps"]] == ["fit", "train-regressors", "evaluate"]


@pytest.fixture(scope="module")
def evaluated(run) -> Run:
    """The run with its predictors fitted and evaluated (as the pipeline test leaves it)."""
    if not run.has("eval_controllers"):
        assert main(["fit", str(run.path), "--quiet", *TINY_FIT]) == 0
        train = ["train-regressors", str(run.path), "--quiet", "--profile", "quick", *TINY_DNN]
        assert main(train) == 0
        assert main(["evaluate", str(run.path), "--quiet"]) == 0
    return run


def test_the_regressor_and_its_shield_within_the_agents_action_limit(evaluated):
    from aa_viz.control.seed_summary import PER_SEED, per_seed
    from aa_viz.studies.ablation import limited_reference

    limited = limited_reference(evaluated)["rows"]
    assert {(r["controller"], r["style"]) for r in limited} == {
        (c, s) for c in ("dnn", "shielded_dnn", "layered_shielded_dnn") for s in STYLES
    }
    # a change of 0.24 m/s^2 per 0.08 s step at most: |jerk| <= 3 m/s^3 at every step
    assert max(r["rms_jerk"] for r in limited) <= 3.0 + 1e-9
    # a limit wider than the acceleration range never binds: evaluate's own figures for the DNN
    free = limited_reference(evaluated, env=EnvConfig(max_delta_a=8.0))["rows"]
    free = [r for r in free if r["controller"] == "dnn"]
    table = evaluated.read("eval_controllers").filter(pl.col("controller") == "dnn")
    expected = per_seed(table, (), PER_SEED).drop("seed", "lagrange").to_dicts()
    assert len(free) == len(expected)
    for got, want in zip(free, expected, strict=True):
        assert got.keys() == want.keys()
        for key, value in want.items():
            assert got[key] == (
                pytest.approx(value, abs=1e-9) if isinstance(value, float) else value
            )
