"""Gipps' (1981) safe-distance car-following model as a pure, vectorised acceleration function on
numpy arrays or torch tensors: the further classical baseline beside IDM."""

from __future__ import annotations

from dataclasses import dataclass

from aa_viz.driving.physics import ops


@dataclass(frozen=True)
class GippsParams:
    """Gipps parameters; decelerations are positive magnitudes here (Gipps writes them negative)."""

    v0: float = 120.0 / 3.6
    """[m/s] desired speed V; 120 km/h, the highway value used for IDM (Treiber and Kesting
    2013)."""
    tau: float = 2.0 / 3.0
    """[s] reaction time; 2/3 s (Gipps 1981, Sec. 3)."""
    s0: float = 2.0
    """[m] standstill margin added to the leader's length in Gipps' effective size s_{n-1}; 2 m,
    the IDM jam gap (our choice; Gipps 1981 uses an effective size of 6.5 m including the
    length)."""
    a: float = 1.7
    """[m/s^2] maximum acceleration a_n; 1.7 (Gipps 1981, mean of N(1.7, 0.3^2))."""
    b: float = 3.4
    """[m/s^2] most severe braking the driver will undertake, |b_n| = 2 a_n (Gipps 1981)."""
    b_lead: float = 3.2
    """[m/s^2] the driver's estimate of the leader's braking, |b_hat| = max(3, (|b_n| + 3) / 2)
    (Gipps 1981, Sec. 3)."""


PARAM_NAMES = ("v0", "tau", "s0", "a", "b", "b_lead")
"""The Gipps parameters that calibration fits."""


def gipps_terms(ego_v, gap, rel_v, v0, tau, s0, a, b, b_lead):
    """Gipps acceleration [m/s^2] from arrays; parameters may broadcast (population [P, 1]).

    Gipps gives the speed after one reaction time tau as the smaller of the free-road speed
    v + 2.5 a tau (1 - v/V) sqrt(0.025 + v/V) and the safe speed
    -b tau + sqrt(b^2 tau^2 + b [2 (gap - s0) - v tau + v_lead^2 / b_lead])
    (decelerations positive). Our controllers act every dt = 0.08 s, so we return the constant
    acceleration that reaches that speed after tau, (v_Gipps - v) / tau, and re-evaluate it at
    every step (with tau = dt this is exactly discrete-time Gipps). When the radicand is negative
    (gap too short to stop safely) and whenever gap <= 0 (a collision, outside the model) it is
    taken as 0: the safe speed is -b tau and the model brakes at b + v / tau, more than b."""
    xp = ops(ego_v)
    zero = ego_v * 0.0
    v = xp.maximum(ego_v, zero)
    lead_v = xp.maximum(ego_v + rel_v, zero)
    ratio = v / v0
    v_free = v + 2.5 * a * tau * (1.0 - ratio) * xp.sqrt(xp.maximum(0.025 + ratio, zero))
    radicand = (b * tau) ** 2 + b * (2.0 * (gap - s0) - v * tau + lead_v**2 / b_lead)
    radicand = xp.where(gap <= 0, zero, xp.maximum(radicand, zero))
    v_safe = -b * tau + xp.sqrt(radicand)
    return (xp.minimum(v_free, v_safe) - v) / tau


def gipps_accel(ego_v, gap, rel_v, p: GippsParams = GippsParams()):
    """Gipps acceleration [m/s^2] for ego speed [m/s], bumper gap [m] and rel_v = lead_v - ego_v
    [m/s] (numpy arrays or torch tensors of one shape). Not clipped: callers bound the action."""
    return gipps_terms(ego_v, gap, rel_v, p.v0, p.tau, p.s0, p.a, p.b, p.b_lead)
