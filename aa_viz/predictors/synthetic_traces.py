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
    lead_v, lead_a, lead_x = _leader(n_traces, steps, dt, rng)
    p = {
        k: torch.tensor([getattr(params[s], k) for s in styles], dtype=torch.float64)
        for k in PARAM_NAMES
    }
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
    batch = TraceBatch(
        ids, data, torch.ones(n_traces, steps, dtype=torch.bool), torch.full((n_traces,), steps)
    )
    track = drive(batch, lambda s: idm_terms(s["ego_v"], s["gap"], s["rel_v"], **p), dt)
    cols = {
        "ego_x": track["ego_x"],
        "ego_v": track["ego_v"],
        "gap": track["gap"],
        "headway": track["headway"],
        "ego_a": track["ego_a"] + noise * torch.from_numpy(rng.standard_normal((n_traces, steps))),
        "lead_x": data["lead_x"],
        "lead_v": data["lead_v"],
        "lead_a": data["lead_a"],
    }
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
    tags = frame.with_columns(
        (pl.col("lead_v") - pl.col("ego_v")).alias("rel_v"),
        lag("lead_a", 1),
        lag("lead_a", 2),
        lag("lead_v", 1),
        lag("lead_v", 2),
        pl.lit("car").alias("vehicle_class"),
        *[(pl.col("style") == s).alias(f"is_{s}") for s in STYLES],
        pl.lit("synthetic").alias("rule"),
    ).drop("style")
    trace_styles = (
        pl.DataFrame({"trace_id": list(ids), "n_steps": [steps] * n_traces, "label": styles})
        .with_columns((pl.col("label") == s).cast(pl.Float64).alias(f"share_{s}") for s in STYLES)
        .select("trace_id", "n_steps", *[f"share_{s}" for s in STYLES], "label")
    )
    return tags, trace_styles
