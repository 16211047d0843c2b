"""The ablation of the C-DRL agents' training: one study per factor, each changing one setting of
the quick profile (and a study of the chosen combination), at quick length and 3x quick length,
C-DRL of every style and 3 seeds; and its table, from the studies' study.parquet files, beside the
shielded regressor's figures on the same test traces (the bar C-DRL must clear).

`scripts/ablation.py run RUN` trains the studies (`aa-viz study`), `scripts/ablation.py render RUN`
writes docs/results/ablation.json and docs/results/ablation.md from what they wrote."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from aa_viz.config import AGENT_PROFILES, STYLES
from aa_viz.control.agent_evaluation import per_seed
from aa_viz.studies.tables import STUDY, STUDY_FIGURES, study_summary

FORMAT = "aa-viz ablation 1"


BASE = (
    ("violation_measure", "episode"),
    ("cost_margin", "0.05"),
    ("target_entropy", "-1"),
    ("tune_alpha", "true"),
    ("selection", "return"),
    ("stored_action", "proposed"),
    ("agent_state", "eq7"),
    ("action_space", "acceleration"),
)
"""The settings the ablation varies, as the quick profile had them before it: every study passes
them, so that `base` stays what it was whatever the profile's defaults are now."""


@dataclass(frozen=True)
class Factor:
    """One study of the ablation: `name` (its folder's suffix), what it changes from BASE
    (`options`: aa-viz study options without the dashes, value as text) and a label."""

    name: str
    label: str
    options: tuple[tuple[str, str], ...] = ()

    def arguments(self) -> list[str]:
        """The factor's `aa-viz study` options: BASE with its changes."""
        settings = dict(BASE) | dict(self.options)
        return [f"--{key.replace('_', '-')}={value}" for key, value in settings.items()]


FACTORS = (
    Factor("base", "quick profile as it was (episode chance constraint, margin 0.05 s, ...)"),
    Factor(
        "violation_measure-step",
        "lambda measures the per-step share of avoidable violations",
        (("violation_measure", "step"),),
    ),
    Factor("cost_margin-0", "cost margin 0 s (the paper)", (("cost_margin", "0"),)),
    Factor(
        "target_entropy-4",
        "temperature tuned to entropy -4 instead of -1 (a lower alpha)",
        (("target_entropy", "-4"),),
    ),
    Factor(
        "selection-rmse",
        "best model by validation after-recovery RMSE (safe ones first), not by return",
        (("selection", "rmse"),),
    ),
    Factor(
        "stored_action-executed",
        "the replay buffer stores the executed action, not the proposed one",
        (("stored_action", "executed"),),
    ),
    Factor(
        "action_space-delta",
        "the actor outputs the change of acceleration in +-0.24 m/s^2, not the acceleration",
        (("action_space", "delta"),),
    ),
    Factor(
        "agent_state-eq7_lead_lags",
        "state of Eq. 7 plus the leader's a and v at t - dt and t - 2 dt",
        (("agent_state", "eq7_lead_lags"),),
    ),
)
"""One factor at a time from the quick profile as it was before the ablation (`base`)."""

LENGTHS = {"quick": 1, "quick3x": 3}
"""Training length: the quick profile's episodes times this."""
SEEDS = 3
"""Seeds per study."""


def study_name(length: str, factor: Factor) -> str:
    return f"ablation-{length}-{factor.name}"


def study_arguments(run: Path, length: str, factor: Factor, seeds: int = SEEDS) -> list[str]:
    """The `aa-viz study` command line (after `aa-viz`) of one factor at one length: C-DRL only
    (no Ego_DRL), every style, `seeds` seeds, resumable."""
    episodes = AGENT_PROFILES["quick"][2].episodes * LENGTHS[length]
    return [
        "study",
        str(run),
        "--profile=quick",
        f"--seeds={seeds}",
        "--ego-drl-styles=",
        f"--episodes={episodes}",
        f"--name={study_name(length, factor)}",
        "--quiet",
        "--resume",
        *factor.arguments(),
    ]


def collect(run: Path, factors: tuple[Factor, ...] = FACTORS) -> tuple[pl.DataFrame, list[str]]:
    """Every finished cell's rows of the ablation's studies in `run` (study.parquet), with
    `length` and `factor` columns; and the names of the studies not found."""
    tables, missing = [], []
    for length in LENGTHS:
        for factor in factors:
            path = run / "studies" / study_name(length, factor) / STUDY
            if not path.is_file():
                missing.append(study_name(length, factor))
                continue
            table = pl.read_parquet(path)
            tables.append(
                table.select(
                    pl.lit(length).alias("length"),
                    pl.lit(factor.name).alias("factor"),
                    *[c for c in table.columns if c not in ("settings", "nodes")],
                ).with_columns(pl.lit(factor.name).alias("settings"))
            )
    common = set.intersection(*(set(t.columns) for t in tables)) if tables else set()
    if not tables:
        return pl.DataFrame(), missing
    ordered = [c for c in tables[0].columns if c in common]
    return pl.concat([t.select(ordered) for t in tables], how="vertical"), missing


def shield_reference(run: Path) -> pl.DataFrame:
    """The shielded regressor's after-recovery RMSE to the regressor and avoidable violations
    per style on the run's test traces (eval_controllers.parquet, written by `aa-viz evaluate`)."""
    path = run / "eval_controllers.parquet"
    if not path.is_file():
        return pl.DataFrame(schema={"style": pl.String})
    rows = pl.read_parquet(path).filter(pl.col("controller") == "shielded_dnn")
    return rows.group_by("style").agg(
        shield_rmse_after=pl.col("rmse_to_regressor_after").mean(),
        shield_avoidable_violations=pl.col("avoidable_violations").sum(),
    )


def ablation_tables(run: Path) -> dict[str, Any]:
    """The ablation document: per-seed rows and the summary (mean and 95 % interval over seeds)
    per length, factor and style, the shield's figures, and which studies are missing."""
    table, missing = collect(run)
    factors = [{"name": f.name, "label": f.label, "options": dict(f.options)} for f in FACTORS]
    shield = shield_reference(run).sort("style").to_dicts()
    doc: dict[str, Any] = {"format": FORMAT, "factors": factors, "missing": missing}
    doc["shield"] = shield
    if table.is_empty():
        return doc | {"per_seed": [], "summary": []}
    seeds = per_seed(table, ("length", "factor"), STUDY_FIGURES)
    summary = study_summary(table, ("length", "factor")).drop("settings")
    return doc | {"per_seed": seeds.to_dicts(), "summary": summary.to_dicts()}


def markdown(doc: dict[str, Any]) -> str:
    """The ablation's table: a row per length and factor, per style the after-recovery RMSE to
    the regressor (mean ± 95 % interval over seeds), the avoidable violations (mean over seeds of
    their sum over the test traces) and the final lambda (mean ± interval); the shielded DNN's
    RMSE and violations in the first row."""
    labels = {f["name"]: f["label"] for f in doc["factors"]}
    rows = {(r["length"], r["factor"], r["style"]): r for r in doc["summary"]}
    shield = {r["style"]: r for r in doc["shield"]}
    lines = [
        "| length | factor | " + " | ".join(STYLES) + " |",
        "|---|---|" + "---|" * len(STYLES),
        "| | shielded DNN (the bar) | "
        + " | ".join(_shield_cell(shield.get(s)) for s in STYLES)
        + " |",
    ]
    for length in LENGTHS:
        for name, label in labels.items():
            if any((length, name, s) in rows for s in STYLES):
                cells = [_cell(rows.get((length, name, s))) for s in STYLES]
                lines.append(f"| {length} | {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Each cell: after-recovery RMSE to the regressor [m/s²] (mean ± 95 % interval over "
        "seeds, n seeds) · avoidable violations (steps, mean over seeds) · final λ.",
    ]
    if doc["missing"]:
        lines += ["", "Not run: " + ", ".join(f"`{m}`" for m in doc["missing"]) + "."]
    return "\n".join(lines) + "\n"


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "not run"
    return (
        f"{_num(r['rmse_to_regressor_after'])} ± {_num(r['rmse_to_regressor_after_ci'])} "
        f"(n={r['seeds']}) · {_num(r['avoidable_violations'], 1)} · "
        f"λ {_num(r['final_lambda'], 2)}"
    )


def _shield_cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "–"
    return f"{_num(r['shield_rmse_after'])} · {r['shield_avoidable_violations']}"


def _num(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"
