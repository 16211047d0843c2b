"""The paper's linear motion model (Eq. 12) and the gap and headway (Eq. 1-2) of an ego behind
its leader, on numpy arrays, torch tensors or floats.

Shared by the closed-loop drives (aa_viz.driving.drive) and the RL environment."""

from __future__ import annotations

from types import ModuleType
from typing import TypeVar

import numpy as np
import torch

Array = TypeVar("Array", np.ndarray, torch.Tensor, float)

MIN_SPEED_FOR_HEADWAY = 0.1
"""[m/s] headway = gap / max(v, this), so a stopped ego has a large but finite headway.
Our choice."""


def ops(x) -> ModuleType:
    """The array library that computes on `x`: torch for a tensor, numpy for anything else."""
    return torch if isinstance(x, torch.Tensor) else np


def motion_step(x: Array, v: Array, a: Array, dt: float) -> tuple[Array, Array]:
    """Eq. 12: v(t+dt) = v + a dt; x(t+dt) = x + v dt + a dt^2 / 2. Units m, m/s, m/s^2, s.

    Speed is not clipped here: callers that forbid reversing clip v at 0 and say so."""
    return x + v * dt + 0.5 * a * dt * dt, v + a * dt


def gap(lead_x: Array, ego_x: Array, lead_length: Array, ego_length: Array) -> Array:
    """[m] bumper-to-bumper distance between centre positions x (m) of vehicles of the given
    lengths."""
    return lead_x - ego_x - 0.5 * (lead_length + ego_length)


def headway(gap_m: Array, ego_v: Array) -> Array:
    """[s] time headway theta = gap / ego_v (Eq. 1), with ego_v floored at MIN_SPEED_FOR_HEADWAY."""
    if isinstance(ego_v, torch.Tensor):
        return gap_m / torch.clamp(ego_v, min=MIN_SPEED_FOR_HEADWAY)
    return gap_m / np.maximum(ego_v, MIN_SPEED_FOR_HEADWAY)
