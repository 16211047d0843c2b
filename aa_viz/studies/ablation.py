"""The ablation of the C-DRL agents' training: one study per factor, each changing one setting of
the quick profile as it was (3 seeds; the chosen one, CHOSEN, 5 seeds, on which the targets are
judged), at quick length and 3x quick length, C-DRL of every style; and its table, from the
studies' per-seed rows, beside the shielded regressor's figures on the same test traces (the bar
C-DRL must clear).

`scripts/ablation.py run RUN` trains the studies (`aa-viz study`) and commits each one's per-seed
rows as a record (docs/results/ablation/<study>.json); `scripts/ablation.py render` writes
docs/results/ablation.json and docs/results/ablation.md from the records."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import polars as pl

from aa_viz.config import AGENT_PROFILES, STYLES, EnvConfig
from aa_viz.control.agent_evaluation import regressor_accel, trace_metrics
from aa_viz.control.env import layered
from aa_viz.control.safety_layer import RULE as LAYER_RULE
from aa_viz.control.safety_layer import written_rule
from aa_viz.control.seed_summary import PER_SEED, per_seed, seed_summary, targets_of
from aa_viz.control.style_data import load_regressor, load_style_shield, style_batches
from aa_viz.driving.rollout import simulate
from aa_viz.errors import InputError
from aa_viz.predictors.controllers import dnn_controller
from aa_viz.predictors.shield import shield_controller
from aa_viz.runs import Run
from aa_viz.studies.runner import CELL_STATE, state_layer_rule
from aa_viz.studies.tables import STUDY, STUDY_FIGURES, STUDY_INTERVALS

FORMAT = "aa-viz ablation 1"


BASE = (
    ("violation_measure", "episode"),
    ("cost_margin", "0.05"),
    ("margin_cost", "1"),
    ("target_entropy", "-1"),
    ("tune_alpha", "true"),
    ("selection", "return"),
    ("stored_action", "proposed"),
    ("agent_state", "eq7"),
    ("action_space", "acceleration"),
    ("residual_bound", "4"),
    ("style_residual_bounds", ""),
    ("safety_layer", "false"),
    ("layer_cost", "0"),
    ("unsafe_ties", "first"),
)
"""The settings the ablation varies, as the quick profile had them before it: every study passes
them, so that `base` stays what it was whatever the profile's defaults are now."""


@dataclass(frozen=True)
class Factor:
    """One study of the ablation: `name` (its folder's suffix), what it changes from BASE
    (`options`: aa-viz study options without the dashes, value as text), a label and how many
    seeds it trains."""

    name: str
    label: str
    options: tuple[tuple[str, str], ...] = ()
    seeds: int = 3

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
        seeds=5,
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
        "action_space-residual",
        "the actor outputs a correction added to the regressor's acceleration (residual RL)",
        (("action_space", "residual"),),
    ),
    Factor(
        "agent_state-eq7_lead_lags",
        "state of Eq. 7 plus the leader's a and v at t - dt and t - 2 dt",
        (("agent_state", "eq7_lead_lags"),),
    ),
    Factor(
        "action_space-shielded_residual",
        "the actor outputs a correction added to the shielded regressor's acceleration",
        (("action_space", "shielded_residual"),),
    ),
)
"""One factor at a time from the quick profile as it was before the ablation (`base`)."""

COMBINATIONS = (
    Factor(
        "residual-selection-rmse",
        "residual actor and best model by validation after-recovery RMSE",
        (("action_space", "residual"), ("selection", "rmse")),
        seeds=5,
    ),
    Factor(
        "shielded-residual-selection-rmse",
        "shielded residual actor, corrections within +-0.5 m/s^2, best model by validation "
        "after-recovery RMSE",
        (("action_space", "shielded_residual"), ("residual_bound", "0.5"), ("selection", "rmse")),
        seeds=5,
    ),
    Factor(
        "shielded-residual-two-level-cost",
        "as above, and a step inside the cost margin costs 0.5, one below omega 1",
        (
            ("action_space", "shielded_residual"),
            ("residual_bound", "0.5"),
            ("selection", "rmse"),
            ("margin_cost", "0.5"),
        ),
        seeds=5,
    ),
    Factor(
        "shielded-residual-safety-layer",
        "as above, and a safety layer lowers each command to what braking within the change "
        "limit can still recover from",
        (
            ("action_space", "shielded_residual"),
            ("residual_bound", "0.5"),
            ("selection", "rmse"),
            ("margin_cost", "0.5"),
            ("safety_layer", "true"),
        ),
        seeds=5,
    ),
    Factor(
        "shielded-residual-layer-cost",
        "as above, and a step the safety layer lowered costs 0.5",
        (
            ("action_space", "shielded_residual"),
            ("residual_bound", "0.5"),
            ("selection", "rmse"),
            ("margin_cost", "0.5"),
            ("safety_layer", "true"),
            ("layer_cost", "0.5"),
        ),
        seeds=5,
    ),
    Factor(
        "shielded-residual-unsafe-ties",
        "the safety layer's combination, and when no evaluation is safe, the lowest RMSE among "
        "those with the fewest avoidable violations, not the first of them",
        (
            ("action_space", "shielded_residual"),
            ("residual_bound", "0.5"),
            ("selection", "rmse"),
            ("margin_cost", "0.5"),
            ("safety_layer", "true"),
            ("unsafe_ties", "key"),
        ),
        seeds=5,
    ),
    Factor(
        "shielded-residual-style-bounds",
        "as above, with corrections within +-4 m/s^2 in conservative (+-0.5 in the others)",
        (
            ("action_space", "shielded_residual"),
            ("residual_bound", "0.5"),
            ("style_residual_bounds", "0.5,0.5,4"),
            ("selection", "rmse"),
            ("margin_cost", "0.5"),
            ("safety_layer", "true"),
            ("unsafe_ties", "key"),
        ),
        seeds=5,
    ),
)
"""Factors that helped, together, with the 5 seeds on which the targets are judged."""

ONE_BOUND = COMBINATIONS[5]
"""The last combination with one residual bound for every style (+-0.5 m/s^2), from which the
bound's variants change it."""
CHOSEN = COMBINATIONS[6]
"""The combination the quick profile uses (the targets are judged on it at each length): the
shielded residual actor with corrections within +-4 m/s^2 in conservative and +-0.5 m/s^2 in
aggressive and normal, the best model by after-recovery RMSE (among equally unsafe evaluations
too, when none is safe), the two-level cost and the safety layer."""


def bound_variant(bound: str) -> Factor:
    """ONE_BOUND with corrections within +-`bound` m/s^2 in every style."""
    return Factor(
        f"shielded-residual-bound-{bound}",
        f"the fewest-violation ties' combination with corrections within +-{bound} m/s^2, "
        "not +-0.5, in every style",
        tuple((dict(ONE_BOUND.options) | {"residual_bound": bound}).items()),
    )


VARIANTS = tuple(bound_variant(bound) for bound in ("1", "2", "4"))
"""ONE_BOUND with one setting changed (3 seeds each)."""

STUDIES = (*FACTORS, *COMBINATIONS, *VARIANTS)
"""Every study of the ablation, in the table's order."""

LENGTHS = {"quick": 1, "quick3x": 3}
"""Training length: the quick profile's episodes times this."""
SEEDS = 3
"""Seeds per factor's study."""


def study_name(length: str, factor: Factor | str) -> str:
    """The study's folder and record name of `factor` (or its name) at `length`."""
    return f"ablation-{length}-{factor if isinstance(factor, str) else factor.name}"


def study_arguments(
    run: Path,
    length: str,
    factor: Factor,
    seeds: int | None = None,
    styles: tuple[str, ...] = STYLES,
) -> list[str]:
    """The `aa-viz study` command line (after `aa-viz`) of one factor at one length: C-DRL only
    (no Ego_DRL), `styles` (default every style), `seeds` seeds (default: the factor's),
    resumable."""
    seeds = factor.seeds if seeds is None else seeds
    episodes = AGENT_PROFILES["quick"][2].episodes * LENGTHS[length]
    some = [] if set(STYLES) <= set(styles) else ["--styles=" + ",".join(styles)]
    return [
        "study",
        str(run),
        "--profile=quick",
        *some,
        f"--seeds={seeds}",
        "--ego-drl-styles=",
        f"--episodes={episodes}",
        f"--name={study_name(length, factor)}",
        "--quiet",
        "--resume",
        *factor.arguments(),
    ]


RECORD_FORMAT = "aa-viz ablation study 1"


def study_record(run: Path, length: str, factor: Factor) -> dict[str, Any] | None:
    """One study's record, from what `aa-viz study` wrote in `run` (study.parquet): its name,
    length, factor, `aa-viz study` settings and per-seed rows (per controller, style and seed,
    STUDY_FIGURES over the test traces); None when the study has no finished cell there.
    `scripts/ablation.py` commits one per study, and the table is rendered from them."""
    path = run / "studies" / study_name(length, factor) / STUDY
    if not path.is_file():
        return None
    table = pl.read_parquet(path)
    rows = per_seed(table, (), STUDY_FIGURES).to_dicts()
    states = [
        json.loads((path.parent / c / CELL_STATE).read_text()) for c in table["cell"].unique()
    ]
    rules = {state_layer_rule(state) for state in states} - {None}
    layer = {"safety_layer_rule": min(rules)} if rules else {}  # one, as read_state keeps it
    return {
        "format": RECORD_FORMAT,
        "study": study_name(length, factor),
        "length": length,
        "factor": factor.name,
        "arguments": record_arguments(length, factor, rows),
        **layer,
        "per_seed": rows,
    }


def record_arguments(length: str, factor: Factor, rows: list[dict[str, Any]]) -> list[str]:
    """The `aa-viz study` arguments (the run as RUN) that train the cells of a record's per-seed
    `rows`: the factor at `length` in their styles, with their number of seeds."""
    styles = tuple(s for s in STYLES if s in {row["style"] for row in rows})
    seeds = len({row["seed"] for row in rows})
    return study_arguments(Path("RUN"), length, factor, seeds, styles)


def layer_rule(record: dict[str, Any]) -> int | None:
    """The safety layer's rule (aa_viz.control.safety_layer.RULE) a study record's agents trained
    with (as their cells wrote it, aa_viz.studies.runner.state_layer_rule; one study's cells share
    it, read_state refuses to resume one under another rule), None without the layer (records
    from before the rule was recorded: 1)."""
    layer = "--safety-layer=true" in record["arguments"]
    return written_rule(layer, record.get("safety_layer_rule"))


PARTS = ("--styles=", "--seeds=")
"""The arguments of a study record that say which of its cells it holds, not how they trained."""


def merge_records(
    earlier: dict[str, Any], record: dict[str, Any], factor: Factor
) -> dict[str, Any]:
    """`record` (study_record of a study that trained some styles) with the per-seed rows of
    `earlier` (the same study's committed record) for the styles it did not train: a study trained
    in parts, a style at a time, keeps one record, its arguments naming every style it holds.
    InputError when rows of `earlier` are kept but it trained with other settings: apart from its
    styles and seeds, each argument it names must be in `record` (settings added since are passed
    at their value then), and the safety layer's rule must be the same."""
    trained = {row["style"] for row in record["per_seed"]}
    kept = [row for row in earlier["per_seed"] if row["style"] not in trained]
    if not kept:  # trained anew in every style it held
        return record
    settings = [a for a in earlier["arguments"] if not a.startswith(PARTS)]
    changed = sorted(set(settings) - set(record["arguments"]))
    if layer_rule(earlier) != layer_rule(record):
        changed.append(f"safety layer rule {layer_rule(earlier)}")
    if earlier["study"] != record["study"] or changed:
        raise InputError(
            f"docs/results/ablation/{earlier['study']}.json",
            f"was recorded from other settings than study {record['study']} now ({changed})",
            "train every style of the study anew (`scripts/ablation.py run RUN`) so that one "
            "record holds it",
        )
    rows = sorted(kept + record["per_seed"], key=lambda r: (r["controller"], r["style"], r["seed"]))
    arguments = record_arguments(record["length"], factor, rows)
    return record | {"arguments": arguments, "per_seed": rows}


class Collected(NamedTuple):
    """What `collect` reads from a folder of study records."""

    seeds: pl.DataFrame  # every recorded study's per-seed rows, with `length` and `factor`
    missing: list[str]  # the studies not recorded
    uncounted: list[str]  # those with rows recorded before unrecovered traces were counted
    earlier_layer: list[str]  # those trained under an earlier rule of the safety layer


def collect(records: Path, factors: tuple[Factor, ...] = STUDIES) -> Collected:
    """The per-seed rows of every study recorded in the folder `records` (<study>.json, as
    study_record writes them), with `length` and `factor` columns; the names of the studies not
    recorded; of those with rows recorded before the rows counted the traces that never reach
    omega (`unrecovered_traces`, in those rows a lower bound: every trace of a seed with no
    after-recovery RMSE, 0 for the others; a record merged from parts may hold both kinds); and
    of those whose agents trained with an earlier rule of the safety layer than
    aa_viz.control.safety_layer.RULE (their rows are that layer's)."""
    tables, missing, uncounted, earlier = [], [], [], []
    for length in LENGTHS:
        for factor in factors:
            name = study_name(length, factor)
            path = records / f"{name}.json"
            if not path.is_file():
                missing.append(name)
                continue
            record = json.loads(path.read_text())
            if layer_rule(record) not in (None, LAYER_RULE):
                earlier.append(name)
            recorded = record["per_seed"]
            if any("unrecovered_traces" not in row for row in recorded):
                uncounted.append(name)
            never = pl.col("rmse_to_regressor_after").is_null()
            lower_bound = pl.when(never).then(pl.col("traces")).otherwise(0)
            rows = pl.DataFrame([{"unrecovered_traces": None} | row for row in recorded])
            rows = rows.with_columns(pl.col("unrecovered_traces").fill_null(lower_bound))
            tables.append(
                rows.select(
                    "controller",
                    "style",
                    pl.lit(length).alias("length"),
                    pl.lit(factor.name).alias("factor"),
                    "seed",
                    "traces",
                    *STUDY_FIGURES,
                )
            )
    if not tables:
        return Collected(pl.DataFrame(), missing, uncounted, earlier)
    return Collected(pl.concat(tables, how="vertical_relaxed"), missing, uncounted, earlier)


LIMITED_FORMAT = "aa-viz ablation within-limit 1"
LIMITED = "within-limit.json"
"""The record of limited_reference in the records folder."""


def limited_reference(
    run: Run, styles: tuple[str, ...] = STYLES, env: EnvConfig = AGENT_PROFILES["quick"][1]
) -> dict[str, Any]:
    """The regressor (`dnn`) and the shielded regressor (`shielded_dnn`, with the shield fitted
    within the agents' limit: what a shielded residual agent acts on), and that through the
    agents' safety layer (`layered_shielded_dnn`: what a zero action drives), driven as every
    agent drives, within the action-change limit env.max_delta_a per step (the demo drives them
    without it), on each style's test traces: per controller and style, evaluate's per-seed
    figures (PER_SEED). What a controller held to the agents' limit reaches by following the
    regressor or its shield; `scripts/ablation.py within-limit RUN` commits it as a record."""
    frames, with_layer = [], dataclasses.replace(env, safety_layer=True)
    for style in styles:
        test = style_batches(run, style, "scripts/ablation.py within-limit")["test"]
        ids = list(test.trace_ids)
        following = run.scan("following").filter(pl.col("trace_id").is_in(ids)).collect()
        dnn, shield = load_regressor(run, style), load_style_shield(run, style)
        shielded = shield_controller(dnn, shield, env.dt)
        controllers = {
            "dnn": dnn_controller(dnn),
            "shielded_dnn": shielded,
            "layered_shielded_dnn": lambda s, shielded=shielded: layered(
                shielded(s), s, with_layer
            ),
        }
        for name, controller in controllers.items():
            rollout = simulate(
                test, controller, env.dt, style, name, dnn, env, delta_limit=env.max_delta_a
            )
            a_pred = regressor_accel(rollout, following, dnn, env)
            frames.append(trace_metrics(rollout, following, a_pred))
    rows = per_seed(pl.concat(frames), (), PER_SEED).drop("seed", "lagrange")
    return {"format": LIMITED_FORMAT, "max_delta_a": env.max_delta_a, "rows": rows.to_dicts()}


def shield_reference(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The shielded regressor's after-recovery RMSE to the regressor and avoidable violations
    per style on the demo's test traces, from its results document (docs/results/demo.json,
    aa_viz.sinks.results)."""
    rows = [r for r in results.get("controllers", []) if r["controller"] == "shielded_dnn"]
    return [
        {
            "style": r["style"],
            "shield_rmse_after": r["rmse_to_regressor_after"],
            "shield_avoidable_violations": r["avoidable_violations"],
            "shield_rms_jerk": r["rms_jerk"],
        }
        for r in sorted(rows, key=lambda r: r["style"])
    ]


def ablation_tables(records: Path, results: dict[str, Any]) -> dict[str, Any]:
    """The ablation document: per-seed rows and the summary (mean and 95 % interval over seeds)
    per length, factor and style of the studies recorded in `records`, the shield's figures
    from the demo's `results`, which studies are missing, and the targets as the study of
    CHOSEN meets them per length (`targets`: length -> rows; quick's are judged)."""
    seeds, missing, uncounted, earlier = collect(records)
    factors = [{"name": f.name, "label": f.label, "options": dict(f.options)} for f in STUDIES]
    doc: dict[str, Any] = {
        "format": FORMAT,
        "factors": factors,
        "missing": missing,
        "unrecovered_uncounted": uncounted,
        "earlier_layer": earlier,
    }
    doc["shield"] = shield_reference(results)
    limited = records / LIMITED
    doc["within_limit"] = json.loads(limited.read_text())["rows"] if limited.is_file() else []
    if seeds.is_empty():
        return doc | {"per_seed": [], "summary": [], "targets": {length: [] for length in LENGTHS}}
    keys = ("length", "factor")
    summary = seed_summary(seeds, keys, tuple(STUDY_FIGURES), STUDY_INTERVALS)
    doc |= {"per_seed": seeds.to_dicts(), "summary": summary.to_dicts()}
    targets = {length: study_targets(doc, length, CHOSEN.name) for length in LENGTHS}
    return doc | {"targets": targets}


def study_targets(doc: dict[str, Any], length: str, factor: str) -> list[dict[str, Any]]:
    """The issue's targets for C-DRL as one study of the ablation measured them (mean over its
    seeds, the worst seed's avoidable violations, the final lambda), against the shielded DNN of
    the demo: aa_viz.control.seed_summary.targets_of (recovery on every trace not judged for a
    study recorded before its rows counted it). Empty when the study is missing."""
    counted = study_name(length, factor) not in doc.get("unrecovered_uncounted", [])
    rows = {
        ("cdrl", r["style"]): r if counted else r | {"unrecovered_traces_worst_seed": None}
        for r in doc["summary"]
        if (r["length"], r["factor"], r["controller"]) == (length, factor, "cdrl")
    }
    if not rows:
        return []
    for r in doc["shield"]:
        rows[("shielded_dnn", r["style"])] = {"rmse_to_regressor_after": r["shield_rmse_after"]}
    return targets_of(rows, {}, lambda_key="final_lambda").to_dicts()


def markdown(doc: dict[str, Any]) -> str:
    """The ablation's table: a row per length and factor, per style the after-recovery RMSE to
    the regressor (mean ± 95 % interval over seeds), the avoidable violations (mean over seeds of
    their sum over the test traces), the final lambda and the RMS jerk (means over seeds); the
    shielded DNN's RMSE, violations and jerk in the first row, then the DNN's and the shielded
    DNN's within the agents' action-change limit when recorded (limited_reference)."""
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
    limited = {(r["controller"], r["style"]): r for r in doc.get("within_limit", [])}
    labels_within = (
        ("dnn", "DNN"),
        ("shielded_dnn", "shielded DNN (fitted within the limit)"),
        ("layered_shielded_dnn", "shielded DNN (fitted within the limit) through the safety layer"),
    )
    for controller, label in labels_within:
        if any((controller, s) in limited for s in STYLES):
            cells = [_limited_cell(limited.get((controller, s))) for s in STYLES]
            lines.append(
                f"| | {label} within the agents' action-change limit | " + " | ".join(cells) + " |"
            )
    uncounted = set(doc.get("unrecovered_uncounted", []))
    for length in LENGTHS:
        for name, label in labels.items():
            if any((length, name, s) in rows for s in STYLES):
                counted = study_name(length, name) not in uncounted
                cells = [_cell(rows.get((length, name, s)), counted) for s in STYLES]
                lines.append(f"| {length} | {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Each cell: after-recovery RMSE to the regressor [m/s²] (mean ± 95 % interval over the "
        "n seeds that reach 1 s headway on some trace, of all seeds when fewer) · avoidable "
        "violations (steps, mean over seeds) · final λ · RMS jerk [m/s³] (mean over seeds); "
        "then, where a seed's headway never reaches 1 s on some test trace, the mean count of "
        "such traces (their steps below 1 s are not avoidable ones, and they have no RMSE).",
    ]
    if uncounted:
        lines += [
            "",
            "Recorded before the traces that never reach 1 s were counted (there the count is "
            "at least the one shown, ≥: the traces of seeds without an RMSE): "
            + ", ".join(f"`{m}`" for m in doc["unrecovered_uncounted"])
            + ".",
        ]
    if doc.get("earlier_layer"):
        lines += [
            "",
            "Trained with the safety layer's first rule (it looked 2 s ahead, the leader keeping "
            "its acceleration or speed; it now plans to a standstill, the leader braking until it "
            "stands still, and keeps 1 m to a leader braking at a_min): "
            + ", ".join(f"`{m}`" for m in doc["earlier_layer"])
            + ".",
        ]
    if doc["missing"]:
        lines += ["", "Not run: " + ", ".join(f"`{m}`" for m in doc["missing"]) + "."]
    return "\n".join(lines) + "\n"


def _cell(r: dict[str, Any] | None, counted: bool = True) -> str:
    if r is None:
        return "not run"
    seeds = f"n={r['seeds_with_rmse']}" + (
        "" if r["seeds_with_rmse"] == r["seeds"] else f" of {r['seeds']}"
    )
    unrecovered = r["unrecovered_traces"]
    never = "" if not unrecovered else f" · {'' if counted else '≥ '}{unrecovered:.1f} unrecovered"
    return (
        f"{_num(r['rmse_to_regressor_after'])} ± {_num(r['rmse_to_regressor_after_ci'])} "
        f"({seeds}) · {_num(r['avoidable_violations'], 1)} · "
        f"λ {_num(r['final_lambda'], 2)} · jerk {_num(r['rms_jerk'], 2)}{never}"
    )


def _shield_cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "–"
    return _reference_cell(
        r["shield_rmse_after"], r["shield_avoidable_violations"], r["shield_rms_jerk"]
    )


def _limited_cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "–"
    return _reference_cell(r["rmse_to_regressor_after"], r["avoidable_violations"], r["rms_jerk"])


def _reference_cell(rmse: float | None, violations: float | None, jerk: float | None) -> str:
    """A reference controller's cell: RMSE · avoidable violations · jerk."""
    return f"{_num(rmse)} · {_num(violations, 0)} · jerk {_num(jerk, 2)}"


def _num(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"
