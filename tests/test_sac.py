"""SAC-Lagrangian pieces: the critic ensemble equals separate MLPs, the squashed Gaussian's bounds
and log-probability, the replay ring, one update's effect, Ego_DRL's lambda, exact checkpoint round
trips."""

from __future__ import annotations

import math

import pytest
import torch

from aa_viz.config import SACConfig
from aa_viz.control.buffer import ReplayBuffer
from aa_viz.control.checkpoint import load_state, save_state
from aa_viz.control.networks import Actor, CriticEnsemble
from aa_viz.control.sac import SACLagrangian, cost_target
from aa_viz.errors import ModelFileError

SMALL = SACConfig(actor_hidden=(16, 32, 16), critic_hidden=(16, 16), batch_size=32)


def filled(n: int = 200) -> ReplayBuffer:
    buf = ReplayBuffer(n, 6)
    buf.add(
        obs=torch.randn(n, 6),
        action=torch.rand(n) * 8 - 4,
        reward=torch.randn(n),
        cost=(torch.rand(n) < 0.3).float(),
        next_obs=torch.randn(n, 6),
        terminated=torch.zeros(n),
    )
    return buf


def test_critic_ensemble_equals_separate_mlps():
    ens = CriticEnsemble(7, (16, 16))
    x = torch.randn(5, 7)
    q = ens(x)
    assert q.shape == (3, 5)
    for k in range(3):
        h = x
        for i, (w, b) in enumerate(zip(ens.weights, ens.biases, strict=True)):
            h = h @ w[k] + b[k]
            h = torch.relu(h) if i < 2 else h
        torch.testing.assert_close(q[k], h.squeeze(-1))


def test_actor_actions_are_bounded_and_log_prob_matches_the_change_of_variables():
    actor = Actor(6, (16, 32, 16), 4.0)
    obs = torch.randn(512, 6)
    with torch.no_grad():
        action, log_prob = actor.sample(obs)
    assert float(action.abs().max()) <= 4.0
    with torch.no_grad():
        mean, log_std = actor(obs)
    u = torch.atanh((action / 4.0).clamp(-1 + 1e-6, 1 - 1e-6))
    normal = torch.distributions.Normal(mean, log_std.exp())
    expected = normal.log_prob(u) - torch.log(4.0 * (1 - torch.tanh(u) ** 2))
    inside = (action / 4.0).abs() < 0.99  # away from the saturation, where the 1e-6 guard matters
    torch.testing.assert_close(log_prob[inside], expected[inside], atol=2e-3, rtol=1e-3)
    with torch.no_grad():
        assert float(actor.greedy(obs).abs().max()) <= 4.0


def test_replay_buffer_wraps_and_keeps_reward_and_cost_apart():
    buf = ReplayBuffer(5, 6)
    for start in (0, 3, 6):
        idx = torch.arange(start, start + 3, dtype=torch.float32)
        buf.add(
            obs=idx[:, None].expand(3, 6),
            action=idx,
            reward=idx,
            cost=-idx,
            next_obs=idx[:, None].expand(3, 6),
            terminated=torch.zeros(3),
        )
    assert buf.size == 5 and buf.ptr == 4
    assert sorted(buf.data["reward"].tolist()) == [4.0, 5.0, 6.0, 7.0, 8.0]
    torch.testing.assert_close(buf.data["cost"], -buf.data["reward"])
    other = ReplayBuffer(5, 6)
    other.load_state_dict(buf.state_dict())
    torch.testing.assert_close(other.data["obs"], buf.data["obs"])
    assert (other.ptr, other.size) == (4, 5)


def test_update_moves_every_network_and_the_temperature():
    agent = SACLagrangian(SMALL)
    before = [
        p.clone()
        for p in (
            *agent.actor.parameters(),
            *agent.critics.parameters(),
            *agent.targets.parameters(),
        )
    ]
    alpha = float(agent.log_alpha.detach())
    out = agent.update(filled().sample(32))
    after = [*agent.actor.parameters(), *agent.critics.parameters(), *agent.targets.parameters()]
    assert all(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    assert float(agent.log_alpha.detach()) != alpha
    assert all(math.isfinite(float(v)) for v in out.values())


def test_ego_drl_keeps_lambda_at_zero():
    agent = SACLagrangian(SMALL, constrained=False)
    agent.lagrange.update(torch.tensor([1.0]))
    agent.update(filled().sample(32))
    assert float(agent.lagrange.value) == 0.0


def test_checkpoint_round_trip_continues_identically(tmp_path):
    torch.manual_seed(3)
    buf = filled()
    agent = SACLagrangian(SMALL)
    for _ in range(3):
        agent.update(buf.sample(32))
    agent.lagrange.update(torch.tensor([0.7]))
    save_state(
        tmp_path / "ck",
        {"agent": agent.state_dict(), "rng": torch.get_rng_state(), "note": (1, "x")},
    )
    copy = SACLagrangian(SMALL)
    state = load_state(tmp_path / "ck")
    copy.load_state_dict(state["agent"])
    assert state["note"] == (1, "x")
    batch = buf.sample(32)
    torch.manual_seed(9)
    agent.update(batch)
    torch.manual_seed(9)
    copy.update(batch)
    for a, b in zip(
        agent.state_dict()["actor"].values(), copy.state_dict()["actor"].values(), strict=True
    ):
        assert torch.equal(a, b)
    for a, b in zip(agent.critics.parameters(), copy.critics.parameters(), strict=True):
        assert torch.equal(a, b)
    assert float(copy.lagrange.value) == float(agent.lagrange.value)


def test_a_corrupt_checkpoint_names_the_file(tmp_path):
    (tmp_path / "ck.json").write_text("{not json")
    with pytest.raises(ModelFileError, match="ck"):
        load_state(tmp_path / "ck")


def test_a_collision_costs_as_much_as_violating_forever():
    y = cost_target(
        torch.tensor([1.0, 0.0, 1.0]),
        torch.tensor([5.0, 5.0, 5.0]),
        torch.tensor([1.0, 0.0, 0.0]),
        0.99,
    )
    assert y.tolist() == pytest.approx([1.0 + 99.0, 0.99 * 5.0, 1.0 + 0.99 * 5.0])
