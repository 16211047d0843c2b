"""The SAC-Lagrangian networks: a squashed-Gaussian actor (128-256-128, Table III) and an ensemble
of two reward critics and one cost critic (two layers of 128, Table III).

Each has its backward pass written out by hand (checked against autograd by the tests)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
"""Bounds of the actor's log standard deviation (CleanRL's SAC, after Haarnoja et al. 2018)."""

N_CRITICS = 3
"""Critic ensemble members: 0 and 1 are the twin reward critics, 2 is the cost critic."""


def mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    """Linear layers of `sizes` with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def relu_grad(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """The gradient through a ReLU from its output `out`: grad where out > 0, else 0 (autograd's own
    kernel, cheaper than a `where` on a boolean mask)."""
    return torch.ops.aten.threshold_backward(grad, out, 0)


@dataclass
class Sample:
    """A reparameterised draw of the actor with what its backward needs (all [B] tensors)."""

    action: torch.Tensor
    log_prob: torch.Tensor
    squashed: torch.Tensor
    jacobian: torch.Tensor
    std: torch.Tensor
    eps: torch.Tensor
    tanh_log_std: torch.Tensor
    inputs: list[torch.Tensor]

    def rows(self, index: slice) -> Sample:
        """The same draw restricted to the rows `index`."""
        fields = {k: v[index] for k, v in vars(self).items() if k != "inputs"}
        return Sample(**fields, inputs=[x[..., index, :] for x in self.inputs])


class Actor(nn.Module):
    """pi(a | s): a Gaussian in pre-squash space, squashed by tanh and scaled to
    [-a_bound, a_bound]."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], a_bound: float) -> None:
        super().__init__()
        self.trunk = mlp((obs_dim, *hidden))
        self.trunk.append(nn.ReLU())
        self.head = nn.Linear(hidden[-1], 2)
        self.a_bound = a_bound

    def linears(self) -> list[nn.Linear]:
        return [*(m for m in self.trunk if isinstance(m, nn.Linear)), self.head]

    def head_output(self, obs: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The head's [B, 2] (mean, raw log std) and the input of every linear layer (for
        `backward`)."""
        linears, inputs, h = self.linears(), [], obs
        for i, layer in enumerate(linears):
            inputs.append(h)
            h = torch.addmm(layer.bias, h, layer.weight.t())
            if i < len(linears) - 1:
                h = h.relu_()
        return h.float(), inputs  # float32 also under autocast

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log std [B] of the pre-squash Gaussian (log std squashed into its bounds)."""
        mean, raw = self.head_output(obs)[0].unbind(-1)
        return mean, LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw) + 1.0)

    def draw(self, obs: torch.Tensor) -> Sample:
        """a = a_bound tanh(u), u = mean + std eps, and log pi(a|s) by the change of variables."""
        out, inputs = self.head_output(obs)
        mean, raw = out.unbind(-1)
        tanh_log_std = torch.tanh(raw)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (tanh_log_std + 1.0)
        std, eps = log_std.exp(), torch.randn_like(mean)  # (u - mean) / std is eps itself
        squashed = torch.tanh(mean + std * eps)
        jacobian = self.a_bound * (1 - squashed.square())  # da/du
        log_normal = -0.5 * eps.square() - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = log_normal - torch.log(jacobian + 1e-6)
        return Sample(
            self.a_bound * squashed, log_prob, squashed, jacobian, std, eps, tanh_log_std, inputs
        )

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action [B] in [-a_bound, a_bound] [m/s^2] and its log-probability
        [B]."""
        s = self.draw(obs)
        return s.action, s.log_prob

    def greedy(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action a_bound * tanh(mean) [B], used for evaluation and inference."""
        return self.a_bound * torch.tanh(self(obs)[0])

    def backward(self, s: Sample, grad_action: torch.Tensor, grad_log_prob: torch.Tensor) -> None:
        """Set .grad of every parameter to d/dtheta sum(grad_action * a + grad_log_prob * log pi),
        eps fixed."""
        # d a / du = jacobian;
        # d log pi / du = -d log(jacobian + 1e-6) / du = 2 s jacobian / (jacobian + 1e-6)
        grad_u = grad_action * s.jacobian + grad_log_prob * 2 * s.squashed * s.jacobian / (
            s.jacobian + 1e-6
        )
        # u = mean + std eps: d u / d log std = std eps; log pi also holds -log std directly.
        grad_log_std = grad_u * s.std * s.eps - grad_log_prob
        grad_raw = grad_log_std * 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (1 - s.tanh_log_std.square())
        grad = torch.stack([grad_u, grad_raw], dim=-1)
        linears = self.linears()
        for i in reversed(range(len(linears))):
            layer, x = linears[i], s.inputs[i]
            layer.weight.grad = (grad.t() @ x).float()
            layer.bias.grad = grad.sum(0).float()
            if i > 0:
                grad = relu_grad(grad @ layer.weight, x)  # x is the previous ReLU's output


class CriticEnsemble(nn.Module):
    """K independent MLPs Q_k(s, a), stored as [K, in, out] weights: one batched matmul per
    layer."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], k: int = N_CRITICS) -> None:
        super().__init__()
        sizes = (in_dim, *hidden, 1)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for n_in, n_out in itertools.pairwise(sizes):
            bound = 1.0 / math.sqrt(n_in)  # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(torch.empty(k, n_in, n_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(k, 1, n_out).uniform_(-bound, bound)))
        self.k = k

    def values(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Q values [K, B] of inputs x [B, in] and the input of every layer (for `backward`)."""
        h, inputs, last = x.unsqueeze(0).expand(self.k, -1, -1), [], len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            inputs.append(h)
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = h.relu_()
        return h.squeeze(-1).float(), inputs  # float32 also under autocast

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Q values [K, B] of inputs x [B, in]."""
        return self.values(x)[0]

    def backward(
        self, grad_q: torch.Tensor, inputs: list[torch.Tensor], weights: bool
    ) -> torch.Tensor | None:
        """Of sum(grad_q * Q): with `weights`, set .grad of every parameter (returns None);
        without, return the gradient [B, in] with respect to the input x (the actor loss's path to
        the action)."""
        grad = grad_q.unsqueeze(-1)
        for i in reversed(range(len(self.weights))):
            w, x = self.weights[i], inputs[i]
            if weights:
                w.grad = torch.bmm(x.transpose(1, 2), grad).float()
                self.biases[i].grad = grad.sum(1, keepdim=True).float()
            if i == 0:
                return None if weights else torch.bmm(grad, w.transpose(1, 2)).sum(0).float()
            # x is the previous ReLU's output
            grad = relu_grad(torch.bmm(grad, w.transpose(1, 2)), x)
        return None
