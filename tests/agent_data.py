"""Hand-made car-following traces and a closed-form stand-in for a style's DNN regressor, shared by
the environment, SAC and agent-training tests (no trained model or dataset needed)."""

from __future__ import annotations

import numpy as np
import polars as pl
import torch
from torch import nn

from aa_viz.predictors.regressor import FEATURES

LENGTH = 4.5  # [m] every vehicle


def following(
    n_traces: int = 4,
    steps: int = 60,
    dt: float = 0.08,
    headway0: float = 1.5,
    seed: int = 0,
    lead_speed: float = 20.0,
) -> pl.DataFrame:
    """A `following` table: leaders at about `lead_speed` [m/s] with a gentle sinusoidal
    acceleration, each human ego at 20 m/s starting `headway0` [s] behind (trace i has
    steps - 5 i samples: unequal lengths)."""
    rng = np.random.default_rng(seed)
    rows = pl.DataFrame(
        {"i": np.repeat(np.arange(n_traces), steps), "step": np.tile(np.arange(steps), n_traces)}
    )
    rows = rows.filter(pl.col("step") < steps - 5 * pl.col("i"))
    amps = pl.DataFrame({"i": np.arange(n_traces), "amp": rng.uniform(0.2, 0.6, n_traces)})
    t = pl.col("step") * dt
    lead_a = pl.col("amp") * (t * 0.8 + pl.col("i")).sin()
    lead_v = lead_speed - pl.col("amp") / 0.8 * (t * 0.8 + pl.col("i")).cos()
    frame = rows.join(amps, on="i")
    frame = frame.with_columns(
        t=t, lead_a=lead_a, lead_v=lead_v, ego_v=pl.lit(20.0), ego_a=pl.lit(0.0)
    )
    frame = frame.with_columns(
        lead_x=(pl.col("lead_v") * dt).cum_sum().over("i") + 20.0 * headway0 + LENGTH,
        ego_x=pl.col("step") * dt * 20.0 + dt * 20.0,
    )
    frame = frame.with_columns(
        trace_id=pl.format("toy:{}", pl.col("i")),
        recording_id=pl.lit("toy"),
        follower_id=pl.col("i") + 100,
        leader_id=pl.col("i") + 200,
        step=pl.col("step").cast(pl.Int32),
        ego_length=pl.lit(LENGTH),
        lead_length=pl.lit(LENGTH),
        vehicle_class=pl.lit("car"),
    ).drop("i", "amp")
    return with_following_columns(frame)


def with_following_columns(frame: pl.DataFrame) -> pl.DataFrame:
    """`frame` with what follows from its positions and speeds: gap, headway, relative speed and
    the leader's lags per trace."""
    frame = frame.with_columns(gap=pl.col("lead_x") - pl.col("ego_x") - LENGTH)
    return frame.with_columns(
        headway=pl.col("gap") / pl.col("ego_v"),
        rel_v=pl.col("lead_v") - pl.col("ego_v"),
        lead_a_lag1=pl.col("lead_a").shift(1).over("trace_id"),
        lead_a_lag2=pl.col("lead_a").shift(2).over("trace_id"),
        lead_v_lag1=pl.col("lead_v").shift(1).over("trace_id"),
        lead_v_lag2=pl.col("lead_v").shift(2).over("trace_id"),
    )


class HeadwaySeeker(nn.Module):
    """Stand-in regressor: a = gain_h (headway - target) + gain_v (lead_v - ego_v), clipped to
    +-3 m/s^2, from raw [N, 8] FEATURES like aa_viz.predictors.regressor.Regressor."""

    def __init__(
        self, target_headway: float = 1.5, gain_h: float = 1.0, gain_v: float = 0.5
    ) -> None:
        super().__init__()
        self.target, self.gain_h, self.gain_v = target_headway, gain_h, gain_v
        self.index = {name: i for i, name in enumerate(FEATURES)}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        headway, lead_v, ego_v = (x[:, self.index[name]] for name in ("headway", "lead_v", "ego_v"))
        a = self.gain_h * (headway - self.target) + self.gain_v * (lead_v - ego_v)
        return a.clamp(-3.0, 3.0)
