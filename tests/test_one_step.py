"""One longitudinal step for every controller: the regressor, IDM and an agent give the same
trajectories through the closed-loop drive (evaluation) as through the agents' environment
(training and validation), collisions included."""

from __future__ import annotations

import pytest
import torch
from agent_data import HeadwaySeeker, following

from aa_viz.config import EnvConfig, SACConfig
from aa_viz.control.agent_evaluation import agent_controller
from aa_viz.control.env import BatchedCarFollowingEnv
from aa_viz.control.sac import SACLagrangian
from aa_viz.data.batches import batch_traces
from aa_viz.driving.drive import drive
from aa_viz.driving.step import limit_action
from aa_viz.predictors.controllers import dnn_controller, idm_controller
from aa_viz.predictors.idm import IDM_PRESETS
from aa_viz.predictors.shield import ShieldParams, shield_controller

CFG = EnvConfig()


def env_trajectory(traces, controller, limit: float) -> dict[str, list[torch.Tensor]]:
    """Step the environment over whole traces with `controller` (state dict -> action)."""
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), traces.n, CFG)
    env.reset(traces=torch.arange(traces.n))
    env.limit = limit
    out = {"accel": [], "gap": [], "active": []}
    while not bool(env.done.all()):
        res = env.step(controller(env.controller_state()))
        out["accel"].append(res.info["accel"])
        out["gap"].append(res.info["gap"])
        out["active"].append(res.active)
    return {name: torch.stack(values, dim=1) for name, values in out.items()}


LAGS = EnvConfig(agent_state="eq7_lead_lags")
RESIDUAL = EnvConfig(action_space="residual")
SHIELDED = EnvConfig(action_space="shielded_residual")
SAFE = EnvConfig(action_space="shielded_residual", safety_layer=True)
SHIELD = ShieldParams(omega=1.3, decay=0.1)


def agent(cfg: EnvConfig = CFG) -> SACLagrangian:
    torch.manual_seed(3)
    return SACLagrangian(SACConfig(), cfg, constrained=True)


CONTROLLERS = {
    "regressor": (lambda: dnn_controller(HeadwaySeeker(target_headway=1.2)), None),
    "idm": (lambda: idm_controller(IDM_PRESETS["aggressive"]), None),
    "agent": (lambda: agent_controller(agent(), CFG, HeadwaySeeker()), CFG.max_delta_a),
    "agent_lead_lags": (
        lambda: agent_controller(agent(LAGS), LAGS, HeadwaySeeker()),
        CFG.max_delta_a,
    ),
    "agent_residual": (
        lambda: agent_controller(agent(RESIDUAL), RESIDUAL, HeadwaySeeker()),
        CFG.max_delta_a,
    ),
    "agent_shielded_residual": (
        lambda: agent_controller(agent(SHIELDED), SHIELDED, HeadwaySeeker(), SHIELD),
        CFG.max_delta_a,
    ),
    "agent_safety_layer": (
        lambda: agent_controller(agent(SAFE), SAFE, HeadwaySeeker(), SHIELD),
        CFG.max_delta_a,
    ),
}


@pytest.mark.parametrize("name", list(CONTROLLERS))
@pytest.mark.parametrize("headway0", [1.5, 0.4])
def test_drive_and_environment_give_one_trajectory(name, headway0):
    traces = batch_traces(following(n_traces=3, steps=50, headway0=headway0))
    make, delta = CONTROLLERS[name]
    track = drive(traces, make(), CFG.dt, CFG, delta_limit=delta)
    stepped = env_trajectory(traces, make(), delta or CFG.a_max - CFG.a_min)
    for i in range(traces.n):
        n = int(stepped["active"][i].sum())
        alive = int(track["alive"][i, : int(traces.lengths[i])].sum())
        assert n == alive - 1  # the env steps from each state but the last it reaches
        torch.testing.assert_close(stepped["accel"][i, :n], track["ego_a"][i, :n], rtol=0, atol=0)
        torch.testing.assert_close(
            stepped["gap"][i, :n], track["gap"][i, 1 : n + 1], rtol=0, atol=1e-12
        )


def test_a_collision_ends_the_drive_as_it_ends_an_episode():
    traces = batch_traces(following(n_traces=2, steps=40, headway0=0.3))
    full = lambda s: torch.full_like(s["ego_v"], 4.0)  # noqa: E731  (floor it into the leader)
    track = drive(traces, full, CFG.dt, CFG)
    hit = track["gap"] <= 0
    first = hit.int().argmax(dim=1)
    assert bool(hit.any(dim=1).all())
    for i, k in enumerate(first.tolist()):
        assert bool(track["alive"][i, : k + 1].all()) and not bool(track["alive"][i, k + 1 :].any())
    stepped = env_trajectory(traces, full, CFG.a_max - CFG.a_min)
    assert (stepped["active"].sum(dim=1) == first).all()


def test_limit_action_clips_range_then_rate_then_reversing():
    v, prev = torch.tensor([10.0, 0.1, 10.0]), torch.tensor([0.0, 0.0, 3.9])
    a = limit_action(torch.tensor([9.0, -9.0, -9.0]), prev, v, CFG, 0.08, delta_limit=0.24)
    # 9 -> 4 -> 0.24; -9 -> -4 -> -0.24 (above -0.1 / 0.08 = -1.25); -9 -> -4 -> 3.9 - 0.24
    torch.testing.assert_close(a, torch.tensor([0.24, -0.24, 3.66]))
    stop = limit_action(torch.tensor([-4.0]), torch.tensor([-4.0]), torch.tensor([0.1]), CFG, 0.08)
    torch.testing.assert_close(stop, torch.tensor([-1.25]))  # speed stays >= 0 within the step


def test_a_residual_agent_acting_zero_drives_as_its_regressor():
    traces = batch_traces(following(n_traces=3, steps=50, headway0=0.8))
    still = agent(RESIDUAL)
    with torch.no_grad():
        still.actor.head.weight.zero_()
        still.actor.head.bias.zero_()  # greedy action a_bound tanh(0) = 0
    own = drive(
        traces, agent_controller(still, RESIDUAL, HeadwaySeeker()), CFG.dt, CFG, delta_limit=0.24
    )
    regressor = drive(traces, dnn_controller(HeadwaySeeker()), CFG.dt, CFG, delta_limit=0.24)
    torch.testing.assert_close(own["ego_a"], regressor["ego_a"], rtol=0, atol=0)


def test_a_shielded_residual_agent_acting_zero_drives_as_the_shielded_regressor():
    traces = batch_traces(following(n_traces=3, steps=50, headway0=0.8))
    still = agent(SHIELDED)
    with torch.no_grad():
        still.actor.head.weight.zero_()
        still.actor.head.bias.zero_()
    controller = agent_controller(still, SHIELDED, HeadwaySeeker(), SHIELD)
    own = drive(traces, controller, CFG.dt, CFG, delta_limit=0.24)
    shielded = shield_controller(HeadwaySeeker(), SHIELD, CFG.dt)
    shield = drive(traces, shielded, CFG.dt, CFG, delta_limit=0.24)
    torch.testing.assert_close(own["ego_a"], shield["ego_a"], rtol=0, atol=0)
    regressor = drive(traces, dnn_controller(HeadwaySeeker()), CFG.dt, CFG, delta_limit=0.24)
    assert not torch.equal(own["ego_a"], regressor["ego_a"])  # the shield acted
