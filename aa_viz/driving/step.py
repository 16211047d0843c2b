"""The one longitudinal step every controller drives by, in training, validation and evaluation:
action limits, Eq. 12 motion, the gap and headway it leads to, and collisions.

`aa_viz.driving.drive.drive` (every controller's closed loop) and the agents' environment
(`aa_viz.control.env`) both call `limit_action` and `advance`; nothing else moves an ego."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from aa_viz.config import EnvConfig
from aa_viz.driving import physics


def limit_action(
    action: torch.Tensor,
    prev_a: torch.Tensor,
    ego_v: torch.Tensor,
    cfg: EnvConfig,
    dt: float,
    delta_limit: float | None = None,
) -> torch.Tensor:
    """The acceleration [m/s^2] actually applied for `action`: clipped to [a_min, a_max], then to
    prev_a +- delta_limit [m/s^2 per step] when given (the agents' action-change limit, Sec.
    III-C), then raised where needed so that the speed stays >= 0 within the step of `dt` [s]
    (no reversing)."""
    a = action.to(ego_v.dtype).clamp(cfg.a_min, cfg.a_max)
    if delta_limit is not None:
        a = torch.minimum(torch.maximum(a, prev_a - delta_limit), prev_a + delta_limit)
    return torch.maximum(a, -ego_v / dt)


@dataclass(frozen=True)
class Advance:
    """The ego one step later: position [m], speed [m/s], gap [m] and headway [s] to the leader's
    position at that step, and whether it collided (gap <= 0)."""

    x: torch.Tensor
    v: torch.Tensor
    gap: torch.Tensor
    headway: torch.Tensor
    collided: torch.Tensor


def advance(
    x: torch.Tensor,
    v: torch.Tensor,
    a: torch.Tensor,
    lead_next: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    dt: float,
) -> Advance:
    """Move the ego by Eq. 12 with the applied acceleration `a` for `dt` [s]; `lead_next` is the
    leader's centre position [m], its length [m] and the ego's length [m] at the next step."""
    x, v = physics.motion_step(x, v, a, dt)
    v = v.clamp(min=0.0)  # rounding only: a >= -v / dt
    lead_x, lead_length, ego_length = lead_next
    gap = physics.gap(lead_x, x, lead_length, ego_length)
    return Advance(x, v, gap, physics.headway(gap, v), gap <= 0.0)
