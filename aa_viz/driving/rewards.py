"""The C-DRL reward terms and cost (paper Sec. III-C, Eq. 5-11), as pure functions on numpy
arrays or torch tensors; used by the environment, the rollout tables and the reward figure."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from aa_viz.driving.physics import ops


@dataclass(frozen=True)
class RewardConfig:
    """Parameters of r = r_h + r_c and of the cost psi."""

    human_gain: float = 2.0
    """[s^2/m] the 2 inside F_h = tanh(-2 xi) (Eq. 10)."""
    comfort_top: float = 0.0
    """[-] 4PL upper asymptote: the comfort reward at zero jerk (Sec. III-C: maximum 0)."""
    comfort_bottom: float = -1.0
    """[-] 4PL lower asymptote: the comfort reward at large jerk (Sec. III-C: minimum -1)."""
    comfort_jerk_mid: float = 1.5
    """[m/s^3] 4PL inflection point c, where r_c is halfway (-0.5). The paper gives no values; we
    take half the largest jerk its action-change limit allows (0.24 m/s^2 per 0.08 s step =
    3 m/s^3), so that limit itself scores -0.8 and |jerk| < 1 m/s^3 (comfortable, Bosetti et al.
    2014) scores > -0.31."""
    comfort_slope: float = 2.0
    """[-] 4PL Hill slope b: 2 gives a flat top near zero jerk and a smooth fall. Our choice."""
    omega: float = 1.0
    """[s] safety headway; cost psi = 1 when headway < omega (Eq. 6; the paper writes
    I(theta > omega) but means a violation when closer than omega, Sec. IV-D)."""


def human_similarity(xi, cfg: RewardConfig = RewardConfig()):
    """r_h = 2 tanh(-gain * xi) + 1 (Eq. 9-11), xi = |a - a_pred| [m/s^2]; +1 at xi = 0, -> -1 as
    xi grows."""
    xp = ops(xi)
    return 2.0 * xp.tanh(-cfg.human_gain * xp.abs(xi)) + 1.0


def comfort(jerk, cfg: RewardConfig = RewardConfig()):
    """r_c = bottom + (top - bottom) / (1 + (|jerk| / c)^b): a 4PL of |jerk| [m/s^3] from 0 down
    to -1."""
    ratio = ops(jerk).abs(jerk) / cfg.comfort_jerk_mid
    return cfg.comfort_bottom + (cfg.comfort_top - cfg.comfort_bottom) / (
        1.0 + ratio**cfg.comfort_slope
    )


def cost(headway_s, cfg: RewardConfig = RewardConfig()):
    """psi = 1.0 where headway < omega, else 0.0 (Eq. 6, violation below omega)."""
    if isinstance(headway_s, torch.Tensor):
        return (headway_s < cfg.omega).to(headway_s.dtype)
    return (np.asarray(headway_s) < cfg.omega).astype(np.float64)
