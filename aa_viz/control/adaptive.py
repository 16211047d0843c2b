"""The adaptive autopilot: it watches the driver (the recorded human of a trace) through the online
style identifier of aa_viz.styles.online, which sees only the driver's past, and drives with the
C-DRL agent of the identified style, switching agents when the identification changes.

A switch goes through the one step of aa_viz.driving.step like every action, so the action-change
limit (+-max_delta_a from the previous action, whichever agent chose it) holds across it; each
agent keeps the headway constraint it was trained for."""

from __future__ import annotations

import polars as pl
import torch

from aa_viz.config import STYLES
from aa_viz.data.batches import TraceBatch
from aa_viz.driving.drive import Controller

ADAPTIVE = "adaptive"
"""The adaptive controller's name in rollouts.parquet and eval_controllers.parquet."""


def identified_steps(identification: pl.DataFrame, batch: TraceBatch) -> torch.Tensor:
    """The identified style at every step of every trace of `batch` as indices into STYLES, long
    [N, T] in the batch's trace order; a padded step past a trace's end holds its last style.
    `identification` (aa_viz.styles.online.IDENTIFICATION) must cover every step of every trace."""
    order = pl.DataFrame({"trace_id": list(batch.trace_ids), "row": range(batch.n)})
    rows = (
        identification.join(order, on="trace_id")
        .sort("row", "step")
        .with_columns(
            position=pl.col("step").rank("ordinal").over("row").cast(pl.Int64) - 1,
            index=pl.col("style").replace_strict({s: i for i, s in enumerate(STYLES)}),
        )
    )
    dense = torch.full((batch.n, batch.steps), -1, dtype=torch.long)
    where = (torch.tensor(rows["row"].to_list()), torch.tensor(rows["position"].to_list()))
    dense[where] = torch.tensor(rows["index"].to_list(), dtype=torch.long)
    last = (batch.lengths - 1).unsqueeze(1)
    held = dense.gather(1, torch.minimum(torch.arange(batch.steps).unsqueeze(0), last))
    if bool((held < 0).any()):
        raise ValueError("the identification misses steps of the batch's traces")
    return held


def adaptive_controller(agents: dict[str, Controller], identified: torch.Tensor) -> Controller:
    """A controller that, at step k of trace i, applies agents[STYLES[identified[i, k]]]'s action
    (every agent acts on the same state; the chosen one's action is taken)."""

    def act(s: dict[str, torch.Tensor]) -> torch.Tensor:
        k = s["step"].long().clamp(max=identified.shape[1] - 1).reshape(-1, 1)
        choice = identified.gather(1, k).reshape(1, -1)
        actions = torch.stack([agents[style](s).reshape(-1) for style in STYLES])
        return actions.gather(0, choice).reshape(s["ego_v"].shape)

    return act


def switches(identification: pl.DataFrame) -> pl.DataFrame:
    """trace_id and style_switches: how often the identified style changes along each trace."""
    changed = pl.col("style") != pl.col("style").shift(1)
    return (
        identification.sort("trace_id", "step")
        .group_by("trace_id", maintain_order=True)
        .agg(style_switches=changed.fill_null(False).sum().cast(pl.Int64))
    )
