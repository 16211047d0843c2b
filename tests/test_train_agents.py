"""Agent training end to end on hand-made traces: a seeded short training learns (violations to
zero, return up), resume is exact (in process and after killing the CLI), and inference writes its
tables."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest
import torch
from agent_data import HeadwaySeeker, following

from aa_viz.config import AgentTrainingConfig, EnvConfig, RegressorConfig, SACConfig
from aa_viz.control.agent_evaluation import evaluate_controllers, load_best
from aa_viz.control.checkpoint import load_state
from aa_viz.control.pool import train_agents
from aa_viz.control.safety_layer import RULE as LAYER_RULE
from aa_viz.control.seed_summary import summary
from aa_viz.control.style_data import load_style_shield, style_batches, style_trace_ids
from aa_viz.control.trainer import measured_violations, selection_score, train_agent
from aa_viz.data.batches import batch_traces
from aa_viz.errors import ModelFileError, OptionError
from aa_viz.predictors.regressor import FEATURES, Regressor
from aa_viz.predictors.shield import FORMAT as SHIELD_FORMAT
from aa_viz.predictors.shield import load_shield
from aa_viz.predictors.style_predictors import save_style_shield
from aa_viz.runs import Run

ROOT = Path(__file__).resolve().parents[1]
TINY_SAC = SACConfig(random_episodes=10, buffer_size=20_000, lambda_lr=0.2)
TINY_ENV = EnvConfig(limit_start_episode=10, limit_ramp_episodes=20)


def test_short_training_removes_violations_and_raises_the_return(tmp_path):
    # Humans start 1.15 s behind leaders slower than them: holding speed falls below omega = 1 s
    # (on the validation traces within the episode); the stand-in regressor asks for 1.5 s.
    train = batch_traces(following(n_traces=4, steps=40, headway0=1.15, lead_speed=19.0))
    val = batch_traces(following(n_traces=2, steps=40, headway0=1.15, lead_speed=18.5, seed=1))
    sac = SACConfig(
        actor_hidden=(32, 64, 32),
        critic_hidden=(32, 32),
        update_every=1,
        random_episodes=10,
        buffer_size=20_000,
        lambda_lr=0.2,
    )
    metrics = train_agent(
        train,
        val,
        HeadwaySeeker(),
        tmp_path,
        sac,
        TINY_ENV,
        AgentTrainingConfig(episodes=80, n_envs=8, eval_every=10, checkpoint_every=1000),
        progress=False,
    )
    evals = metrics.filter(pl.col("kind") == "eval")
    assert evals["violation_rate"][0] > 0.0
    assert evals["violation_rate"][-1] == 0.0
    assert evals["return"][-1] > evals["return"][0] + 10.0
    assert (tmp_path / "best.json").is_file() and (tmp_path / "training_metrics.parquet").is_file()


def test_measured_violation_per_episode_or_per_step():
    avoidable, steps = torch.tensor([0.0, 3.0, 1.0]), torch.tensor([100.0, 100.0, 50.0])
    assert measured_violations(avoidable, steps, "episode").tolist() == [0.0, 1.0, 1.0]
    assert measured_violations(avoidable, steps, "step").tolist() == pytest.approx(
        [0.0, 0.03, 0.02]
    )


def test_best_model_is_safe_first_then_highest_return():
    safe_low = {"return": 10.0, "avoidable_violations": 0}
    safe_high = {"return": 50.0, "avoidable_violations": 0}
    unsafe_high, unsafer = (
        {"return": 180.0, "avoidable_violations": 2},
        {"return": 190.0, "avoidable_violations": 9},
    )
    ranked = sorted([unsafer, safe_low, unsafe_high, safe_high], key=selection_score, reverse=True)
    assert ranked == [safe_high, safe_low, unsafe_high, unsafer]


def test_resume_in_process_is_exact(tmp_path):
    batch = batch_traces(following(n_traces=4, steps=25))
    cfg = AgentTrainingConfig(episodes=24, n_envs=4, eval_every=8, checkpoint_every=8)
    sac = SACConfig(
        actor_hidden=(16, 32, 16), critic_hidden=(16, 16), random_episodes=4, batch_size=32
    )
    args = (batch.select([0, 1, 2]), batch.select([3]), HeadwaySeeker())
    whole = train_agent(*args, tmp_path / "whole", sac, TINY_ENV, cfg, progress=False)
    train_agent(
        *args,
        tmp_path / "split",
        sac,
        TINY_ENV,
        AgentTrainingConfig(**{**cfg.__dict__, "episodes": 12}),
        progress=False,
    )
    resumed = train_agent(
        *args, tmp_path / "split", sac, TINY_ENV, cfg, resume=True, progress=False
    )
    trained = pl.col("kind") == "train"
    assert resumed.filter(trained).equals(whole.filter(trained))
    assert_same_agent(tmp_path / "whole" / "checkpoint", tmp_path / "split" / "checkpoint")


@pytest.mark.parametrize(
    ("change", "option"),
    [
        ({"sac": {"actor_hidden": (8, 8)}}, "--actor-hidden"),
        ({"env": {"omega": 1.5}}, "--omega"),
        ({"n_envs": 2}, "--n-envs"),
    ],
)
def test_resume_with_other_settings_names_the_option(tmp_path, change, option):
    batch = batch_traces(following(n_traces=3, steps=20))
    cfg = AgentTrainingConfig(episodes=4, n_envs=4, eval_every=4, checkpoint_every=2)
    sac = SACConfig(actor_hidden=(16, 16), critic_hidden=(16,), random_episodes=2, batch_size=16)
    args = (batch.select([0, 1]), batch.select([2]), HeadwaySeeker(), tmp_path)
    train_agent(*args, sac, TINY_ENV, cfg, progress=False)
    sac2 = dataclasses.replace(sac, **change.get("sac", {}))
    env2 = dataclasses.replace(TINY_ENV, **change.get("env", {}))
    cfg2 = dataclasses.replace(cfg, episodes=8, n_envs=change.get("n_envs", cfg.n_envs))
    with pytest.raises(OptionError, match=option) as info:
        train_agent(*args, sac2, env2, cfg2, resume=True, progress=False)
    assert "checkpoint" in str(info.value) and "without --resume" in str(info.value)


@pytest.mark.parametrize("saved_rule", [1, "absent"])
def test_resume_refuses_a_checkpoint_of_an_earlier_safety_layer(tmp_path, saved_rule):
    batch = batch_traces(following(n_traces=3, steps=20))
    cfg = AgentTrainingConfig(episodes=4, n_envs=4, eval_every=4, checkpoint_every=2)
    sac = SACConfig(actor_hidden=(16, 16), critic_hidden=(16,), random_episodes=2, batch_size=16)
    env = dataclasses.replace(TINY_ENV, safety_layer=True)
    args = (batch.select([0, 1]), batch.select([2]), HeadwaySeeker(), tmp_path, sac, env)
    train_agent(*args, cfg, progress=False)
    path = tmp_path / "checkpoint.json"
    doc = json.loads(path.read_text())
    assert doc["state"]["settings"]["safety_layer_rule"] == LAYER_RULE
    if saved_rule == "absent":  # a checkpoint from before the rule was written: the first rule
        del doc["state"]["settings"]["safety_layer_rule"]
    else:
        doc["state"]["settings"]["safety_layer_rule"] = saved_rule
    path.write_text(json.dumps(doc))
    with pytest.raises(OptionError, match="safety layer's rule 1") as info:
        train_agent(*args, dataclasses.replace(cfg, episodes=8), resume=True, progress=False)
    assert str(path) in str(info.value) and "without --resume" in str(info.value)


def assert_same_agent(a: Path, b: Path) -> None:
    sa, sb = load_state(a), load_state(b)
    for part in ("actor", "critics", "targets"):
        for name, value in sa["agent"][part].items():
            assert torch.equal(value, sb["agent"][part][name]), f"{part}.{name}"
    assert torch.equal(sa["agent"]["lagrange"]["logit"], sb["agent"]["lagrange"]["logit"])
    assert sa["loop"] == sb["loop"]


# --- the CLI on a tiny run ---------------------------------------------------------------------
def tiny_run(path: Path) -> Run:
    """following (9 traces), splits 5/2/2, every trace labelled normal, an untrained regressor and
    its shield (fitted on the training traces, as train-regressors fits it)."""
    run = Run.create(path)
    table = following(n_traces=9, steps=60)  # 60, 55, ..., 20 samples
    run.write_table("following", table)
    ids = sorted(table["trace_id"].unique().to_list())
    run.write_table(
        "splits",
        pl.DataFrame({"trace_id": ids, "split": ["train"] * 5 + ["val"] * 2 + ["test"] * 2}),
    )
    run.write_table(
        "trace_styles",
        pl.DataFrame(
            {
                "trace_id": ids,
                "n_steps": list(range(60, 15, -5)),
                "share_aggressive": [0.1] * 9,
                "share_normal": [0.8] * 9,
                "share_conservative": [0.1] * 9,
                "label": ["normal"] * 9,
            }
        ),
    )
    torch.manual_seed(0)
    model = Regressor(
        RegressorConfig(hidden=(8,), dropout=(0.0,)),
        torch.zeros(len(FEATURES)),
        torch.ones(len(FEATURES)),
    )
    model.save(run.subdir("models") / "dnn_normal.safetensors")
    save_style_shield(run, "normal", model, style_batches(run, "normal")["train"])
    return run


CLI_OPTIONS = [
    "--style",
    "normal",
    "--ego-drl-styles",
    "",
    "--episodes",
    "36",
    "--checkpoint-every",
    "12",
    "--eval-every",
    "12",
    "--n-envs",
    "4",
    "--random-episodes",
    "6",
    "--limit-start-episode",
    "6",
    "--actor-hidden",
    "16,32,16",
    "--critic-hidden",
    "16,16",
    "--batch-size",
    "32",
    "--quiet",
]


def test_a_shield_of_an_earlier_fit_rule_is_fitted_again_but_a_corrupt_one_is_an_error(tmp_path):
    run = tiny_run(tmp_path / "run")
    run.write_table("tags", run.read("following"))
    path = run.path / "models" / "shield_normal.json"
    fitted = load_shield(path, within_limit=True)
    old = {"format": "aa-viz-shield/1", "style": "normal", "params": {"omega": 1.3, "decay": 0.4}}
    path.write_text(json.dumps(old))
    assert load_style_shield(run, "normal") == fitted
    assert json.loads(path.read_text())["format"] == SHIELD_FORMAT
    path.write_text("{not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        load_style_shield(run, "normal")
    assert path.read_text() == "{not json"


def cli(run: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "aa_viz.cli", "train-agents", str(run), *CLI_OPTIONS, *extra]


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """A tiny run trained once uninterrupted through the CLI."""
    run = tiny_run(tmp_path_factory.mktemp("whole"))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        cli(run.path), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return run


def test_killed_cli_resumes_to_the_uninterrupted_result(trained_run, tmp_path):
    run = tiny_run(tmp_path / "killed")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    checkpoint = run.path / "agents" / "normal" / "cdrl" / "seed_0" / "checkpoint.json"
    proc = subprocess.Popen(
        cli(run.path), cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    while not checkpoint.is_file() and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert load_state(checkpoint.with_suffix(""))["loop"]["episodes"] < 36, (
        "killed too late to test resume"
    )
    done = subprocess.run(
        cli(run.path, "--resume"), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert_same_agent(
        trained_run.path / "agents/normal/cdrl/seed_0/checkpoint", checkpoint.with_suffix("")
    )
    whole = pl.read_parquet(trained_run.path / "training_metrics.parquet")
    assert pl.read_parquet(run.path / "training_metrics.parquet").equals(whole)
    assert set(whole["controller"]) == {"cdrl"} and set(whole["style"]) == {"normal"}


def test_agents_trained_side_by_side_equal_those_trained_in_turn(tmp_path):
    sac = SACConfig(
        actor_hidden=(16, 32, 16), critic_hidden=(16, 16), random_episodes=4, batch_size=32
    )
    cfg = AgentTrainingConfig(
        episodes=16, n_envs=4, eval_every=8, checkpoint_every=8, ego_drl_styles=("normal",)
    )
    runs = {workers: tiny_run(tmp_path / f"workers{workers}") for workers in (1, 2)}
    for workers, run in runs.items():
        done = []
        train_agents(
            run,
            ["normal"],
            sac,
            TINY_ENV,
            dataclasses.replace(cfg, workers=workers),
            progress=False,
            on_done=lambda style, controller, metrics, done=done: done.append(controller),
        )
        assert sorted(done) == ["cdrl", "ego_drl"]
    for controller in ("cdrl", "ego_drl"):
        assert_same_agent(
            *(
                run.path / "agents/normal" / controller / "seed_0/checkpoint"
                for run in runs.values()
            )
        )
    tables = [
        pl.read_parquet(run.path / "training_metrics.parquet").sort("controller", "kind", "episode")
        for run in runs.values()
    ]
    assert tables[0].equals(tables[1])


def test_each_styles_agent_trains_and_drives_with_its_own_residual_bound(tmp_path):
    run = tiny_run(tmp_path / "bounds")
    env = dataclasses.replace(
        TINY_ENV, action_space="shielded_residual", style_residual_bounds=(0.5, 2.0, 4.0)
    )
    sac = SACConfig(actor_hidden=(8, 8, 8), critic_hidden=(8, 8), random_episodes=2)
    train_agents(
        run,
        ["normal"],
        sac,
        env,
        AgentTrainingConfig(episodes=4, n_envs=2, eval_every=4, ego_drl_styles=()),
        progress=False,
    )
    best = load_best(run.path / "agents/normal/cdrl/seed_0/best")
    assert best is not None
    assert (best[0].env_cfg.residual_bound, best[0].env_cfg.style_residual_bounds) == (2.0, ())
    recorded = run.last_step("train-agents")["config"]["env"]
    assert recorded["style_residual_bounds"] == [0.5, 2.0, 4.0]


def test_evaluate_writes_eval_and_rollout_rows(trained_run):
    table = evaluate_controllers(trained_run, ("normal",))
    assert table.height == 2 and set(table["controller"]) == {"cdrl"}  # one row per test trace
    assert table["trace_id"].to_list() == ["toy:7", "toy:8"]
    assert table["n_steps"].to_list() == [25, 20] and table["seed"].to_list() == [0, 0]
    assert (table["avoidable_violations"] <= table["n_violations"]).all()
    assert table["min_headway"].is_finite().all() and (table["rmse_to_regressor"] >= 0).all()
    assert (table["n_steps_after_recovery"] <= table["n_steps"]).all()
    rollouts = trained_run.read("rollouts")
    assert rollouts.height == 45 and rollouts["lagrange"].is_not_null().all()
    evaluate_controllers(trained_run, ("normal",))  # again: replaces, does not duplicate
    assert trained_run.read("rollouts").height == 45
    assert trained_run.read("eval_controllers").equals(table)


def test_seeds_train_independently_and_the_same_seed_repeats_in_a_fresh_process(
    trained_run, tmp_path
):
    run = tiny_run(tmp_path / "seeds")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        cli(run.path, "--seeds", "2"),
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    metrics = pl.read_parquet(run.path / "training_metrics.parquet")
    assert set(metrics["seed"]) == {0, 1}
    once = pl.read_parquet(trained_run.path / "training_metrics.parquet")
    again = metrics.filter(pl.col("seed") == 0)
    assert again.equals(once)  # same seed, same machine, another process: the same training
    other = metrics.filter(pl.col("seed") == 1).drop("seed")
    assert not other.equals(again.drop("seed"))
    table = evaluate_controllers(run, ("normal",))
    agg = summary(table).row(0, named=True)
    assert agg["seeds"] == 2 and agg["rmse_to_regressor_after_ci"] is not None


def test_unknown_ego_drl_style_is_one_line_error(tmp_path):
    run = tiny_run(tmp_path / "bad")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "aa_viz.cli",
            "train-agents",
            str(run.path),
            "--ego-drl-styles",
            "reckless",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "reckless" in done.stderr and "Traceback" not in done.stderr


def test_style_traces_fall_back_to_the_largest_shares(tmp_path):
    run = tiny_run(tmp_path / "styles")
    styles = run.read("trace_styles").with_columns(
        share_aggressive=pl.Series([0.1, 0.4, 0.2, 0.3, 0.0, 0.2, 0.1, 0.05, 0.3])
    )
    run.write_table("trace_styles", styles)
    normal = style_trace_ids(run, "normal")
    assert [len(normal[s]) for s in ("train", "val", "test")] == [5, 2, 2]
    aggressive = style_trace_ids(run, "aggressive")  # no trace labelled aggressive
    assert aggressive == {"train": ["toy:1", "toy:3", "toy:2"], "val": ["toy:5"], "test": ["toy:8"]}


def test_adaptive_with_one_agent_for_every_style_drives_as_that_agent(trained_run, tmp_path):
    import shutil

    run = Run.open(shutil.copytree(trained_run.path, tmp_path / "run"))
    for style in ("aggressive", "conservative"):
        shutil.copytree(run.path / "agents" / "normal", run.path / "agents" / style)
        models = (run.path / "models").glob("*_normal.*")  # each agent's regressor and shield
        for model in models:
            shutil.copy(model, model.with_name(model.name.replace("normal", style)))
    table = evaluate_controllers(run, ("normal",))
    cdrl, adaptive = (
        table.filter(pl.col("controller") == c).sort("trace_id") for c in ("cdrl", "adaptive")
    )
    assert adaptive.height == 2 and adaptive["style_switches"].is_not_null().all()
    assert cdrl["style_switches"].is_null().all()
    same = [c for c in table.columns if c not in ("controller", "lagrange", "style_switches")]
    assert adaptive.select(same).equals(cdrl.select(same))
    identification = run.read("identification")
    assert set(identification["trace_id"]) == {"toy:7", "toy:8"}
    rollouts = run.read("rollouts")
    assert rollouts.filter(pl.col("controller") == "adaptive").height == 45
