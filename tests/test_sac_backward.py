"""The hand-written SAC-Lagrangian gradients: the networks' backward equals autograd, and one update
equals an autograd step on the documented losses (CleanRL's form); bfloat16 matmuls stay close."""

from __future__ import annotations

import copy

import torch

from aa_viz.config import SACConfig
from aa_viz.control.buffer import ReplayBuffer
from aa_viz.control.networks import Actor, CriticEnsemble
from aa_viz.control.sac import SACLagrangian

SMALL = SACConfig(actor_hidden=(16, 32, 16), critic_hidden=(16, 16), batch_size=32)


def batch(n: int = 32) -> dict[str, torch.Tensor]:
    buf = ReplayBuffer(n, 6)
    buf.add(
        obs=torch.randn(n, 6) * 5,
        action=torch.rand(n) * 8 - 4,
        reward=torch.randn(n),
        cost=(torch.rand(n) < 0.3).float(),
        next_obs=torch.randn(n, 6) * 5,
        terminated=(torch.rand(n) < 0.2).float(),
    )
    return buf.data


def test_actor_backward_equals_autograd():
    actor, obs = Actor(6, (16, 32, 16), 4.0), torch.randn(64, 6)
    g_action, g_logp = torch.randn(64), torch.randn(64)
    torch.manual_seed(1)
    s = actor.draw(obs)
    (g_action * s.action + g_logp * s.log_prob).sum().backward()
    expected = [p.grad.clone() for p in actor.parameters()]
    torch.manual_seed(1)
    with torch.no_grad():
        actor.backward(actor.draw(obs), g_action, g_logp)
    for got, want in zip((p.grad for p in actor.parameters()), expected, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)


def test_critic_backward_equals_autograd_for_weights_and_input():
    ens, x, g = (
        CriticEnsemble(7, (16, 16)),
        torch.randn(40, 7, requires_grad=True),
        torch.randn(3, 40),
    )
    (g * ens(x)).sum().backward()
    expected = [p.grad.clone() for p in ens.parameters()]
    with torch.no_grad():
        q, inputs = ens.values(x)
        torch.testing.assert_close(q, ens(x))
        ens.backward(g, inputs, weights=True)
        torch.testing.assert_close(ens.backward(g, inputs, weights=False), x.grad)
    for got, want in zip((p.grad for p in ens.parameters()), expected, strict=True):
        torch.testing.assert_close(got, want)


def reference_update(agent: SACLagrangian, b: dict[str, torch.Tensor]) -> None:
    """SAC-Lagrangian's update as CleanRL writes it, differentiated by autograd."""
    cfg, lam, n = agent.cfg, agent.lagrange.value.float(), b["reward"].shape[0]
    obs_n, next_n = agent.scale(b["obs"]), agent.scale(b["next_obs"])
    alpha = agent.log_alpha.detach().exp()
    both = agent.actor.draw(torch.cat([next_n, obs_n]))  # same random draws as the update
    with torch.no_grad():
        q_next = agent.targets(agent.critic_input(next_n, both.action[:n]))
        live = cfg.gamma * (1 - b["terminated"])
        y_r = b["reward"] + live * (torch.minimum(q_next[0], q_next[1]) - alpha * both.log_prob[:n])
        y_c = b["cost"] + live * q_next[2] + cfg.gamma / (1 - cfg.gamma) * b["terminated"]
    q = agent.critics(agent.critic_input(obs_n, b["action"]))
    loss = ((q[0] - y_r) ** 2).mean() + ((q[1] - y_r) ** 2).mean() + ((q[2] - y_c) ** 2).mean()
    agent.critic_opt.zero_grad()
    loss.backward()
    agent.critic_opt.step()
    action, logp = both.action[n:], both.log_prob[n:]
    q_pi = agent.critics(agent.critic_input(obs_n, action))
    actor_loss = (alpha * logp - (1 - lam) * torch.minimum(q_pi[0], q_pi[1]) + lam * q_pi[2]).mean()
    alpha_loss = -(agent.log_alpha * (logp.detach() + cfg.target_entropy)).mean()
    agent.actor_opt.zero_grad()
    agent.critics.zero_grad()
    (actor_loss + alpha_loss).backward()
    agent.actor_opt.step()
    with torch.no_grad():
        for t, p in zip(agent.targets.parameters(), agent.critics.parameters(), strict=True):
            t.mul_(1 - cfg.tau).add_(cfg.tau * p)


def test_update_equals_autograd_on_the_documented_losses():
    agent, b = SACLagrangian(SMALL), batch()
    agent.lagrange.update(torch.tensor([0.6]))  # lambda away from 0.5
    reference = copy.deepcopy(agent)
    for step in range(3):
        torch.manual_seed(10 + step)
        agent.update(b)
        torch.manual_seed(10 + step)
        reference_update(reference, b)
    for name in ("actor", "critics", "targets"):
        for got, want in zip(
            getattr(agent, name).parameters(), getattr(reference, name).parameters(), strict=True
        ):
            torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(agent.log_alpha, reference.log_alpha)


def test_bfloat16_matmuls_give_losses_close_to_float32():
    b = batch(128)
    fp32 = SACLagrangian(SACConfig(batch_size=128))
    bf16 = copy.deepcopy(fp32)
    bf16.cfg = SACConfig(batch_size=128, matmul_dtype="bfloat16")
    torch.manual_seed(4)
    out32 = fp32.update(b)
    torch.manual_seed(4)
    out16 = bf16.update(b)
    for key in ("critic_loss", "actor_loss"):
        assert abs(float(out16[key]) - float(out32[key])) <= 0.02 * abs(float(out32[key])) + 1e-3, (
            key
        )
