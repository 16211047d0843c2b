"""The SAC-Lagrangian agent: twin reward critics and a cost critic, a squashed-Gaussian actor,
automatic entropy tuning and the Lagrange multiplier, with the update of one mini-batch.

Paper Sec. III-C, Table III; Ha et al. 2020, Roy et al. 2021."""

from __future__ import annotations

import copy
import math

import torch

from aa_viz.config import EnvConfig, SACConfig
from aa_viz.control.env import action_bound, obs_scale
from aa_viz.control.lagrange import LagrangeMultiplier
from aa_viz.control.networks import Actor, CriticEnsemble
from aa_viz.errors import OptionError


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with one fused kernel per step over all of an optimiser's tensors."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def cost_target(
    cost: torch.Tensor, q_next: torch.Tensor, terminated: torch.Tensor, gamma: float
) -> torch.Tensor:
    """y_c = c + gamma (1 - d) Q_c'(s', a') + gamma d / (1 - gamma): a terminal transition (a
    collision) leads to an absorbing violation, cost 1 at every later step."""
    return cost + gamma * (1.0 - terminated) * q_next + gamma / (1.0 - gamma) * terminated


class SACLagrangian:
    """Actor, critics (+ targets), temperature and Lagrange multiplier, with the update of one
    mini-batch.

    Losses, with lambda the normalised multiplier and alpha the temperature:
      critics: (Q_r1,2(s, a) - y_r)^2 + (Q_c(s, a) - y_c)^2,
               y_r = r + gamma (1 - d) (min Q_r1,2'(s', a') - alpha log pi(a'|s')),
               y_c = c + gamma (1 - d) Q_c'(s', a') + gamma d / (1 - gamma),  a' ~ pi(.|s');
      actor:   alpha log pi(a|s) - (1 - lambda) min Q_r1,2(s, a) + lambda Q_c(s, a),  a ~ pi(.|s),
               on the critics after their step;
      alpha:   -log alpha (log pi(a|s) + target_entropy)  (Haarnoja et al. 2018), unless
               SACConfig.tune_alpha is off (alpha fixed at initial_alpha).
    Autograd differentiates them (tests/test_sac_backward.py checks every applied gradient).
    The only terminal transitions (d = 1) are collisions, and y_c treats one as an absorbing
    violation (cost 1 every step after it, gamma / (1 - gamma) discounted): ended with cost 1 only,
    a crash costs less than driving on below omega, and agents on traces that start too close
    learnt to crash.
    `constrained=False` is Ego_DRL: lambda fixed at 0. Networks, temperature and updates live
    on `device` (lambda on the CPU); `act` takes states on any device."""

    def __init__(
        self,
        cfg: SACConfig = SACConfig(),
        env_cfg: EnvConfig = EnvConfig(),
        constrained: bool = True,
        device: torch.device | str = "cpu",
    ):
        self.cfg, self.env_cfg, self.constrained = cfg, env_cfg, constrained
        self.device = torch.device(device)
        if env_cfg.a_min != -env_cfg.a_max:
            raise OptionError(
                f"--a-min {env_cfg.a_min} / --a-max {env_cfg.a_max}",
                "the agent's tanh-squashed actions need a symmetric range",
                "give a_min = -a_max",
            )
        self.a_bound = action_bound(env_cfg)  # [m/s^2]
        self.obs_scale = torch.tensor(obs_scale(env_cfg), dtype=torch.float32, device=self.device)
        n_obs = len(self.obs_scale)
        self.actor = Actor(n_obs, cfg.actor_hidden, self.a_bound).to(self.device)
        self.critics = CriticEnsemble(n_obs + 1, cfg.critic_hidden).to(self.device)
        self.targets = copy.deepcopy(self.critics).requires_grad_(False)
        self.log_alpha = torch.tensor(
            math.log(cfg.initial_alpha), requires_grad=True, device=self.device
        )
        self.lagrange = LagrangeMultiplier(
            cfg.initial_lambda, cfg.lambda_lr, cfg.cost_threshold, fixed=not constrained
        )
        # The temperature shares the actor's Adam (same lr; its loss has no gradient in the actor).
        self.log_alpha.requires_grad_(cfg.tune_alpha)
        self.actor_params = [*self.actor.parameters(), *([self.log_alpha] * cfg.tune_alpha)]
        self.actor_opt = adam(self.actor_params, cfg.lr)
        self.critic_opt = adam(self.critics.parameters(), cfg.lr)
        self.critic_params, self.target_params = (
            list(self.critics.parameters()),
            list(self.targets.parameters()),
        )

    def matmul_precision(self) -> torch.autocast:
        """Forward passes' matmuls in SACConfig.matmul_dtype (weights, losses and Adam stay
        float32)."""
        return torch.autocast(
            self.device.type, dtype=torch.bfloat16, enabled=self.cfg.matmul_dtype == "bfloat16"
        )

    def scale(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.to(torch.float32) / self.obs_scale

    def critic_input(self, obs_n: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.cat([obs_n, (action / self.a_bound).unsqueeze(-1)], dim=-1)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Accelerations [N] (float64, m/s^2, on the device of `obs`) for states obs [N, S]
        (aa_viz.control.env.obs_names)."""
        obs_n = self.scale(obs.to(self.device))
        action = self.actor.greedy(obs_n) if deterministic else self.actor.sample(obs_n)[0]
        return action.to(obs.device, torch.float64)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One gradient step of critics, actor and temperature on a mini-batch; soft target
        update. Returns the critic and actor losses whose gradients were applied, and alpha."""
        cfg, lam = self.cfg, self.lagrange.value.to(self.device, torch.float32)
        obs_n, next_n = self.scale(batch["obs"]), self.scale(batch["next_obs"])
        alpha = self.log_alpha.detach().exp()
        with self.matmul_precision():
            with torch.no_grad():
                next_action, next_log_prob = self.actor.sample(next_n)
                q_next = self.targets(self.critic_input(next_n, next_action))
                live = cfg.gamma * (1.0 - batch["terminated"])
                y_r = batch["reward"] + live * (
                    torch.minimum(q_next[0], q_next[1]) - alpha * next_log_prob
                )
                y_c = cost_target(batch["cost"], q_next[2], batch["terminated"], cfg.gamma)
            # Sum over Q_r1, Q_r2 (on y_r) and Q_c (on y_c) of the mean squared TD error.
            q = self.critics(self.critic_input(obs_n, batch["action"]))
            critic_loss = (q - torch.stack([y_r, y_r, y_c])).square().mean(dim=1).sum()
            self.critic_opt.zero_grad()
            critic_loss.backward()
            self.critic_opt.step()

            action, log_prob = self.actor.sample(obs_n)
            q_pi = self.critics(self.critic_input(obs_n, action))
            actor_loss = (
                alpha * log_prob - (1.0 - lam) * torch.minimum(q_pi[0], q_pi[1]) + lam * q_pi[2]
            ).mean()
            loss = actor_loss
            if cfg.tune_alpha:
                loss = loss - (self.log_alpha * (log_prob.detach() + cfg.target_entropy)).mean()
            self.actor_opt.zero_grad()
            loss.backward(inputs=self.actor_params)  # critics frozen
            self.actor_opt.step()

        # Soft target update: theta' <- (1 - tau) theta' + tau theta.
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self.critic_params, cfg.tau)
        return {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "alpha": alpha,
        }

    def state_dict(self) -> dict:
        """Everything an exact resume needs (networks, targets, optimisers, temperature,
        multiplier)."""
        return {
            "actor": self.actor.state_dict(),
            "critics": self.critics.state_dict(),
            "targets": self.targets.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "lagrange": self.lagrange.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critics.load_state_dict(state["critics"])
        self.targets.load_state_dict(state["targets"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.lagrange.load_state_dict(state["lagrange"])
