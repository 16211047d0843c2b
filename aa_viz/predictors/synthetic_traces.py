"""Car-following traces driven by IDM with known per-style parameters behind a randomly varying
leader, as `tags` and `trace_styles` tables.

Ground truth for calibration checks, tests and benchmarks."""

from __future__ import annotations

import numpy as np
import polars as pl
import torch

from aa_viz.config import STYLES
from aa_viz.data.batches import TraceBatch
from aa_viz.driving.drive import drive
from aa_viz.predictors.idm import IDM_PRESETS, PARAM_NAMES, IDMParams, idm_terms

LENGTH = 4.5
"""[m] length of every synthetic vehicle."""


def _leader(
    n: int, steps: int, dt: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leader speed [m/s], acceleration [m/s^2] and position [m], [n, steps]: two random
    sinusoids."""
    t = np.arange(steps) * dt
    amp = rng.uniform(0.2, 0.8, (n, 2, 1))
    period = rng.uniform(8.0, 30.0, (n, 2, 1))
    phase = rng.uniform(0.0, 2 * np.pi, (n, 2, 1))
    acc = (amp * np.sin(2 * np.pi * t / period + phase)).sum(axis=1)
    v = np.maximum(rng.uniform(18.0, 30.0, (n, 1)) + np.cumsum(acc, axis=1) * dt, 1.0)
    acc = np.gradient(v, dt, axis=1)
    x = 100.0 + np.cumsum(v, axis=1) * dt
    return v, acc, x


def idm_tags(
    n_traces: int = 30,
    steps: int = 250,
    dt: float = 0.08,
    seed: int = 0,
    noise: float = 0.05,
    params: dict[str, IDMParams] | None = None,
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """(`tags`, `trace_styles`): trace i is driven by the IDM of style STYLES[i % 3] (IDM_PRESETS
    or `params`) from its equilibrium gap; the recorded ego_a carries Gaussian noise of sd `noise`
    [m/s^2]."""
    params = params or IDM_PRESETS
    rng = np.random.default_rng(seed)
    styles = [STYLES[i % 3] for i in range(n_traces)]
    p = {
        k: torch.tensor([getattr(params[s], k) for s in styles], dtype=torch.float64)
        for k in PARAM_NAMES
    }
    batch = _start_batch(*_leader(n_traces, steps, dt, rng), p)
    track = drive(batch, lambda s: idm_terms(s["ego_v"], s["gap"], s["rel_v"], **p), dt)
    ego_a = track["ego_a"] + noise * torch.from_numpy(rng.standard_normal((n_traces, steps)))
    cols = {
        **{k: track[k] for k in ("ego_x", "ego_v", "gap", "headway")},
        "ego_a": ego_a,
        **{k: batch.data[k] for k in ("lead_x", "lead_v", "lead_a")},
    }
    trace_styles = (
        pl.DataFrame(
            {"trace_id": list(batch.trace_ids), "n_steps": [steps] * n_traces, "label": styles}
        )
        .with_columns((pl.col("label") == s).cast(pl.Float64).alias(f"share_{s}") for s in STYLES)
        .select("trace_id", "n_steps", *[f"share_{s}" for s in STYLES], "label")
    )
    return _tags_frame(batch.trace_ids, styles, cols, dt), trace_styles


def _start_batch(
    lead_v: np.ndarray, lead_a: np.ndarray, lead_x: np.ndarray, p: dict[str, torch.Tensor]
) -> TraceBatch:
    """The leaders' traces [n_traces, steps], each follower at its IDM's equilibrium gap behind at
    the leader's first speed (ego_x, ego_v constant, ego_a 0: drive() writes them)."""
    n_traces, steps = lead_x.shape
    gap0 = p["s0"].numpy() + lead_v[:, 0] * p["T"].numpy()
    full = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))  # noqa: E731
    ego_x0 = lead_x[:, :1] - gap0[:, None] - LENGTH
    data = {
        "lead_x": full(lead_x),
        "lead_v": full(lead_v),
        "lead_a": full(lead_a),
        "lead_length": full(np.full_like(lead_x, LENGTH)),
        "ego_length": full(np.full_like(lead_x, LENGTH)),
        "ego_x": full(np.repeat(ego_x0, steps, 1)),
        "ego_v": full(lead_v[:, :1].repeat(steps, 1)),
        "ego_a": full(np.zeros_like(lead_x)),
        **{f"lead_{q}_lag{k}": full(np.full_like(lead_x, np.nan)) for q in "va" for k in (1, 2)},
    }
    ids = tuple(f"synthetic:{i:04d}" for i in range(n_traces))
    mask = torch.ones(n_traces, steps, dtype=torch.bool)
    return TraceBatch(ids, data, mask, torch.full((n_traces,), steps))


def _tags_frame(
    ids: tuple[str, ...], styles: list[str], cols: dict[str, torch.Tensor], dt: float
) -> pl.DataFrame:
    """The tags table (one row per trace and step) of the driven traces `cols` [n_traces,
    steps], each action tagged with its trace's style, with rel_v and the leader's lags."""
    n_traces, steps = cols["ego_x"].shape
    frame = pl.DataFrame(
        {
            "recording_id": "synthetic",
            "trace_id": np.repeat(ids, steps),
            "follower_id": np.repeat(np.arange(n_traces), steps),
            "leader_id": np.repeat(np.arange(n_traces) + 10_000, steps),
            "step": np.tile(np.arange(steps, dtype=np.int32), n_traces),
            "t": np.tile(np.arange(steps) * dt, n_traces),
            "ego_length": LENGTH,
            "lead_length": LENGTH,
            **{k: v.numpy().ravel() for k, v in cols.items()},
            "style": np.repeat(styles, steps),
        }
    )
    lag = lambda c, k: pl.col(c).shift(k).over("trace_id").alias(f"{c}_lag{k}")  # noqa: E731
    return frame.with_columns(
        (pl.col("lead_v") - pl.col("ego_v")).alias("rel_v"),
        lag("lead_a", 1),
        lag("lead_a", 2),
        lag("lead_v", 1),
        lag("lead_v", 2),
        pl.lit("car").alias("vehicle_class"),
        *[(pl.col("style") == s).alias(f"is_{s}") for s in STYLES],
        pl.lit("synthetic").alias("rule"),
    ).drop("style")
