"""Per-trace controller metrics against hand-computed values: violations and the avoidable ones,
RMSE to the regressor and to the human before and after recovery, spacing error, jerk; and the
summary over seeds with its 95 % t-interval."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from aa_viz.control.agent_evaluation import trace_metrics
from aa_viz.control.seed_summary import headline, interval, per_seed, summary


def _rollout(below: list[int], trace: str, controller: str = "cdrl") -> pl.DataFrame:
    n = len(below)
    return pl.DataFrame(
        {
            "controller": controller,
            "style": "aggressive",
            "trace_id": trace,
            "step": np.arange(n),
            "ego_a": [0.5] * n,
            "headway": [0.9 if b else 1.2 for b in below],
            "jerk": [1.0, -1.0] * (n // 2) + [1.0] * (n % 2),
            "gap": [20.0] * n,
        }
    )


def _following(rollout: pl.DataFrame, human_a: list[float]) -> pl.DataFrame:
    return rollout.select("trace_id", "step", gap=pl.col("gap") - 2.0, ego_a=pl.Series(human_a))


def test_avoidable_violations_and_rmse_before_and_after_recovery():
    rollout = pl.concat([_rollout([1, 1, 0, 0, 1, 0], "a"), _rollout([0, 0, 1, 1], "b")])
    # human: 0.5 except at a's first two steps (0.1): error 0.4 before recovery, 0 after
    following = _following(rollout, [0.1, 0.1, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    # regressor: 0.2 before recovery, 0.4 after on trace a; 0.5 everywhere on b
    a_pred = np.array([0.2, 0.2, 0.4, 0.4, 0.4, 0.4, 0.5, 0.5, 0.5, 0.5])
    table = trace_metrics(rollout, following, a_pred, lam=0.3, seed=7).sort("trace_id")
    a, b = table.row(0, named=True), table.row(1, named=True)
    assert (a["n_violations"], a["starts_in_violation"], a["avoidable_violations"]) == (3, True, 1)
    assert (b["n_violations"], b["starts_in_violation"], b["avoidable_violations"]) == (2, False, 2)
    assert (a["n_steps"], a["n_steps_after_recovery"]) == (6, 4)
    assert a["rmse_to_regressor_before"] == pytest.approx(0.3)
    assert a["rmse_to_regressor_after"] == pytest.approx(0.1)
    # all six: sqrt((2 * 0.09 + 4 * 0.01) / 6)
    assert a["rmse_to_regressor"] == pytest.approx(np.sqrt(0.22 / 6))
    assert a["rmse_to_human_before"] == pytest.approx(0.4)
    assert a["rmse_to_human_after"] == pytest.approx(0.0)
    assert b["rmse_to_regressor_before"] is None and b["rmse_to_regressor_after"] == 0.0
    assert a["spacing_rmse"] == pytest.approx(2.0) and a["rms_jerk"] == pytest.approx(1.0)
    assert a["min_headway"] == pytest.approx(0.9) and a["min_headway_after_recovery"] == 0.9
    assert a["lagrange"] == pytest.approx(0.3) and a["seed"] == 7 and not a["collided"]


def test_a_collision_is_always_avoidable_even_before_recovery():
    rollout = _rollout([1, 1, 1], "c").with_columns(
        gap=pl.Series([1.0, 0.5, -0.1]), headway=pl.Series([0.5, 0.3, -0.01])
    )
    row = trace_metrics(rollout, _following(rollout, [0.5] * 3), np.full(3, 0.5)).row(0, named=True)
    assert (row["n_violations"], row["avoidable_violations"], row["collided"]) == (3, 1, True)
    assert row["seed"] is None and row["lagrange"] is None


def test_summary_is_mean_and_t_interval_over_seeds():
    frames = []
    for seed, offset in zip((0, 1, 2), (0.0, 0.1, 0.2), strict=True):
        rollout = _rollout([0, 0, 0, 0], "a")
        a_pred = np.full(4, 0.5 - offset)  # after-recovery RMSE of seed s = offset
        following = _following(rollout, [0.5] * 4)
        frames.append(trace_metrics(rollout, following, a_pred, lam=0.1 * seed, seed=seed))
    agg = summary(pl.concat(frames)).row(0, named=True)
    assert agg["seeds"] == 3 and agg["traces"] == 1
    assert agg["rmse_to_regressor_after"] == pytest.approx(0.1)
    # sd of (0, 0.1, 0.2) = 0.1; t(0.975, 2) = 4.302653; half-width 4.302653 * 0.1 / sqrt(3)
    assert agg["rmse_to_regressor_after_ci"] == pytest.approx(4.302653 * 0.1 / np.sqrt(3), 1e-5)
    assert agg["lagrange"] == pytest.approx(0.1) and agg["paper_rmse"] == pytest.approx(0.282)
    assert list(headline(pl.concat(frames)).columns)[:4] == [
        "controller",
        "style",
        "seeds",
        "rmse_to_regressor_after",
    ]


def test_interval_is_null_for_a_single_seed():
    half = interval(pl.Series([0.1, 0.2]), pl.Series([1, 4]))
    assert half[0] is None and half[1] == pytest.approx(3.182446 * 0.2 / 2, 1e-5)


def test_a_trace_that_never_reaches_omega_is_counted_and_left_out_of_the_rmse():
    frames = []
    # seed 0 recovers on both traces; seed 1 on trace b only; seed 2 on neither
    # (after-recovery error on b: 0.1, 0.3 for seeds 0, 1; seed 0's trace a: 0.1)
    for seed, below_a, below_b, error in (
        (0, [1, 0, 0], [0, 0, 0], 0.1),
        (1, [1, 1, 1], [1, 0, 0], 0.3),
        (2, [1, 1, 1], [1, 1, 1], 0.0),
    ):
        rollout = pl.concat([_rollout(below_a, "a"), _rollout(below_b, "b")])
        a_pred = np.full(6, 0.5 - error)
        frames.append(trace_metrics(rollout, _following(rollout, [0.5] * 6), a_pred, 0.0, seed))
    table = pl.concat(frames)
    seeds = per_seed(table).sort("seed")
    assert seeds["unrecovered_traces"].to_list() == [0, 1, 2]
    assert seeds["avoidable_violations"].to_list() == [0, 0, 0]  # below omega, yet none avoidable
    assert seeds["rmse_to_regressor_after"][2] is None
    agg = summary(table).row(0, named=True)
    assert (agg["seeds"], agg["seeds_with_rmse"]) == (3, 2)
    assert agg["unrecovered_traces"] == pytest.approx(1.0)
    assert agg["unrecovered_traces_worst_seed"] == 2
    # the mean and interval are over the two seeds with an RMSE: 0.1 and 0.3
    assert agg["rmse_to_regressor_after"] == pytest.approx(0.2)
    # sd of (0.1, 0.3) = 0.141421; t(0.975, 1) = 12.706205; half-width 12.706205 * 0.141421 / sqrt 2
    assert agg["rmse_to_regressor_after_ci"] == pytest.approx(12.706205 * 0.1, 1e-5)
    assert headline(table)["unrecovered_traces_worst_seed"].to_list() == [2]
