"""The agents' safety layer: its bound by hand, the largest acceleration the one step (advance)
can still brake from to a standstill without the headway falling under the kept level, and an
agent pushing at it behind a leader that brakes to a stop."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
import torch
from agent_data import LENGTH, HeadwaySeeker, following, with_following_columns
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from aa_viz.config import EnvConfig, SACConfig
from aa_viz.control.agent_evaluation import agent_controller
from aa_viz.control.env import commanded_acceleration
from aa_viz.control.sac import SACLagrangian
from aa_viz.control.safety_layer import (
    COLLISION_GAP,
    LAYER_HORIZON_S,
    braking_bound,
    safety_layer_bound,
)
from aa_viz.data.batches import batch_traces
from aa_viz.driving.drive import drive
from aa_viz.driving.physics import MIN_SPEED_FOR_HEADWAY
from aa_viz.driving.step import advance, limit_action
from aa_viz.predictors.shield import CLOSE_CALL_MARGIN, ShieldParams

SAFE = EnvConfig(action_space="shielded_residual", safety_layer=True)
KEPT = SAFE.omega + CLOSE_CALL_MARGIN  # [s] 1.01


def one(x: float) -> torch.Tensor:
    """A batch of one float64 value."""
    return torch.tensor([x], dtype=torch.float64)


def test_the_safety_layer_bound_by_hand():
    # Both at 20 m/s, gap 20.2 m: headway 1.01 s, at omega or above, so the floor is 0; the
    # barrier gap - 1.01 (v + 0.1) is -0.101 m now. After one step of a it is
    # -0.101 - (dt^2 / 2 + 1.01 dt) a = -0.101 - 0.084 a (the braking after only raises it):
    # a <= -1.20238, brake to regain the level.
    # Gap 100 m, both at 20 m/s: the plan from any a up to a_max keeps the barrier, so the bound
    # is the top of the plan's last segment, a_min + 34 * 0.24 = 4.16 m/s^2 (>= a_max).
    state = {
        "gap": torch.tensor([20.2, 100.0], dtype=torch.float64),
        "ego_v": torch.tensor([20.0, 20.0], dtype=torch.float64),
        "rel_v": torch.zeros(2, dtype=torch.float64),
        "lead_a": torch.zeros(2, dtype=torch.float64),
    }
    expected = [-0.101 / 0.084, -4.0 + 34 * 0.24]
    assert safety_layer_bound(state, SAFE).tolist() == pytest.approx(expected, abs=1e-9)
    origin, action = torch.tensor([2.0, 3.0]), torch.tensor([0.5, 0.5])
    commanded = commanded_acceleration(action, origin, state, SAFE)
    assert commanded.tolist() == pytest.approx([expected[0], 3.5], abs=1e-9)  # lowered / as asked
    off = EnvConfig(action_space="shielded_residual")
    assert commanded_acceleration(action, origin, state, off).tolist() == pytest.approx([2.5, 3.5])


def braking_barrier(
    start: float, state: dict, cfg: EnvConfig, lead_a: float, kept_headway: float, kept_gap: float
) -> float:
    """The lowest barrier gap - kept_headway v - kept_gap over LAYER_HORIZON_S of the one step
    (limits and advance) when the ego brakes from `start` as fast as the change limit allows, down
    to a_min, and the leader brakes at `lead_a` (if negative) until it stands still."""
    dt = cfg.dt
    x, v, prev = one(0.0), state["ego_v"].clone(), one(start)
    lead_x, lead_v = float(state["gap"]) + LENGTH, float(state["ego_v"] + state["rel_v"])
    lead_a = min(lead_a, 0.0)
    lowest = float("inf")
    for k in range(round(LAYER_HORIZON_S / dt)):
        moving = min(dt, lead_v / -lead_a) if lead_a < 0 else dt
        lead_x += lead_v * moving + 0.5 * lead_a * moving * moving
        lead_v = max(lead_v + lead_a * dt, 0.0)
        a = limit_action(one(max(start - k * cfg.max_delta_a, cfg.a_min)), prev, v, cfg, dt)
        moved = advance(x, v, a, (one(lead_x), one(LENGTH), one(LENGTH)), dt)
        x, v, prev = moved.x, moved.v, a
        lowest = min(lowest, float(moved.gap - kept_headway * moved.v - kept_gap))
    return lowest


TIERS = {
    # the headway tier: kept 1.01 s over v + 0.1 m/s, the leader braking as it does
    "headway": lambda lead_a: (lead_a, KEPT, KEPT * MIN_SPEED_FOR_HEADWAY),
    # the collision tier: 1 m (and dt / 2 s) to a leader braking at a_min (or harder, as it does)
    "collision": lambda lead_a: (min(lead_a, SAFE.a_min), SAFE.dt / 2, COLLISION_GAP),
}


@pytest.mark.parametrize("tier", list(TIERS))
@settings(max_examples=100, deadline=None)
@given(
    ego_v=st.floats(0.0, 35.0),
    headway=st.floats(0.6, 3.0),
    rel_v=st.floats(-15.0, 3.0),
    lead_a=st.floats(-4.0, 0.0),
)
@example(ego_v=24.35, headway=51.68 / 24.35, rel_v=-14.57, lead_a=-3.07)  # a_min binds
@example(ego_v=20.0, headway=1.5, rel_v=-2.0, lead_a=-3.0)  # the leader stops within 7 s
@example(ego_v=1.5, headway=1.2, rel_v=-1.5, lead_a=0.0)  # behind a stopped leader
def test_each_bound_is_the_largest_acceleration_braking_can_still_stop_from(
    tier, ego_v, headway, rel_v, lead_a
):
    # through the one step (advance, which stops the ego at 0 m/s), the leader braking as the
    # tier has it until it stands still: from the bound, braking as fast as the limit allows
    # (down to a_min) keeps the barrier at or above 0 from its level up (1 s headway; 1 m gap),
    # and no lower than now below it, all the way to a standstill; from a bit more it does not
    assume(ego_v + rel_v >= 0.0)
    gap = max(headway * ego_v, 0.05)
    state = {"gap": one(gap), "ego_v": one(ego_v), "rel_v": one(rel_v), "lead_a": one(lead_a)}
    lead_brake, kept_headway, kept_gap = TIERS[tier](lead_a)
    now = gap - kept_headway * ego_v - kept_gap
    if tier == "headway":
        at_level = gap / max(ego_v, MIN_SPEED_FOR_HEADWAY) >= SAFE.omega
    else:
        at_level = gap >= COLLISION_GAP
    floor = 0.0 if at_level else min(now, 0.0)
    bound = float(
        braking_bound(
            state, SAFE, one(lead_brake), kept_headway, kept_gap, torch.tensor([at_level])
        )
    )
    assume(SAFE.a_min < bound < SAFE.a_max)  # below: the next test; above: a_max holds
    barrier = braking_barrier(bound, state, SAFE, lead_brake, kept_headway, kept_gap)
    assert barrier >= floor - 1e-7
    above = braking_barrier(bound + 0.01, state, SAFE, lead_brake, kept_headway, kept_gap)
    assert above < floor
    # the layer's bound is the lower of the two tiers'
    assert float(safety_layer_bound(state, SAFE)) <= bound + 1e-12


def test_the_safety_layer_brakes_at_a_min_where_nothing_holds_the_level():
    # both at 30 m/s, gap 30.3 m (on the level), closing at 10 m/s, both braking at a_min = -4:
    # one step later the gap is 0.8 m shorter and v 0.32 m/s lower, h = -0.8 + 1.01 * 0.32 < 0
    # whatever the ego does, so the layer asks for less than a_min and the car brakes at a_min
    state = {"gap": one(30.3), "ego_v": one(30.0), "rel_v": one(-10.0), "lead_a": one(-4.0)}
    bound = float(safety_layer_bound(state, SAFE))
    assert bound < SAFE.a_min
    commanded = commanded_acceleration(one(0.5), one(0.0), state, SAFE)
    assert float(limit_action(commanded, one(-3.9), one(30.0), SAFE, SAFE.dt)) == SAFE.a_min


def stopping_leader(speed: float, brake: float, headway0: float, steps: int = 250):
    """One trace: both at `speed` [m/s], `headway0` [s] apart, the leader braking at `brake`
    [m/s^2] from t = 1 s until it stands still (its position by Eq. 12, stopping within the step
    its speed reaches 0), then standing."""
    dt = 0.08
    lead_x, lead_v, lead_a = np.empty(steps), np.empty(steps), np.zeros(steps)
    x, v = speed * headway0 + LENGTH, speed
    for k in range(steps):
        lead_x[k], lead_v[k] = x, v
        a = -brake if k * dt >= 1.0 and v > 0.0 else 0.0
        moving = min(dt, v / brake) if a < 0.0 else dt
        x, v = x + v * moving + 0.5 * a * moving * moving, max(v + a * dt, 0.0)
        lead_a[k] = a
    frame = following(n_traces=1, steps=steps, headway0=headway0, lead_speed=speed)
    frame = frame.with_columns(
        lead_x=pl.Series(lead_x), lead_v=pl.Series(lead_v), lead_a=pl.Series(lead_a)
    )
    frame = frame.with_columns(ego_v=pl.lit(speed), ego_x=pl.col("step") * dt * speed + dt * speed)
    return with_following_columns(frame)


@pytest.mark.parametrize(
    ("speed", "brake", "headway0", "holds_omega"),
    [(20.0, 3.0, 1.5, True), (30.0, 4.0, 1.3, True), (8.0, 4.0, 1.2, False)],
)
def test_an_agent_pushing_at_the_layer_stops_behind_a_leader_braking_to_a_standstill(
    speed, brake, headway0, holds_omega
):
    # the agent asks for the shield's acceleration + 4 m/s^2 at every step; the leader brakes
    # suddenly (from 0 to -brake in one step) and hard until it stands still. With the layer the
    # ego stops behind it, never closer than COLLISION_GAP (the collision tier expects a leader
    # braking at a_min at any moment, so it never pushed into a gap it could not stop in). The
    # headway tier expects the leader to hold its speed until it brakes: its 1 s holds, but for a
    # leader at 8 m/s braking at a_min at once from 1.2 s, where the ramp of 0.24 m/s^2 per step
    # dips under it for a moment (to 0.94 s)
    traces = batch_traces(stopping_leader(speed, brake, headway0))
    pushy = SACLagrangian(SACConfig(), EnvConfig(action_space="shielded_residual"), True)
    with torch.no_grad():
        pushy.actor.head.weight.zero_()
        pushy.actor.head.bias.fill_(5.0)  # greedy action about +a_bound: always faster
    shield = ShieldParams(omega=1.0, decay=1.0)

    def track(cfg: EnvConfig) -> dict[str, torch.Tensor]:
        controller = agent_controller(pushy, cfg, HeadwaySeeker(), shield)
        return drive(traces, controller, cfg.dt, cfg, delta_limit=cfg.max_delta_a)

    unlayered = track(EnvConfig(action_space="shielded_residual"))
    assert not bool(unlayered["alive"].all())  # without the layer it hits the leader
    layered = track(SAFE)
    assert bool(layered["alive"].all())
    assert float(layered["gap"].min()) >= COLLISION_GAP - 1e-9
    assert float(layered["ego_v"][0, -1]) == 0.0  # standing behind the stopped leader
    assert (float(layered["headway"].min()) >= SAFE.omega) == holds_omega
    assert float(layered["headway"].min()) > 0.9
