"""Closed-loop rollouts: batched equals per-trace, IDM reproduces IDM-driven data, the motion model,
action and speed limits, the human replay and the ROLLOUT schema."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
import torch

from aa_viz.config import RegressorConfig
from aa_viz.data.batches import batch_traces
from aa_viz.driving.drive import STATE_KEYS, drive
from aa_viz.driving.rollout import human_rollout, simulate
from aa_viz.predictors.controllers import dnn_controller, gipps_controller, idm_controller
from aa_viz.predictors.gipps import GippsParams
from aa_viz.predictors.idm import IDM_PRESETS
from aa_viz.predictors.regressor import Regressor
from aa_viz.predictors.synthetic_traces import idm_tags
from data_adapters.schema import ROLLOUT

DT = 0.08


@pytest.fixture(scope="module")
def data():
    tags, styles = idm_tags(n_traces=6, steps=120, noise=0.0, seed=2)
    # ragged: cut trace 1 short so the batch pads it
    tags = tags.filter(~((pl.col("trace_id") == "synthetic:0001") & (pl.col("step") >= 70)))
    return tags, styles


def tiny_regressor() -> Regressor:
    torch.manual_seed(0)
    return Regressor(RegressorConfig(hidden=(8, 8, 8)), torch.zeros(8), torch.ones(8)).eval()


def test_batched_equals_per_trace_loop(data):
    batch = batch_traces(data[0])
    controller = gipps_controller(GippsParams())
    batched = simulate(batch, controller, name="gipps")
    single = pl.concat(
        [simulate(batch.select([i]), controller, name="gipps") for i in range(batch.n)]
    )
    assert batched.height == data[0].height
    assert batched.sort("trace_id", "step").equals(single.sort("trace_id", "step"))


def test_idm_reproduces_data_driven_by_the_same_idm(data):
    tags, _ = data
    aggressive = tags.filter(pl.col("is_aggressive"))
    out = simulate(batch_traces(aggressive), idm_controller(IDM_PRESETS["aggressive"]), name="idm")
    joined = out.join(aggressive, on=["trace_id", "step"], suffix="_data")
    np.testing.assert_allclose(joined["gap"], joined["gap_data"], atol=1e-9)
    np.testing.assert_allclose(joined["ego_a"], joined["ego_a_data"], atol=1e-9)


def test_rollout_obeys_the_motion_model_and_schema(data):
    out = simulate(
        batch_traces(data[0]), idm_controller(IDM_PRESETS["normal"]), style="normal", name="idm"
    )
    assert dict(out.schema) == ROLLOUT
    nxt = out.with_columns(
        pl.col(c).shift(-1).over("trace_id").alias(f"{c}_next") for c in ("ego_x", "ego_v")
    ).drop_nulls("ego_x_next")
    np.testing.assert_allclose(nxt["ego_v_next"], nxt["ego_v"] + nxt["ego_a"] * DT, atol=1e-9)
    np.testing.assert_allclose(
        nxt["ego_x_next"], nxt["ego_x"] + nxt["ego_v"] * DT + 0.5 * nxt["ego_a"] * DT**2, atol=1e-9
    )
    jerk = out.with_columns(j=pl.col("ego_a").diff().over("trace_id") / DT).drop_nulls("j")
    np.testing.assert_allclose(jerk["jerk"], jerk["j"], atol=1e-9)
    assert (
        out["reward_human"].null_count() == out.height
        and out["lagrange"].null_count() == out.height
    )
    assert out["cost"].to_list() == (out["headway"] < 1.0).cast(pl.Float64).to_list()


def test_actions_are_clipped_and_speed_never_negative(data):
    batch = batch_traces(data[0])
    full = simulate(batch, lambda s: torch.full_like(s["ego_v"], 100.0), name="dnn")
    assert full["ego_a"].max() == pytest.approx(4.0)
    brake = simulate(batch, lambda s: torch.full_like(s["ego_v"], -100.0), name="dnn")
    assert brake["ego_a"].min() >= -4.0 and brake["ego_v"].min() >= 0.0
    # braking at -4 m/s^2 for 9.6 s stops every full-length trace (start < 38 m/s), and it stays
    # stopped
    stopped = (
        brake.filter(pl.col("trace_id") != "synthetic:0001")
        .group_by("trace_id")
        .agg(pl.col("ego_v").last().alias("last"), pl.col("ego_v").diff().max().alias("rise"))
    )
    assert stopped["last"].max() == pytest.approx(0.0, abs=1e-12) and stopped["rise"].max() <= 0.0


def test_controller_sees_every_state_key_with_lags_filled(data):
    seen = {}

    def spy(state):
        seen.update(state)
        return torch.zeros_like(state["ego_v"])

    drive(batch_traces(data[0]), spy)
    assert set(seen) == set(STATE_KEYS)
    assert all(bool(torch.isfinite(v).all()) for v in seen.values())


def test_human_rollout_is_the_data_with_rewards(data):
    tags, _ = data
    model = tiny_regressor()
    out = human_rollout(batch_traces(tags), style="normal", predictor=model)
    joined = out.join(tags, on=["trace_id", "step"], suffix="_data")
    assert joined.height == tags.height and set(out["controller"]) == {"human"}
    for col in ("ego_x", "ego_v", "ego_a", "gap", "headway"):
        np.testing.assert_allclose(joined[col], joined[f"{col}_data"])
    assert out["reward_human"].null_count() == 0 and out["reward_human"].max() <= 1.0


def test_dnn_controller_drives_with_the_regressor(data):
    batch = batch_traces(data[0])
    model = tiny_regressor()
    out = simulate(batch, dnn_controller(model), name="dnn", predictor=model)
    # the controller applies the regressor's prediction (within the action bounds): r_h = 1
    # wherever unclipped
    free = out.filter(pl.col("ego_a").abs() < 3.99)
    assert free.height > 0 and free["reward_human"].min() == pytest.approx(1.0)
