"""The agents' safety layer (EnvConfig.safety_layer; a safety layer on the actions, Dalal et al.
2018): every acceleration an agent commands is lowered to the largest one from which braking as
fast as the action-change limit allows, then at a_min to a standstill, keeps the headway at or
above omega + CLOSE_CALL_MARGIN all the way, the leader braking as it does until it stops (or
holding its speed), and keeps COLLISION_GAP to a leader braking at a_min from now."""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import torch

from aa_viz.config import EnvConfig
from aa_viz.driving.physics import MIN_SPEED_FOR_HEADWAY, headway
from aa_viz.predictors.shield import CLOSE_CALL_MARGIN

LAYER_HORIZON_S = 16.0
"""[s] how far ahead safety_layer_bound looks: long enough to turn a_max into a_min at the
paper's change limit (8 m/s^2 at 0.24 m/s^2 per 0.08 s step: 2.7 s) and then to brake from
50 m/s to a standstill at its a_min of -4 m/s^2 (12.5 s). Our choice."""
RULE = 2
"""The layer's rule, recorded with the studies that train with it: 1 looked 2 s ahead, the leader
keeping its acceleration (braking) or its speed; 2 plans to a standstill, the leader braking until
it stands still, and keeps COLLISION_GAP to a leader braking at a_min."""


def written_rule(layer: bool, written: int | None) -> int | None:
    """The rule an agent trained with, from what its file wrote (a cell's cell.json, a checkpoint's
    settings, a study record): None without the layer (`layer` False); else `written`, or 1 where
    the file is from before the rule was written."""
    if not layer:
        return None
    return 1 if written is None else written


COLLISION_GAP = 1.0
"""[m] the gap safety_layer_bound keeps to a leader braking as hard as the ego can, down to a
standstill: room for the leader's recorded-position noise (0.1 m a step, CLOSE_CALL_MARGIN) many
times over, well under the 2 m humans keep at a standstill (IDM's s0). Our choice."""


def safety_layer_bound(s: dict[str, torch.Tensor], cfg: EnvConfig) -> torch.Tensor:
    """[m/s^2] the safety layer's largest acceleration in the controller state `s` (`gap`,
    `ego_v`, `rel_v`, `lead_a`; [N]): the largest a from which the braking plan a, a - rate,
    a - 2 rate, ..., then a_min (rate = max_delta_a) to a standstill

    - keeps the headway the metrics measure, gap / max(v, MIN_SPEED_FOR_HEADWAY), at
      kept = omega + CLOSE_CALL_MARGIN or more (the barrier gap - kept (v + MIN_SPEED_FOR_HEADWAY)
      at or above 0) while the leader brakes at its acceleration until it stands still when that
      is negative, and holds its speed otherwise, and
    - keeps COLLISION_GAP to a leader that brakes as hard as the ego can, a_min (or harder, as it
      does), from now until it stands still: no collision whatever the leader does within the
      ego's own limits.

    Where a barrier is below 0 now (a trace that starts too close, or a leader that braked harder
    than either model), its floor is where it is: no lower than now, the recovery is the
    controller's; the headway's floor is 0 wherever the headway is at or above omega (inside the
    margin the layer brakes until the level is regained). Where even a_min throughout cannot hold
    a floor, the bound is below a_min (brake as hard as the car can)."""
    kept = cfg.omega + CLOSE_CALL_MARGIN
    gap, v = s["gap"], s["ego_v"]
    observed = s["lead_a"].clamp(max=0.0)
    headway_kept = headway(gap, v) >= cfg.omega
    keeps_headway = braking_bound(
        s, cfg, observed, kept, kept * MIN_SPEED_FOR_HEADWAY, headway_kept
    )
    hardest = observed.clamp(max=cfg.a_min)
    # a kept headway of dt / 2 covers the last step to a standstill, which moves the ego up to
    # v dt / 2 where the plan has it reverse (the headway tier's kept > dt / 2 covers it there)
    last_step = 0.5 * cfg.dt
    no_collision = braking_bound(s, cfg, hardest, last_step, COLLISION_GAP, gap >= COLLISION_GAP)
    return torch.minimum(keeps_headway, no_collision)


def braking_bound(
    s: dict[str, torch.Tensor],
    cfg: EnvConfig,
    lead_brake: torch.Tensor,
    kept_headway: float,
    kept_gap: float,
    at_level: torch.Tensor,
) -> torch.Tensor:
    """[m/s^2] the largest first acceleration a of the braking plan (safety_layer_bound) that
    keeps the barrier h = gap - kept_headway v - kept_gap at or above its floor at every step
    until the ego stands still (LAYER_HORIZON_S at most), the leader braking at `lead_brake`
    [m/s^2, <= 0; N] until it stands still. The floor is 0 where `at_level` [N] and min(h, 0)
    elsewhere. At most the top of the plan's last segment, at or above a_max.

    A larger a lowers every step's barrier and raises every step's speed, so the actions that hold
    the floor are those below the bound. Between the breakpoints a_min + m rate the steps the plan
    clips at a_min stay the same, so each step's barrier and speed are linear in a there: in a
    segment a step holds where a is below its barrier's crossing of the floor, or below where the
    ego has stopped by then. The segments that hold at their start are the first ones; a binary
    search finds the last, and the bound is where it stops holding (or its top)."""
    gap, v = s["gap"].unsqueeze(-1), s["ego_v"].unsqueeze(-1)  # [N, 1]
    plan = _braking_plan(
        cfg.dt, cfg.max_delta_a, cfg.a_min, cfg.a_max, kept_headway, gap.dtype, gap.device
    )
    plan = plan.first(steps_to_stop(float(v.max()) if v.numel() else 0.0, cfg, len(plan.t)))
    lead_v = (v + s["rel_v"].unsqueeze(-1)).clamp(min=0.0)
    brake = lead_brake.unsqueeze(-1)
    braking = torch.where(brake < 0.0, lead_v / -brake, math.inf)  # [s] to its standstill
    lead_t = torch.minimum(plan.t, braking)  # [N, J]: the leader's time on the move
    lead_travel = lead_v * lead_t + 0.5 * brake * lead_t * lead_t
    h = gap - kept_headway * v - kept_gap
    floor = torch.where(at_level.unsqueeze(-1), 0.0, h.clamp(max=0.0))
    room = h - floor + lead_travel - v * plan.t  # [N, J]: the barrier's fall each step may take

    def allowed(segment: torch.Tensor) -> torch.Tensor:
        """[m/s^2] the largest a that holds at every step under each state's `segment` [N]."""
        holds_below = (room - plan.h_rest[segment]) / plan.h_slope[segment]
        stopped_below = -(v + plan.v_rest[segment]) / plan.v_slope[segment]
        return torch.maximum(holds_below, stopped_below).amin(dim=-1)

    first = torch.zeros(gap.shape[0], dtype=torch.long, device=gap.device)
    at_a_min = allowed(first)
    low, high = first, torch.full_like(first, len(plan.starts) - 1)  # the last holding one
    for _ in range(plan.search_steps):
        mid = (low + high + 1) // 2
        holds = allowed(mid) >= plan.starts[mid]
        low, high = torch.where(holds, mid, low), torch.where(holds, high, mid - 1)
    top = torch.minimum(allowed(low), plan.ends[low])
    return torch.where(at_a_min >= plan.starts[0], top, at_a_min)


def steps_to_stop(v_max: float, cfg: EnvConfig, steps: int) -> int:
    """The steps of the braking plan after which an ego at `v_max` [m/s] or slower stands still
    whatever its first acceleration (`steps` at most; all of them without braking, a_min >= 0):
    the plan reaches a_min within its segments' count of steps plus one, its accelerations above 0
    adding at most what a ramp from a_max + rate down to 0 adds, and from there a_min takes
    |a_min| dt a step off the speed. The steps after are ones the bound does not check."""
    if cfg.a_min >= 0.0:
        return steps
    rate, top = cfg.max_delta_a, max(cfg.a_max, 0.0) + cfg.max_delta_a
    ramp = math.ceil((cfg.a_max - cfg.a_min) / rate) + 1
    gained = top * (top / rate + 1.0) / 2.0 * cfg.dt  # [m/s]
    return min(steps, ramp + math.ceil((v_max + gained) / (-cfg.a_min * cfg.dt)) + 1)


class BrakingPlan(NamedTuple):
    """safety_layer_bound's constants over the plan's segments s (the first acceleration a from
    a_min + s rate to a_min + (s + 1) rate: steps i <= s at a - i rate, the later ones at a_min)
    and the steps ahead j = 1 .. J (last axis): the ego's speed at step j is
    v + v_slope a + v_rest, its travel v t + x_slope a + x_rest, its barrier's fall from now
    h_slope a + h_rest (travel beyond v t plus kept_headway times the speed's change)."""

    t: torch.Tensor  # [s] j dt, [J]
    starts: torch.Tensor  # [m/s^2] a_min + s rate, [S]
    ends: torch.Tensor  # [m/s^2] a_min + (s + 1) rate, [S]
    v_slope: torch.Tensor  # [s] [S, J]
    v_rest: torch.Tensor  # [m/s] [S, J]
    h_slope: torch.Tensor  # [s^2] [S, J]
    h_rest: torch.Tensor  # [m] [S, J]
    search_steps: int  # halvings that find the last holding segment: ceil(log2 S)

    def first(self, steps: int) -> BrakingPlan:
        """The plan's first `steps` steps ahead."""
        return self._replace(
            t=self.t[:steps],
            **{
                name: getattr(self, name)[:, :steps]
                for name in ("v_slope", "v_rest", "h_slope", "h_rest")
            },
        )


@functools.lru_cache(maxsize=8)
def _braking_plan(
    dt: float,
    rate: float,
    a_min: float,
    a_max: float,
    kept_headway: float,
    dtype: torch.dtype,
    device: torch.device,
) -> BrakingPlan:
    """safety_layer_bound's constants, computed once per configuration. Step i's acceleration
    moves the ego (j - i - 1/2) dt^2 by step j > i and changes its speed by dt."""
    steps = math.ceil(LAYER_HORIZON_S / dt - 1e-9)
    segments = max(1, math.ceil((a_max - a_min) / rate - 1e-9))
    j = torch.arange(1, steps + 1, dtype=dtype, device=device)
    i = torch.arange(steps, dtype=dtype, device=device)
    seg = torch.arange(segments, dtype=dtype, device=device)
    before = (i < j.unsqueeze(-1)).to(dtype)  # [J, I]: step i comes before step j
    moves = (j.unsqueeze(-1) - i - 0.5) * dt * dt * before  # [J, I]
    free = (i <= seg.unsqueeze(-1)).to(dtype).unsqueeze(-2)  # [S, 1, I]: a - i rate, not a_min
    rest = free * (-i * rate) + (1.0 - free) * a_min  # [S, 1, I]: step i's a beyond the slope
    v_slope, v_rest = (free * before * dt).sum(-1), (rest * before * dt).sum(-1)
    x_slope, x_rest = (free * moves).sum(-1), (rest * moves).sum(-1)
    starts = a_min + seg * rate
    return BrakingPlan(
        t=j * dt,
        starts=starts,
        ends=starts + rate,
        v_slope=v_slope,
        v_rest=v_rest,
        h_slope=x_slope + kept_headway * v_slope,
        h_rest=x_rest + kept_headway * v_rest,
        search_steps=math.ceil(math.log2(segments)),
    )
