"""The ROLLOUT table: a controller's closed-loop drive (or the recorded human drive) over all
traces of a batch, step by step with its jerk, reward terms and cost.

The drive itself is aa_viz.driving.drive.drive; the IDM, Gipps and DNN controllers are in
aa_viz.predictors.controllers."""

from __future__ import annotations

import numpy as np
import polars as pl
import torch

from aa_viz.config import EnvConfig
from aa_viz.data.batches import TraceBatch
from aa_viz.driving import rewards
from aa_viz.driving.drive import DEFAULT_ENV, TRACKED, Controller, drive, leader_features, predict
from data_adapters.schema import ROLLOUT

DEFAULT_REWARD = rewards.RewardConfig()


def _predicted(
    batch: TraceBatch, ego_v: torch.Tensor, hw: torch.Tensor, model: torch.nn.Module, env: EnvConfig
):
    """The DNN's prediction [m/s^2] at every (trace, step) of a rollout's states, [N, T]."""
    feats = {
        **leader_features(batch, slice(None)),
        "ego_v": ego_v,
        "headway": hw.clamp(max=env.headway_cap),
    }
    return predict(model, feats)


def rollout_frame(
    batch: TraceBatch,
    track: dict[str, torch.Tensor],
    controller: str,
    style: str,
    dt: float = 0.08,
    predictor: torch.nn.Module | None = None,
    env: EnvConfig = DEFAULT_ENV,
    reward: rewards.RewardConfig = DEFAULT_REWARD,
) -> pl.DataFrame:
    """The ROLLOUT table of tracked [N, T] tensors: jerk = (a_k - a_{k-1}) / dt with a_{-1} the
    recorded acceleration of step 0; r_h against `predictor` at the rollout's own states (null
    without one). Steps after a collision (track["alive"] False) are left out."""
    a = track["ego_a"]
    jerk = torch.diff(a, dim=1, prepend=batch["ego_a"][:, :1]) / dt
    columns = {
        **{name: track[name] for name in TRACKED},
        "jerk": jerk,
        "reward_comfort": rewards.comfort(jerk, reward),
        "cost": rewards.cost(track["headway"], reward),
        **{name: batch[name] for name in ("t", "lead_x", "lead_v", "lead_a")},
    }
    if predictor is not None:
        xi = a - _predicted(batch, track["ego_v"], track["headway"], predictor, env)
        columns["reward_human"] = rewards.human_similarity(xi, reward)
    mask = (batch.mask & track["alive"] if "alive" in track else batch.mask).numpy()
    rows, steps = np.nonzero(mask)
    frame = pl.DataFrame(
        {
            "trace_id": pl.Series(batch.trace_ids, dtype=pl.String).gather(rows),
            "controller": controller,
            "style": style,
            "step": steps.astype(np.int32),
            **{name: value.numpy()[mask] for name, value in columns.items()},
        }
    )
    return frame.with_columns(
        pl.lit(None, pl.Float64).alias(name)
        for name in ("reward_human", "lagrange")
        if name not in frame.columns
    ).select(pl.col(name).cast(dtype) for name, dtype in ROLLOUT.items())


def simulate(
    batch: TraceBatch,
    controller: Controller,
    dt: float = 0.08,
    style: str = "",
    name: str = "",
    predictor: torch.nn.Module | None = None,
    env: EnvConfig = DEFAULT_ENV,
    reward: rewards.RewardConfig = DEFAULT_REWARD,
    delta_limit: float | None = None,
) -> pl.DataFrame:
    """Closed loop of `controller` (called `name`) on all traces of `batch`, as a ROLLOUT table;
    `delta_limit` [m/s^2 per step] is the action-change limit of the agents (None: no limit)."""
    track = drive(batch, controller, dt, env, delta_limit=delta_limit)
    return rollout_frame(batch, track, name, style, dt, predictor, env, reward)


def human_rollout(
    batch: TraceBatch,
    style: str = "",
    dt: float = 0.08,
    predictor: torch.nn.Module | None = None,
    env: EnvConfig = DEFAULT_ENV,
    reward: rewards.RewardConfig = DEFAULT_REWARD,
) -> pl.DataFrame:
    """The recorded drive itself as controller "human", with rewards computed as for any
    controller."""
    track = {name: batch[name] for name in TRACKED}
    return rollout_frame(batch, track, "human", style, dt, predictor, env, reward)
