"""Per-trace agent metrics against hand-computed values: violations, those after the first recovery,
RMSE to the regressor, spacing error and jerk."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from aa_viz.control.agent_evaluation import summary, trace_metrics


def _rollout(costs: list[float], trace: str) -> pl.DataFrame:
    n = len(costs)
    return pl.DataFrame(
        {
            "controller": "cdrl",
            "style": "aggressive",
            "trace_id": trace,
            "step": np.arange(n),
            "ego_a": [0.5] * n,
            "cost": costs,
            "headway": [0.9 if c else 1.2 for c in costs],
            "jerk": [1.0, -1.0] * (n // 2) + [1.0] * (n % 2),
            "gap": [20.0] * n,
        }
    )


def test_violations_after_recovery_exclude_an_inherited_start():
    rollout = pl.concat([_rollout([1, 1, 0, 0, 1, 0], "a"), _rollout([0, 0, 1, 1], "b")])
    following = rollout.select("trace_id", "step", gap=pl.col("gap") - 2.0)
    a_pred = np.full(rollout.height, 0.2)
    table = trace_metrics(rollout, following, a_pred, lam=0.3).sort("trace_id")
    a, b = table.row(0, named=True), table.row(1, named=True)
    assert (a["n_violations"], a["starts_in_violation"], a["n_violations_after_recovery"]) == (
        3,
        True,
        1,
    )
    assert (b["n_violations"], b["starts_in_violation"], b["n_violations_after_recovery"]) == (
        2,
        False,
        2,
    )
    assert a["violation_share"] == pytest.approx(0.5)
    assert a["rmse_to_regressor"] == pytest.approx(0.3)
    assert a["spacing_rmse"] == pytest.approx(2.0)
    assert a["rms_jerk"] == pytest.approx(1.0)
    assert a["min_headway"] == pytest.approx(0.9) and a["lagrange"] == pytest.approx(0.3)
    agg = summary(table).row(0, named=True)
    assert (
        agg["n_violations"],
        agg["traces_starting_in_violation"],
        agg["n_violations_after_recovery"],
    ) == (5, 1, 3)
    assert agg["paper_rmse"] == pytest.approx(0.282)
