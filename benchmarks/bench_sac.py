"""SAC-Lagrangian updates per CPU-second at Table III sizes: plain eager PyTorch against ours.

Plain is CleanRL-style (separate critic MLPs, four Adams, autograd); ours has a critic ensemble,
hand-written gradients and a fused Adam. The ratio is printed last.

Usage: .venv/bin/python benchmarks/bench_sac.py"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time

import torch
from torch import nn

from aa_viz.config import SACConfig
from aa_viz.control.buffer import ReplayBuffer
from aa_viz.control.networks import Actor, mlp
from aa_viz.control.sac import SACLagrangian

OBS_DIM, BATCH, UPDATES, WARMUP, REPEATS, THREADS = 6, 128, 200, 20, 5, 1


class PlainSACLagrangian:
    """The baseline: CleanRL-style SAC with a cost critic and a sigmoid multiplier, nothing
    fused."""

    def __init__(self, cfg: SACConfig = SACConfig()) -> None:
        self.cfg = cfg
        self.actor = Actor(OBS_DIM, cfg.actor_hidden, 4.0)
        self.qs = [mlp((OBS_DIM + 1, *cfg.critic_hidden, 1)) for _ in range(3)]
        self.targets = [copy.deepcopy(q) for q in self.qs]
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.q_opt = torch.optim.Adam([p for q in self.qs[:2] for p in q.parameters()], lr=cfg.lr)
        self.c_opt = torch.optim.Adam(self.qs[2].parameters(), lr=cfg.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)
        self.lam = 0.5

    def update(self, b: dict[str, torch.Tensor]) -> None:
        cfg, alpha = self.cfg, self.log_alpha.exp().item()
        with torch.no_grad():
            a2, logp2 = self.actor.sample(b["next_obs"])
            x2 = torch.cat([b["next_obs"], a2.unsqueeze(-1)], -1)
            t = [q(x2).squeeze(-1) for q in self.targets]
            y_r = b["reward"] + cfg.gamma * (1 - b["terminated"]) * (
                torch.min(t[0], t[1]) - alpha * logp2
            )
            y_c = b["cost"] + cfg.gamma * (1 - b["terminated"]) * t[2]
        x = torch.cat([b["obs"], b["action"].unsqueeze(-1)], -1)
        q = [m(x).squeeze(-1) for m in self.qs]
        q_loss = nn.functional.mse_loss(q[0], y_r) + nn.functional.mse_loss(q[1], y_r)
        c_loss = nn.functional.mse_loss(q[2], y_c)
        self.q_opt.zero_grad()
        q_loss.backward()
        self.q_opt.step()
        self.c_opt.zero_grad()
        c_loss.backward()
        self.c_opt.step()
        a, logp = self.actor.sample(b["obs"])
        xa = torch.cat([b["obs"], a.unsqueeze(-1)], -1)
        qa = [m(xa).squeeze(-1) for m in self.qs]
        actor_loss = (
            alpha * logp - (1 - self.lam) * torch.min(qa[0], qa[1]) + self.lam * qa[2]
        ).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        alpha_loss = (-self.log_alpha.exp() * (logp.detach() + cfg.target_entropy)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            for q, t in zip(self.qs, self.targets, strict=True):
                for p, tp in zip(q.parameters(), t.parameters(), strict=True):
                    tp.data.copy_(cfg.tau * p.data + (1 - cfg.tau) * tp.data)


def filled_buffer(n: int = 20_000) -> ReplayBuffer:
    buf = ReplayBuffer(n, OBS_DIM)
    buf.add(
        obs=torch.randn(n, OBS_DIM),
        action=torch.rand(n) * 8 - 4,
        reward=torch.randn(n),
        cost=(torch.rand(n) < 0.2).float(),
        next_obs=torch.randn(n, OBS_DIM),
        terminated=torch.zeros(n),
    )
    return buf


def updates_per_second(agent, buf: ReplayBuffer) -> float:
    """Updates per CPU-second of this process (the machine is shared: wall time would count
    others' jobs)."""
    for _ in range(WARMUP):
        agent.update(buf.sample(BATCH))
    start = time.process_time()
    for _ in range(UPDATES):
        agent.update(buf.sample(BATCH))
    return UPDATES / (time.process_time() - start)


def main(argv: list[str] | None = None) -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args(argv)
    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    buf = filled_buffer()
    makers = {
        "plain eager, float32": PlainSACLagrangian,
        "aa_viz, float32": lambda: SACLagrangian(SACConfig(matmul_dtype="float32")),
        "aa_viz, bfloat16 matmuls": lambda: SACLagrangian(SACConfig(matmul_dtype="bfloat16")),
    }
    rates: dict[str, list[float]] = {name: [] for name in makers}
    for _ in range(REPEATS):  # interleaved: every repetition measures each side under the same load
        for name, make in makers.items():
            rates[name].append(updates_per_second(make(), buf))
    print(
        f"torch threads: {torch.get_num_threads()}, batch {BATCH}, "
        f"{UPDATES} updates per measurement, "
        f"median of {REPEATS} interleaved repetitions, updates per CPU-second"
    )
    median = {name: statistics.median(r) for name, r in rates.items()}
    for name, rate in median.items():
        each = ", ".join(f"{r:.0f}" for r in rates[name])
        print(f"{name:28s} {rate:8.1f} updates/s   (all: {each})")
    default = SACConfig().matmul_dtype
    ours = median["aa_viz, bfloat16 matmuls" if default == "bfloat16" else "aa_viz, float32"]
    print(f"default SACConfig (matmul_dtype={default}) against plain eager:")
    print(f"{ours / median['plain eager, float32']:.1f}x")


if __name__ == "__main__":
    main(sys.argv[1:])
