"""The shielded regressor: its barrier bound by hand, the discrete CBF invariant (hypothesis), an
aggressive regressor made safe in closed loop, the fit on training traces, and its file."""

from __future__ import annotations

import json

import polars as pl
import pytest
import torch
from agent_data import HeadwaySeeker, following
from hypothesis import given, settings
from hypothesis import strategies as st

from aa_viz.config import EnvConfig
from aa_viz.data.batches import batch_traces
from aa_viz.driving import physics
from aa_viz.driving.drive import drive
from aa_viz.errors import ModelFileError
from aa_viz.predictors.shield import (
    CLOSE_CALL_MARGIN,
    OlderShieldError,
    ShieldParams,
    below_after_reaching,
    best_shield,
    fit_shield,
    load_shield,
    save_shield,
    shield_bound,
    shield_controller,
    shield_scores,
)

DT = 0.08


def state(**values: float) -> dict[str, torch.Tensor]:
    return {k: torch.tensor([v], dtype=torch.float64) for k, v in values.items()}


def test_bound_by_hand():
    s = state(gap=25.0, ego_v=20.0, rel_v=-1.0, lead_a=-0.5)
    # h = 25 - 20 = 5; reach = -0.08 - 0.5 * 0.5 * 0.0064 = -0.0816; den = 0.08 + 0.0032
    expected = (0.2 * 5.0 - 0.0816) / 0.0832
    got = shield_bound(s, 1.0, 0.2, DT)
    assert float(got) == pytest.approx(expected)
    at_omega = state(gap=20.0, ego_v=20.0, rel_v=0.0, lead_a=0.0)
    assert float(shield_bound(at_omega, 1.0, 0.5, DT)) == 0.0


@settings(max_examples=200, deadline=None)
@given(
    gap=st.floats(1.0, 80.0),
    v=st.floats(1.0, 35.0),
    rel_v=st.floats(-5.0, 5.0),
    lead_a=st.floats(-3.0, 3.0),
    decay=st.floats(0.01, 1.0),
    omega=st.floats(0.5, 2.0),
    below=st.floats(0.0, 5.0),
)
def test_at_or_below_the_bound_the_barrier_decays_no_faster(
    gap, v, rel_v, lead_a, decay, omega, below
):
    s = state(gap=gap, ego_v=v, rel_v=rel_v, lead_a=lead_a)
    a = shield_bound(s, omega, decay, DT) - below
    f64 = torch.float64
    lead_x, _ = physics.motion_step(
        torch.tensor([gap], dtype=f64), torch.tensor([v + rel_v], dtype=f64), lead_a, DT
    )
    ego_x, ego_v = physics.motion_step(
        torch.tensor([0.0], dtype=f64), torch.tensor([v], dtype=f64), a, DT
    )
    h0 = gap - omega * v
    h1 = (lead_x - ego_x) - omega * ego_v
    assert float(h1) >= (1 - decay) * h0 - 1e-9


def test_shield_makes_an_aggressive_regressor_keep_omega():
    traces = batch_traces(following(n_traces=4, steps=80, headway0=1.3))
    tailgater = HeadwaySeeker(target_headway=0.6, gain_h=2.0)
    env = EnvConfig()
    raw, safe = shield_scores(traces, tailgater, [1e-3, 1.1], [1.0, 0.2], env).iter_rows(named=True)
    assert raw["avoidable_violations"] > 0 and safe["avoidable_violations"] == 0
    alone = shield_scores(traces, tailgater, [1.1], [0.2], env).row(0, named=True)
    assert alone == safe  # a population drives each parameter pair as it would drive alone
    params, grid = fit_shield(traces, tailgater, env)
    assert grid.height == 36 and grid["avoidable_violations"][0] == 0
    assert params.omega >= env.omega and 0 < params.decay <= 1


def test_a_shield_within_the_action_limit_brakes_no_faster_than_the_limit():
    traces = batch_traces(following(n_traces=4, steps=150, headway0=2.0))
    tailgater = HeadwaySeeker(target_headway=0.6, gain_h=5.0)
    env = EnvConfig()
    late, early = ShieldParams(1.1, 1.0), ShieldParams(1.1, 0.05)
    pair = ([late.omega, early.omega], [late.decay, early.decay])
    free = shield_scores(traces, tailgater, *pair, env)["avoidable_violations"].to_list()
    limited = shield_scores(traces, tailgater, *pair, env, 0.24)["avoidable_violations"].to_list()
    # decay 1 brakes at the last moment: held to 0.24 m/s^2 per step, too late; decay 0.05 early
    assert free == [0, 0] and limited[0] > 0 and limited[1] == 0
    track = drive(traces, shield_controller(tailgater, late, env.dt), env.dt, env, delta_limit=0.24)
    steps = track["ego_a"].diff(dim=-1)[(traces.mask & track["alive"])[:, 1:]]
    assert float(steps.abs().max()) <= 0.24 + 1e-12
    params, grid = fit_shield(traces, tailgater, env, 0.24)
    assert grid.height == 36 and grid["avoidable_violations"][0] == 0
    assert (params.omega, params.decay) == (grid["omega"][0], grid["decay"][0])


def test_close_calls_count_dips_below_the_margin_after_reaching_it():
    headway = torch.tensor([[0.9, 1.005, 1.02, 1.008, 0.998, 1.03]], dtype=torch.float64)
    track = {"headway": headway, "gap": 10.0 * headway}
    valid = torch.ones_like(headway, dtype=torch.bool)
    below, reached = below_after_reaching(track, valid, 1.0)
    assert (below & reached).tolist() == [[False, False, False, False, True, False]]
    close, reached_close = below_after_reaching(track, valid, 1.0 + CLOSE_CALL_MARGIN)
    # 1.008 and 0.998 are below 1.01 after 1.02 reached it; 0.9 and 1.005 came before
    assert (close & reached_close).tolist() == [[False, False, False, True, True, False]]
    track["gap"] = torch.tensor([[9.0, 10.0, 10.2, -0.1, 10.0, 10.3]], dtype=torch.float64)
    collided, _ = below_after_reaching(track, valid, 1.0)
    assert collided[0, 3]  # a collision is below any threshold


def test_a_tie_on_violations_goes_to_fewer_close_calls_before_rmse():
    grid = pl.DataFrame(
        {
            "omega": [1.05, 1.1, 1.3],
            "decay": [0.05, 0.05, 0.05],
            "avoidable_violations": [5, 5, 6],
            "close_calls": [46, 6, 0],
            "rmse_after": [0.064, 0.068, 0.01],
            "margin": [0.05, 0.1, 0.3],
        }
    )
    params, ranked = best_shield(grid)
    assert params == ShieldParams(omega=1.1, decay=0.05)
    assert ranked["omega"].to_list() == [1.1, 1.05, 1.3]


def test_shield_file_round_trip_and_bad_files(tmp_path):
    traces = batch_traces(following(n_traces=2, steps=40))
    params, grid = fit_shield(traces, HeadwaySeeker(), EnvConfig())
    path = save_shield(tmp_path / "shield_normal.json", params, "normal", grid)
    assert load_shield(path) == params
    with pytest.raises(ModelFileError, match="within_limit"):
        load_shield(path, within_limit=True)
    limited = ShieldParams(omega=1.05, decay=0.05)
    save_shield(path, params, "normal", grid, (0.24, limited, grid))
    assert load_shield(path, within_limit=True) == limited
    assert load_shield(path) == params
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "format": "aa-viz-shield/1"}))
    with pytest.raises(OlderShieldError, match="earlier rule"):
        load_shield(path)
    for broken in (
        {**doc, "format": "x"},
        {**doc, "params": {"omega": "far"}},
        {**doc, "params": {"omega": 1.0, "decay": 3.0}},
    ):
        path.write_text(json.dumps(broken))
        with pytest.raises(ModelFileError, match="shield"):
            load_shield(path)
    path.write_text("{not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        load_shield(path)
