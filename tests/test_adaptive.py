"""The adaptive controller: it applies the identified style's agent at every step, holds the
last identification past a trace's end, and a switch never breaks the action-change limit."""

from __future__ import annotations

import polars as pl
import torch
from agent_data import following

from aa_viz.config import EnvConfig
from aa_viz.control.adaptive import adaptive_controller, identified_steps, switches
from aa_viz.data.batches import batch_traces
from aa_viz.driving.drive import drive

CFG = EnvConfig()


def identification(traces, styles_of) -> pl.DataFrame:
    """One identification row per step of each trace: styles_of(trace index, step) -> style."""
    rows = []
    for i, trace_id in enumerate(traces.trace_ids):
        for k in range(int(traces.lengths[i])):
            rows.append({"trace_id": trace_id, "step": k, "style": styles_of(i, k)})
    return pl.DataFrame(rows)


def constant(value: float):
    return lambda s: torch.full_like(s["ego_v"], value)


AGENTS = {"aggressive": constant(1.0), "normal": constant(0.0), "conservative": constant(-1.0)}


def test_identified_steps_follow_the_trace_order_and_hold_past_the_end():
    traces = batch_traces(following(n_traces=2, steps=12))  # 12 and 7 samples
    ident = identification(
        traces, lambda i, k: "normal" if k < 3 else ("aggressive", "conservative")[i]
    )
    dense = identified_steps(ident.sample(fraction=1.0, shuffle=True, seed=1), traces)
    assert dense.shape == (2, 12)
    assert dense[0].tolist() == [1, 1, 1] + [0] * 9
    assert dense[1].tolist() == [1, 1, 1] + [2] * 9  # steps 7..11 are padding: held


def test_each_step_takes_the_identified_agents_action():
    traces = batch_traces(following(n_traces=2, steps=30, headway0=3.0))
    plan = {0: "normal", 1: "aggressive", 2: "conservative"}
    ident = identification(traces, lambda i, k: plan[(k // 5 + i) % 3])
    controller = adaptive_controller(AGENTS, identified_steps(ident, traces))
    track = drive(traces, controller, CFG.dt, CFG)
    wanted = {"normal": 0.0, "aggressive": 1.0, "conservative": -1.0}
    for i in range(2):
        n = int(traces.lengths[i])
        expected = [wanted[plan[(k // 5 + i) % 3]] for k in range(n)]
        assert track["ego_a"][i, :n].tolist() == expected


def test_a_switch_keeps_the_action_change_limit():
    traces = batch_traces(following(n_traces=2, steps=40, headway0=3.0))
    ident = identification(traces, lambda i, k: "aggressive" if k < 10 else "conservative")
    controller = adaptive_controller(AGENTS, identified_steps(ident, traces))
    track = drive(traces, controller, CFG.dt, CFG, delta_limit=CFG.max_delta_a)
    a = torch.cat([traces["ego_a"][:, :1], track["ego_a"]], dim=1)
    for i in range(2):
        n = int(traces.lengths[i])
        steps = (a[i, 1 : n + 1] - a[i, :n]).abs()
        assert float(steps.max()) <= CFG.max_delta_a + 1e-12
    assert float(track["ego_a"][0, 30]) == -1.0  # it gets there, 0.24 m/s^2 per step


def test_switches_count_the_changes_of_the_identified_style():
    ident = pl.DataFrame(
        {
            "trace_id": ["a"] * 5 + ["b"] * 3,
            "step": [0, 1, 2, 3, 4, 0, 1, 2],
            "style": ["normal", "normal", "aggressive", "normal", "normal"] + ["normal"] * 3,
        }
    )
    counted = dict(switches(ident).iter_rows())
    assert counted == {"a": 2, "b": 0}


def test_the_adaptive_targets_compare_with_the_oracle_within_ten_percent():
    from aa_viz.control.seed_summary import adaptive_targets

    oracle = {"rmse_to_regressor_after": 0.20}
    near = {
        "rmse_to_regressor_after": 0.219,
        "avoidable_violations_worst_seed": 0,
        "unrecovered_traces_worst_seed": 0,
    }
    far = {
        "rmse_to_regressor_after": 0.221,
        "avoidable_violations_worst_seed": 3,
        "unrecovered_traces_worst_seed": 1,
    }
    # no avoidable violation, omega reached on every trace, RMSE within 10 % of the oracle's
    assert [met for *_, met in adaptive_targets("normal", near, oracle)] == [True, True, True]
    assert [met for *_, met in adaptive_targets("normal", far, oracle)] == [False, False, False]
    assert adaptive_targets("normal", None, oracle) == []
