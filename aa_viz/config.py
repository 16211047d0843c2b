"""Frozen configuration dataclasses with the paper's values as defaults. Every field documents its
unit and its source (equation, table or section of Selvaraj et al. 2024, or the cited work)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from aa_viz.errors import OptionError

STYLES = ("aggressive", "normal", "conservative")
Profile = Literal["quick", "paper"]


@dataclass(frozen=True)
class FollowingConfig:
    """Car-following trace extraction (paper Sec. IV-A)."""

    dt: float = 0.08
    """[s] analysis step; the paper's sampling interval Delta t = 80 ms (Sec. III-C, IV-A)."""
    min_duration_s: float = 10.0
    """[s] shortest trace kept; "minimum 10 s of data" (Sec. IV-A)."""
    min_speed: float = 6.0
    """[m/s] ego speed must stay at or above this throughout a trace (Sec. IV-A); a slower sample
    splits the trace and each piece of min_duration_s or more is kept."""
    vehicle_classes: tuple[str, ...] = ("car",)
    """follower classes kept, lower case; "vehicle type classification" (Sec. IV-A)."""
    lane_change: Literal["drop_vehicle", "split"] = "drop_vehicle"
    """"absence of lane changes" (Sec. IV-A): drop every vehicle that changes lane (default), or
    split its trace at each lane change."""
    max_gap_s: float = 0.3
    """[s] a hole in the source data longer than this splits a trace; shorter holes (a few samples)
    are bridged by interpolation. Our choice (issue 2)."""


@dataclass(frozen=True)
class StylesConfig:
    """Rule-based classifier thresholds (paper Sec. III-A; style targets after Kesting et al. 2008)."""

    headway_aggressive: float = 1.0
    """[s] aggressive drivers keep a headway at or below this (Sec. III-A, Kesting et al. 2008)."""
    headway_normal: float = 1.5
    """[s] normal drivers aim for about this headway (Sec. III-A, Kesting et al. 2008)."""
    headway_conservative: float = 1.8
    """[s] conservative drivers keep at least this headway (Sec. III-A, Kesting et al. 2008)."""


@dataclass(frozen=True)
class TraceLabelConfig:
    """How a trace's label follows from the shares of its action tags (paper Sec. III-A)."""

    min_share: float = 0.0
    """[-] the largest share must reach this for a label; otherwise the label is null. Our choice."""
    tie_break: tuple[str, ...] = ("normal", "conservative", "aggressive")
    """order that breaks ties between equal largest shares. Our choice."""


@dataclass(frozen=True)
class RegressorConfig:
    """DNN acceleration regressor of one style (paper Sec. III-B, Eq. 3-4, Table I)."""

    hidden: tuple[int, ...] = (256, 128, 64)
    """units of the three hidden layers (Table I)."""
    dropout: tuple[float, ...] = (0.2, 0.15, 0.1)
    """dropout rate after each hidden layer (Table I)."""
    lr: float = 1e-4
    """Adam learning rate (Table I)."""
    batch_size: int = 64
    """mini-batch size (Table I)."""
    min_delta: float = 0.001
    """[m/s^2] early stopping: a validation MAE improvement below this counts as none (Sec. IV-C)."""
    patience: int = 5
    """[epochs] early stopping patience (Sec. IV-C)."""
    max_epochs: int = 200
    """[epochs] upper bound on training length. Our choice (the paper stops early)."""
    split: tuple[float, float, float] = (0.65, 0.15, 0.20)
    """train / validation / test shares (Sec. IV-C)."""
    split_by: Literal["trace", "row"] = "trace"
    """the paper does not say; by trace (no trace crosses splits) by default, by row as an option."""
    seed: int = 0


# Table I, per style.
REGRESSOR_PRESETS: dict[str, RegressorConfig] = {
    "aggressive": RegressorConfig(hidden=(256, 128, 64), batch_size=32),
    "normal": RegressorConfig(hidden=(256, 256, 128), batch_size=64),
    "conservative": RegressorConfig(hidden=(256, 128, 64), batch_size=64),
}


@dataclass(frozen=True)
class EnvConfig:
    """Car-following environment (paper Sec. III-C, Eq. 5-12)."""

    dt: float = 0.08
    """[s] control interval Delta t = 80 ms (Sec. III-C, Eq. 12)."""
    a_min: float = -4.0
    """[m/s^2] lowest acceleration action (Sec. III-C)."""
    a_max: float = 4.0
    """[m/s^2] highest acceleration action (Sec. III-C)."""
    max_delta_a: float = 0.24
    """[m/s^2 per step] limit on the change between consecutive actions (Sec. III-C, Salles et al. 2022)."""
    omega: float = 1.0
    """[s] safety headway: cost psi = 1 when headway < omega (Eq. 6, Sec. IV-D)."""


@dataclass(frozen=True)
class SACConfig:
    """SAC-Lagrangian hyperparameters (paper Table III; the rest SAC-Lagrangian defaults, Ha et al. 2020)."""

    actor_hidden: tuple[int, ...] = (128, 256, 128)
    """actor hidden units, three layers (Table III)."""
    critic_hidden: tuple[int, ...] = (128, 128)
    """critic hidden units, two layers of 128 (Table III)."""
    lr: float = 3e-4
    """learning rate of actor, critics and temperature (Table III)."""
    buffer_size: int = 1_000_000
    """replay buffer capacity [transitions] (Table III)."""
    batch_size: int = 128
    """mini-batch size (Table III)."""
    gamma: float = 0.99
    """discount factor (Table III)."""
    random_episodes: int = 100
    """episodes of uniformly random actions before the policy acts (Table III)."""
    update_every: int = 5
    """environment transitions between gradient updates (Table III)."""
    cost_threshold: float = 0.1
    """constraint threshold b on the violation rate (Table III, Eq. 8)."""


def replace(cfg: Any, **changes: Any) -> Any:
    """`dataclasses.replace` that raises OptionError naming an unknown field."""
    names = {f.name for f in dataclasses.fields(cfg)}
    for key in changes:
        if key not in names:
            raise OptionError(
                f"option {key!r}", f"is not a field of {type(cfg).__name__}",
                f"use one of: {', '.join(sorted(names))}",
            )
    return dataclasses.replace(cfg, **changes)


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a config dataclass (for --help texts and the report)."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in zip(body, [*body[1:], None], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
                docs[node.target.id] = " ".join(str(nxt.value.value).split())
    return docs


__all__ = [
    "REGRESSOR_PRESETS",
    "STYLES",
    "EnvConfig",
    "FollowingConfig",
    "Profile",
    "RegressorConfig",
    "SACConfig",
    "StylesConfig",
    "TraceLabelConfig",
    "field",
    "field_docs",
    "replace",
]
