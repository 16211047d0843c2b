"""The evaluation table (`eval_controllers.parquet`, aa_viz.control.agent_evaluation) summed up
over seeds: each seed's figures over its test traces, their mean and 95 % t-interval over seeds
beside the paper's RMSE, the headline the README and `evaluate` show, and the targets C-DRL and
the adaptive controller are judged against."""

from __future__ import annotations

import numpy as np
import polars as pl
from scipy import stats

from aa_viz import paper
from aa_viz.config import STYLES
from aa_viz.control.adaptive import ADAPTIVE


def interval(sd: pl.Series, n: pl.Series) -> pl.Series:
    """Half-widths of the 95 % t-intervals of means with standard deviations `sd` over `n`
    samples (null where n < 2)."""
    count = n.cast(pl.Float64).to_numpy()
    with np.errstate(invalid="ignore", divide="ignore"):
        t = stats.t.ppf(0.975, np.where(count > 1, count - 1, np.nan))
        half = t * sd.cast(pl.Float64).to_numpy() / np.sqrt(count)
    return pl.Series(np.where(count > 1, half, np.nan)).fill_nan(None)


PER_SEED = {
    "rmse_to_regressor_after": pl.col("rmse_to_regressor_after").mean(),
    "rmse_to_regressor": pl.col("rmse_to_regressor").mean(),
    "rmse_to_human_after": pl.col("rmse_to_human_after").mean(),
    "avoidable_violations": pl.col("avoidable_violations").sum(),
    "unrecovered_traces": (pl.col("n_steps_after_recovery") == 0).sum(),
    "n_violations": pl.col("n_violations").sum(),
    "collisions": pl.col("collided").sum(),
    "min_headway": pl.col("min_headway").min(),
    "rms_jerk": pl.col("rms_jerk").mean(),
    "spacing_rmse": pl.col("spacing_rmse").mean(),
    "lagrange": pl.col("lagrange").first(),
}
"""Each seed's figure of a metric over its test traces: means, sums of counts, the lowest
headway. `unrecovered_traces` counts the traces whose headway never reaches omega: their steps
below it are all before recovery, so none is avoidable and they have no after-recovery RMSE (the
means skip them), which is why the count is reported and judged beside the avoidable
violations."""
SUMMARY_METRICS = ("rmse_to_regressor_after", "avoidable_violations", "lagrange", "rms_jerk")
"""The metrics `summary` gives a 95 % interval over seeds for."""


def per_seed(
    table: pl.DataFrame, keys: tuple[str, ...] = (), figures: dict[str, pl.Expr] = PER_SEED
) -> pl.DataFrame:
    """One row per controller, style, `keys` (a study's settings) and seed (null for
    non-agents): `figures` over its traces."""
    group = ("controller", "style", *keys, "seed")
    return table.group_by(group).agg(pl.len().alias("traces"), **figures).sort(group)


def summary(
    table: pl.DataFrame,
    keys: tuple[str, ...] = (),
    figures: dict[str, pl.Expr] = PER_SEED,
    intervals: tuple[str, ...] = SUMMARY_METRICS,
) -> pl.DataFrame:
    """Per controller, style and `keys` (a study's settings): the mean over seeds of every
    per-seed figure (`figures`, PER_SEED), the 95 % interval half-width (`*_ci`) of `intervals`,
    the worst seed's avoidable violations, and the paper's RMSE to the regressor (Fig. inference)
    beside ours."""
    return seed_summary(per_seed(table, keys, figures), keys, tuple(figures), intervals)


WORST_SEED = ("avoidable_violations", "unrecovered_traces")
"""The counts `seed_summary` also gives for the worst seed (`*_worst_seed`): a target holds in
every seed, not on average."""


def seed_summary(
    seeds: pl.DataFrame,
    keys: tuple[str, ...] = (),
    figures: tuple[str, ...] = tuple(PER_SEED),
    intervals: tuple[str, ...] = SUMMARY_METRICS,
) -> pl.DataFrame:
    """`summary` from the per-seed rows `seeds` (per_seed's, with its `traces` and `figures`
    columns). A figure's interval is over the seeds that have it (a seed that recovered on no
    trace has no after-recovery RMSE)."""
    group = ("controller", "style", *keys)
    out = (
        seeds.group_by(group)
        .agg(
            pl.len().alias("seeds"),
            pl.col("traces").first(),
            *[pl.col(name).mean() for name in figures],
            *[pl.col(name).std().alias(f"{name}_sd") for name in intervals],
            *[pl.col(name).count().alias(f"{name}_n") for name in intervals],
            *[pl.col(name).max().alias(f"{name}_worst_seed") for name in WORST_SEED],
            pl.col("rmse_to_regressor_after").count().alias("seeds_with_rmse"),
        )
        .with_columns(paper_rmse=pl.col("style").replace_strict(paper.AGENT_RMSE, default=None))
        .sort(group)
    )
    return out.with_columns(
        interval(out[f"{name}_sd"], out[f"{name}_n"]).alias(f"{name}_ci") for name in intervals
    ).drop(*(f"{name}_sd" for name in intervals), *(f"{name}_n" for name in intervals))


HEADLINE = (
    "controller",
    "style",
    "seeds",
    "rmse_to_regressor_after",
    "rmse_to_regressor_after_ci",
    "paper_rmse",
    "avoidable_violations",
    "avoidable_violations_worst_seed",
    "unrecovered_traces_worst_seed",
    "lagrange",
)
"""The columns of `headline`: what evaluate prints and the README's results table shows."""


def headline(table: pl.DataFrame) -> pl.DataFrame:
    """The summary's HEADLINE columns: after-recovery RMSE to the regressor with its interval
    beside the paper's, avoidable violations (mean and worst seed), the worst seed's traces that
    never reach omega, lambda."""
    return summary(table).select(HEADLINE)


LAMBDA_TARGETS = {"aggressive": (">", 0.1), "normal": ("<", 0.05), "conservative": ("<", 0.05)}
"""The selected model's lambda as the paper's Fig. learning shows it: still weighing the cost for
aggressive traces, near 0 for normal and conservative ones."""


LAMBDA_LABELS = {"lagrange": "selected model's lambda", "final_lambda": "final lambda"}
"""How a target names the lambda it reads: the selected model's, or the one at training's end."""


def targets(table: pl.DataFrame) -> pl.DataFrame:
    """Per style, whether C-DRL meets each target over its seeds: no avoidable violation in any
    seed; omega reached on every test trace in every seed (recovery_target); after-recovery RMSE
    to the regressor no worse than the shielded DNN's (means over seeds); lambda as
    LAMBDA_TARGETS; and that Ego_DRL still violates. Columns: style, target, ours, met (null
    where a controller is missing)."""
    rows = {(r["controller"], r["style"]): r for r in summary(table).iter_rows(named=True)}
    ego = (
        table.filter(pl.col("controller") == "ego_drl")
        .group_by("style")
        .agg(pl.col("n_violations").sum())
    )
    return targets_of(rows, dict(ego.iter_rows()))


def targets_of(
    rows: dict[tuple[str, str], dict], ego_violations: dict[str, int], lambda_key: str = "lagrange"
) -> pl.DataFrame:
    """`targets` from summary rows per (controller, style) and Ego_DRL's violation steps per
    style; `lambda_key` names the lambda the target reads (the selected model's, "lagrange", or
    a study's lambda at the end of training, "final_lambda")."""
    out = []
    for style in STYLES:
        cdrl, shield = rows.get(("cdrl", style)), rows.get(("shielded_dnn", style))
        sign, bound = LAMBDA_TARGETS[style]
        out.append(
            (
                style,
                "no avoidable violation in any seed",
                None if cdrl is None else float(cdrl["avoidable_violations_worst_seed"]),
                None if cdrl is None else cdrl["avoidable_violations_worst_seed"] == 0,
            )
        )
        out.append(recovery_target(style, "", cdrl))
        ok = None
        if (
            cdrl
            and shield
            and None not in (cdrl["rmse_to_regressor_after"], shield["rmse_to_regressor_after"])
        ):
            ok = cdrl["rmse_to_regressor_after"] <= shield["rmse_to_regressor_after"]
        out.append(
            (
                style,
                "RMSE after recovery <= shielded DNN's",
                None if cdrl is None else cdrl["rmse_to_regressor_after"],
                ok,
            )
        )
        lam = None if cdrl is None else cdrl[lambda_key]
        out.append(
            (
                style,
                f"{LAMBDA_LABELS[lambda_key]} {sign} {bound}",
                lam,
                None if lam is None else (lam > bound if sign == ">" else lam < bound),
            )
        )
        if style in ego_violations:
            out.append(
                (style, "Ego_DRL violates", float(ego_violations[style]), ego_violations[style] > 0)
            )
        out += adaptive_targets(style, rows.get((ADAPTIVE, style)), cdrl)
    return pl.DataFrame(
        out,
        schema={"style": pl.String, "target": pl.String, "ours": pl.Float64, "met": pl.Boolean},
        orient="row",
    )


ORACLE_TOLERANCE = 0.10
"""The adaptive controller's after-recovery RMSE may exceed the oracle's (the C-DRL agent of the
trace's true style) by this share at most."""


def adaptive_targets(
    style: str, adaptive: dict | None, oracle: dict | None
) -> list[tuple[str, str, float | None, bool | None]]:
    """The adaptive controller's targets on `style`'s test traces (none without its rows): no
    avoidable violation in any seed, and an after-recovery RMSE to the true style's regressor
    within ORACLE_TOLERANCE of the oracle's (means over seeds)."""
    if adaptive is None:
        return []
    worst = float(adaptive["avoidable_violations_worst_seed"])
    rmse = adaptive["rmse_to_regressor_after"]
    bound = None if oracle is None else oracle["rmse_to_regressor_after"]
    within = None if None in (rmse, bound) else rmse <= (1.0 + ORACLE_TOLERANCE) * bound
    return [
        (style, "adaptive: no avoidable violation in any seed", worst, worst == 0),
        recovery_target(style, "adaptive: ", adaptive),
        (style, "adaptive RMSE after recovery within 10 % of the oracle C-DRL's", rmse, within),
    ]


def recovery_target(
    style: str, prefix: str, row: dict | None
) -> tuple[str, str, float | None, bool | None]:
    """The target that every seed reaches omega on every test trace (its worst seed's count of
    traces that never do, PER_SEED's unrecovered_traces); not judged (None) without the row or
    for a record that did not keep the count."""
    worst = None if row is None else row.get("unrecovered_traces_worst_seed")
    label = f"{prefix}reaches 1 s headway on every trace in every seed"
    return (
        style,
        label,
        None if worst is None else float(worst),
        None if worst is None else worst == 0,
    )
