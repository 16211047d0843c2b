"""The Intelligent Driver Model (Treiber, Hennecke and Helbing 2000) as a pure, vectorised function
on numpy arrays or torch tensors, with the per-style parameter presets of the paper's baseline."""

from __future__ import annotations

from dataclasses import dataclass

from aa_viz.driving.physics import ops

GAP_FLOOR = 0.1
"""[m] the interaction term uses max(gap, GAP_FLOOR). At gap <= 0 (touching or overlapping, a
collision) IDM is undefined; we evaluate it at this small positive gap, which gives a very strong
but finite deceleration that keeps growing as the gap shrinks towards it. Our choice."""


@dataclass(frozen=True)
class IDMParams:
    """IDM parameters. Defaults: Treiber and Kesting's highway set (Traffic Flow Dynamics, 2013,
    Table 11.2), with the time gap of the "normal" style."""

    v0: float = 120.0 / 3.6
    """[m/s] desired speed; 120 km/h (Treiber and Kesting 2013, Table 11.2, highway)."""
    T: float = 1.5
    """[s] desired time gap; 1.5 s (Treiber and Kesting 2013; "normal" in Kesting et al. 2008)."""
    s0: float = 2.0
    """[m] minimum (jam) gap; 2 m (Treiber and Kesting 2013, Table 11.2)."""
    a: float = 1.0
    """[m/s^2] maximum acceleration; 1.0 (Treiber and Kesting 2013, Table 11.2)."""
    b: float = 1.5
    """[m/s^2] comfortable deceleration (positive); 1.5 (Treiber and Kesting 2013, Table 11.2)."""
    delta: float = 4.0
    """[-] acceleration exponent; 4 (Treiber, Hennecke and Helbing 2000)."""


# Style presets: the time gap each style aims for (paper Sec. III-A after Kesting et al. 2008:
# aggressive <= 1 s, normal about 1.5 s, conservative >= 1.8 s); the rest the highway set above.
IDM_PRESETS: dict[str, IDMParams] = {
    "aggressive": IDMParams(T=1.0),
    "normal": IDMParams(T=1.5),
    "conservative": IDMParams(T=1.8),
}

PARAM_NAMES = ("v0", "T", "s0", "a", "b")
"""The IDM parameters that calibration fits (delta stays at 4)."""


def idm_terms(ego_v, gap, rel_v, v0, T, s0, a, b, delta=4.0):
    """IDM acceleration [m/s^2] from arrays; parameters may be arrays that broadcast with the state
    (e.g. a population [P, 1] against rows [N]), which is how calibration evaluates many at once.

    a_IDM = a [1 - (v / v0)^delta - (s* / s)^2], s* = s0 + max(0, v T + v dv / (2 sqrt(a b))),
    with approach rate dv = -rel_v = ego_v - lead_v and s = max(gap, GAP_FLOOR)."""
    xp = ops(ego_v)
    dv = -rel_v
    s_star = s0 + xp.maximum(ego_v * T + ego_v * dv / (2.0 * (a * b) ** 0.5), ego_v * 0.0)
    s = xp.maximum(gap, gap * 0.0 + GAP_FLOOR)
    free = 1.0 - (xp.maximum(ego_v, ego_v * 0.0) / v0) ** delta
    return a * (free - (s_star / s) ** 2)


def idm_accel(ego_v, gap, rel_v, p: IDMParams = IDMParams()):
    """IDM acceleration [m/s^2] for ego speed [m/s], bumper gap [m] and rel_v = lead_v - ego_v [m/s]
    (numpy arrays or torch tensors of one shape). Not clipped: callers bound the action."""
    return idm_terms(ego_v, gap, rel_v, p.v0, p.T, p.s0, p.a, p.b, p.delta)
