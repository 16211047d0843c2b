"""How the report and the explorer show a table: controllers named as the paper writes them,
columns headed in words with their units, each value rounded to what it can carry, and a 95 %
interval beside its mean. One definition for every sink, so the report and the explorer print the
same number the same way."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import polars as pl

CONTROLLER_NAMES = {
    "human": "Human driver",
    "idm": "IDM",
    "idm_mae": "IDM-MAE",
    "gipps": "Gipps",
    "dnn": "DNN",
    "shielded_dnn": "Shielded DNN",
    "cdrl": "C-DRL",
    "ego_drl": "Ego_DRL",
    "adaptive": "Adaptive",
}
"""Each controller id of data_adapters.schema.CONTROLLERS as the paper writes it (Table II: DNN,
IDM for the preset parameters, IDM-MAE; Sec. IV-D: C-DRL, Ego_DRL; Sec. II: Gipps). The human
drive and the shielded DNN are ours."""

NAMED_COLUMNS = ("model", "controller")
"""Columns whose values are controller ids, shown by CONTROLLER_NAMES."""

INTERVAL_SUFFIX = "_ci"
"""A column `x_ci` holds the 95 % interval half-width of column `x`: shown as `x ± x_ci`."""


def significant(value: float) -> str:
    """A number of mixed kind (a count or a measure): whole or large numbers with thousands
    separators, others to 3 significant digits."""
    if float(value).is_integer() or abs(value) >= 1000:
        return f"{value:,.0f}"
    return f"{value:.3g}"


@dataclass(frozen=True)
class Column:
    """How one column is shown: its heading and the format of one value."""

    heading: str
    """words, with the unit in parentheses."""
    format: str | Callable[[Any], str] = "{}"
    """str.format of one non-null value, or a function of it."""

    def text(self, value: Any) -> str:
        """`value` formatted ("–" for null, yes / no for booleans, no sign on a zero)."""
        if value is None:
            return "–"
        if isinstance(value, bool):
            return "yes" if value else "no"
        try:
            text = self.format(value) if callable(self.format) else self.format.format(value)
        except (TypeError, ValueError):  # a value of another type than the column's usual one
            text = str(value)
        if (
            text[:1] in "-+"
            and isinstance(value, float)
            and not any(c in text for c in "123456789")
        ):
            text = text[1:]  # -0.004 shown to 2 decimals is 0.00, not -0.00
        return text


COLUMNS: dict[str, Column] = {
    # keys
    "style": Column("Style"),
    "model": Column("Model"),
    "controller": Column("Controller"),
    "regressor_style": Column("Regressor's style"),
    "trace_style": Column("Traces' style"),
    # style statistics (Sec. IV-B)
    "n_tags": Column("Actions", "{:,}"),
    "share_of_rows": Column("Share of all actions", "{:.1%}"),
    "share_double_tagged": Column("Also another style", "{:.1%}"),
    "share_braking": Column("Braking (a < 0)", "{:.1%}"),
    "share_accelerating": Column("Accelerating (a > 0)", "{:.1%}"),
    "accel_mode": Column("Acceleration mode (m/s²)", "{:.2f}"),
    "headway_mode": Column("Headway mode (s)", "{:.2f}"),
    "paper_n_tags": Column("Paper: actions", "{:,.0f}"),
    "paper_share_braking": Column("Paper: braking", "{:.0%}"),
    "paper_share_accelerating": Column("Paper: accelerating", "{:.0%}"),
    "paper_accel_mode": Column("Paper: acceleration mode (m/s²)", "{:.1f}"),
    "paper_headway_mode": Column("Paper: headway mode"),
    # open-loop prediction (Table II)
    "n_rows": Column("Test rows", "{:,}"),
    "mae": Column("MAE (m/s²)", "{:.3f}"),
    "share_under_0_21": Column("Error under 0.21 m/s²", "{:.0%}"),
    "p80_error": Column("80th-percentile error (m/s²)", "{:.3f}"),
    "paper_mae": Column("Paper: MAE (m/s²)", "{:.4f}"),
    # closed loop along held-out traces
    "n_traces": Column("Traces", "{:,}"),
    "traces": Column("Traces", "{:,}"),
    "spacing_rmse": Column("Spacing RMSE (m)", "{:.2f}"),
    "speed_rmse": Column("Speed RMSE (m/s)", "{:.2f}"),
    "headway_rmse": Column("Headway RMSE (s)", "{:.2f}"),
    "headway_bias": Column("Headway bias (s)", "{:+.2f}"),
    "rms_jerk": Column("RMS jerk (m/s³)", "{:.2f}"),
    "min_headway": Column("Minimum headway (s)", "{:.2f}"),
    "traces_collided": Column("Traces with a collision", "{:,}"),
    # agents (Sec. IV-D)
    "seeds": Column("Seeds", "{:,}"),
    "rmse_to_regressor_after": Column("After-recovery RMSE (m/s²)", "{:.3f}"),
    "rmse_to_regressor": Column("RMSE to the regressor (m/s²)", "{:.3f}"),
    "rmse_to_human_after": Column("After-recovery RMSE to the human (m/s²)", "{:.3f}"),
    "paper_rmse": Column("Paper: RMSE to the regressor (m/s²)", "{:.3f}"),
    "avoidable_violations": Column("Avoidable violations (steps)", "{:.1f}"),
    "avoidable_violations_worst_seed": Column("Avoidable violations, worst seed", "{:,}"),
    "unrecovered_traces": Column("Traces never reaching the headway threshold", "{:.1f}"),
    "unrecovered_traces_worst_seed": Column(
        "Traces never reaching the headway threshold, worst seed", "{:,}"
    ),
    "seeds_with_rmse": Column("Seeds with an after-recovery RMSE", "{:,}"),
    "n_violations": Column("Steps below the headway threshold", "{:.1f}"),
    "collisions": Column("Collisions", "{:.1f}"),
    "lagrange": Column("λ", "{:.2f}"),
    "target": Column("Target"),
    "ours": Column("Ours", significant),
    "met": Column("Met"),
    # ingest filters
    "filter": Column("Filter"),
    "vehicles_removed": Column("Vehicles removed", "{:,}"),
    "traces_removed": Column("Traces removed", "{:,}"),
    "rows_removed": Column("Rows removed", "{:,}"),
    "vehicles_left": Column("Vehicles left", "{:,}"),
    "traces_left": Column("Traces left", "{:,}"),
    "rows_left": Column("Rows left", "{:,}"),
}
"""Every column a report or explorer table shows, by its id in the run's tables."""


def column(name: str, dtype: pl.DataType | None = None) -> Column:
    """COLUMNS[name], or for a column not listed there its id in words with a format by dtype."""
    if name in COLUMNS:
        return COLUMNS[name]
    heading = name.replace("_", " ").capitalize()
    if dtype is not None and dtype.is_float():
        return Column(heading, significant)
    if dtype is not None and dtype.is_integer():
        return Column(heading, "{:,}")
    return Column(heading)


@dataclass(frozen=True)
class Shown:
    """One column of a table as a sink shows it."""

    name: str
    """its id in the run's table."""
    heading: str
    cells: list[str]
    numeric: bool
    """whether its values are numbers (right-aligned)."""
    paper: bool
    """whether it holds the paper's values (highlighted)."""


def _texts(frame: pl.DataFrame, name: str) -> list[str]:
    spec = column(name, frame.schema[name])
    values = frame.get_column(name).to_list()
    if name in NAMED_COLUMNS:
        values = [CONTROLLER_NAMES.get(v, v) if isinstance(v, str) else v for v in values]
    elif name == "filter":
        values = [v.replace("_", " ") if isinstance(v, str) else v for v in values]
    texts = [spec.text(v) for v in values]
    interval = name + INTERVAL_SUFFIX
    if interval in frame.columns:
        half = frame.get_column(interval).to_list()
        texts = [
            t if h is None else f"{t} ± {spec.text(h)}" for t, h in zip(texts, half, strict=True)
        ]
    return texts


def shown_columns(frame: pl.DataFrame) -> list[Shown]:
    """The columns of `frame` as shown: headings from COLUMNS, controller ids named as the paper
    writes them, values formatted, each `x_ci` folded into `x` as "mean ± half-width"."""
    return [
        Shown(
            name=name,
            heading=column(name, dtype).heading,
            cells=_texts(frame, name),
            numeric=dtype.is_numeric(),
            paper=name.startswith("paper"),
        )
        for name, dtype in frame.schema.items()
        if not (name.endswith(INTERVAL_SUFFIX) and name[: -len(INTERVAL_SUFFIX)] in frame.columns)
    ]
