"""A run's headline results as one JSON artefact (`results.json`), and the Markdown tables the
README and the docs render from it, so that no published number is typed by hand.

`headline_results(run)` collects the figures from the run's tables; `results_table(doc)` renders
the README's results table; `replace_block(text, name, body)` swaps a generated block between
`<!-- results:NAME -->` and `<!-- /results:NAME -->` markers."""

from __future__ import annotations

import datetime as dt
import os
import platform
import re
from typing import Any

import polars as pl

from aa_viz import paper
from aa_viz.config import STYLES
from aa_viz.control.cut_in_evaluation import cut_in_summary
from aa_viz.control.seed_summary import summary, targets
from aa_viz.runs import Run
from aa_viz.runs.provenance import git_commit, versions

FORMAT = "aa-viz-results/1"
"""Marker of a results document."""
SUMMARY_FIELDS = (
    "seeds",
    "traces",
    "rmse_to_regressor_after",
    "rmse_to_regressor_after_ci",
    "rmse_to_human_after",
    "avoidable_violations",
    "avoidable_violations_ci",
    "avoidable_violations_worst_seed",
    "unrecovered_traces",
    "unrecovered_traces_worst_seed",
    "collisions",
    "lagrange",
    "lagrange_ci",
    "min_headway",
    "rms_jerk",
)
"""The per-(controller, style) figures kept from aa_viz.control.seed_summary.summary."""


def machine() -> dict[str, Any]:
    """Cores, load average and platform of this machine, for the record beside the figures."""
    return {
        "cores": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def headline_results(run: Run) -> dict[str, Any]:
    """Open-loop MAE per style and model, every controller's summary over seeds and Ego_DRL's
    share of steps below omega, with the paper's values and where they come from."""
    open_loop = run.read("eval_open_loop", "the results artefact")
    controllers = run.read("eval_controllers", "the results artefact")
    rollouts = run.read("rollouts", "the results artefact")
    ego = (
        rollouts.filter(pl.col("controller") == "ego_drl")
        .group_by("style")
        .agg(share=(pl.col("cost") > 0).mean())
    )
    steps = run.manifest().get("steps", [])
    agents_step = next((s for s in reversed(steps) if s.get("command") == "train-agents"), {})
    return {
        "format": FORMAT,
        "run": str(run.path),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "commit": git_commit(),
        "versions": versions(),
        "machine": machine(),
        "agent_config": agents_step.get("config"),
        "open_loop_mae": {
            style: {
                row["model"]: row["mae"]
                for row in open_loop.filter(pl.col("style") == style).iter_rows(named=True)
            }
            for style in STYLES
        },
        "paper_open_loop_mae": paper.MAE,
        "controllers": [
            {k: row[k] for k in ("controller", "style", *SUMMARY_FIELDS)}
            for row in summary(controllers).iter_rows(named=True)
        ],
        "paper_agent_rmse": paper.AGENT_RMSE,
        "ego_drl_share_below_omega": dict(ego.iter_rows()),
        "targets": targets(controllers).to_dicts(),
        "identification": (
            run.read("eval_identification").to_dicts() if run.has("eval_identification") else []
        ),
        "cut_ins": cut_ins(run),
    }


def cut_ins(run: Run) -> dict[str, Any] | None:
    """The run's cut-in scenarios (by `evaluate --scenarios cut_in`): how many, and every
    controller's summary over them; None when they were not evaluated."""
    if not run.has("cut_in_events"):
        return None
    metrics = run.read("eval_cut_ins")
    return {
        "scenarios": run.read("cut_in_events").height,
        "summary": cut_in_summary(metrics).to_dicts() if metrics.height else [],
    }


def _controller(doc: dict[str, Any], controller: str, style: str) -> dict[str, Any] | None:
    for row in doc["controllers"]:
        if row["controller"] == controller and row["style"] == style:
            return row
    return None


def _number(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _with_ci(row: dict[str, Any] | None, name: str, digits: int = 3) -> str:
    if row is None or row.get(name) is None:
        return "–"
    ci = row.get(f"{name}_ci")
    return _number(row[name], digits) + ("" if ci is None else f" ± {ci:.{digits}f}")


def _row(label: str, cells: list[str]) -> str:
    return f"| {label} | " + " | ".join(cells) + " |"


def results_table(doc: dict[str, Any]) -> str:
    """The README's results table from a results document: open-loop MAE beside the paper's,
    C-DRL and the shielded regressor after recovery (mean ± 95 % interval over seeds), avoidable
    violations and test traces that never reach omega, lambda, Ego_DRL below omega, whether
    C-DRL clears the shield, and the adaptive controller where the run has it."""
    header = ["| | " + " | ".join(STYLES) + " |", "|---|" + "---|" * len(STYLES)]
    return "\n".join(header + _open_loop_rows(doc) + _controller_rows(doc))


def _open_loop_rows(doc: dict[str, Any]) -> list[str]:
    """Open-loop MAE of the DNN, IDM-MAE and the IDM preset, the paper's in brackets."""
    mae, ref = doc["open_loop_mae"], doc["paper_open_loop_mae"]
    lines = []
    for model, name in (("dnn", "DNN"), ("idm_mae", "IDM-MAE"), ("idm", "IDM preset")):
        cells = [
            f"{_number(mae.get(s, {}).get(model))} ({_number(ref.get(s, {}).get(model))})"
            for s in STYLES
        ]
        lines.append(_row(f"open-loop MAE, {name} [m/s²] (paper)", cells))
    return lines


def _controller_rows(doc: dict[str, Any]) -> list[str]:
    """Closed-loop rows: C-DRL beside the shield and the adaptive controller, violations, lambda
    and Ego_DRL's share below omega."""
    lines = []
    cdrl = {s: _controller(doc, "cdrl", s) for s in STYLES}
    shield = {s: _controller(doc, "shielded_dnn", s) for s in STYLES}
    seeds = max((r["seeds"] for r in cdrl.values() if r), default=0)
    lines.append(
        _row(
            f"C-DRL RMSE to the regressor after recovery [m/s²], {seeds} seed(s) (paper)",
            [
                f"{_with_ci(cdrl[s], 'rmse_to_regressor_after')} "
                f"({_number(doc['paper_agent_rmse'].get(s))})"
                for s in STYLES
            ],
        )
    )
    lines.append(
        _row(
            "shielded DNN RMSE to the regressor after recovery [m/s²]",
            [_with_ci(shield[s], "rmse_to_regressor_after") for s in STYLES],
        )
    )
    lines.append(
        _row(
            "C-DRL clears the shielded DNN (lower RMSE, no avoidable violation, always recovers)",
            [_clears(cdrl[s], shield[s]) for s in STYLES],
        )
    )
    adaptive = {s: _controller(doc, "adaptive", s) for s in STYLES}
    if any(adaptive.values()):
        lines.append(
            _row(
                "adaptive RMSE to the true style's regressor after recovery [m/s²]",
                [_with_ci(adaptive[s], "rmse_to_regressor_after") for s in STYLES],
            )
        )
    for name, rows in (("C-DRL", cdrl), ("shielded DNN", shield), ("adaptive", adaptive)):
        if not any(rows.values()):
            continue
        lines.append(
            _row(
                f"{name} avoidable violations [steps, mean (worst seed)]",
                [_violations(rows[s]) for s in STYLES],
            )
        )
        lines.append(
            _row(
                f"{name} test traces that never reach 1 s headway [mean (worst seed)]",
                [_unrecovered(rows[s]) for s in STYLES],
            )
        )
    lines.append(
        _row(
            "C-DRL λ of the selected model",
            [_with_ci(cdrl[s], "lagrange", 2) for s in STYLES],
        )
    )
    below = doc["ego_drl_share_below_omega"]
    lines.append(
        _row(
            "Ego_DRL steps below 1 s headway",
            [f"{below[s]:.0%}" if s in below else "–" for s in STYLES],
        )
    )
    return lines


def targets_table(doc: dict[str, Any]) -> str:
    """The targets of the constrained agents, per style, met or not, with our figure."""
    lines = ["| style | target | ours | met |", "|---|---|---|---|"]
    for row in doc.get("targets", []):
        met = {True: "yes", False: "**no**", None: "–"}[row["met"]]
        value = row["ours"]
        ours = "–" if value is None else f"{value:.0f}" if value == int(value) else f"{value:.3g}"
        lines.append(f"| {row['style']} | {row['target']} | {ours} | {met} |")
    return "\n".join(lines)


IDENTIFICATION_TARGET = 0.90
"""Identification accuracy on held-out traces after the first window that the adaptive autopilot
aims for."""


def identification_table(doc: dict[str, Any]) -> str:
    """Both online identifiers on the held-out traces: accuracy after the first window (against
    IDENTIFICATION_TARGET) and over all steps, time to a correct identification that holds,
    switches per minute, and on spliced traces the latency to follow a real change."""
    lines = [
        "| identifier | window [s] | accuracy after the first window (target ≥ 90 %) | "
        "accuracy, all steps | traces identified correctly to the end | time to a lasting "
        "correct identification, median [s] | switches per minute | splices: new style "
        "identified | splices: right just before the join | splice latency, median [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc.get("identification", []):
        met = "met" if r["accuracy_warm"] >= IDENTIFICATION_TARGET else "**missed**"
        lines.append(
            f"| {r['identifier']} | {r['window_s']:g} | {r['accuracy_warm']:.1%} ({met}) | "
            f"{r['accuracy_all']:.1%} | {r['held_share']:.0%} | {_number(r['hold_median_s'], 2)}"
            f" | {_number(r['switches_per_min'], 2)} | {r['splice_identified_share']:.0%} of "
            f"{r['splices']} | {r['splice_right_before_share']:.0%} | "
            f"{_number(r['splice_latency_median_s'], 2)} |"
        )
    return "\n".join(lines)


def window_choice_table(doc: dict[str, Any]) -> str:
    """Both identifiers at each window (scripts/identification_windows.py): accuracy after the
    first window, traces identified correctly to the end, switches per minute."""
    lines = [
        "| window [s] | identifier | accuracy after the first window | traces correct to the end "
        "| switches per minute |",
        "|---|---|---|---|---|",
    ]
    for r in doc.get("rows", []):
        lines.append(
            f"| {r['window_s']:g} | {r['identifier']} | {r['accuracy_warm']:.1%} | "
            f"{r['held_share']:.0%} | {_number(r['switches_per_min'], 2)} |"
        )
    return "\n".join(lines)


def adaptive_table(doc: dict[str, Any]) -> str:
    """The adaptive controller against the oracle (C-DRL of the trace's true style) per style:
    after-recovery RMSE to the true style's regressor, the ratio (target <= 1.10), avoidable
    violations, RMS jerk and switches are in eval_controllers."""
    lines = [
        "| style | adaptive RMSE after recovery [m/s²] | oracle C-DRL [m/s²] | ratio (target ≤ "
        "1.10) | adaptive avoidable violations (worst seed) |",
        "|---|---|---|---|---|",
    ]
    for style in STYLES:
        adaptive, oracle = _controller(doc, "adaptive", style), _controller(doc, "cdrl", style)
        if adaptive is None or oracle is None:
            continue
        ratio = adaptive["rmse_to_regressor_after"] / oracle["rmse_to_regressor_after"]
        met = "met" if ratio <= 1.10 else "**missed**"
        lines.append(
            f"| {style} | {_with_ci(adaptive, 'rmse_to_regressor_after')} | "
            f"{_with_ci(oracle, 'rmse_to_regressor_after')} | {ratio:.2f} ({met}) | "
            f"{_violations(adaptive)} |"
        )
    return "\n".join(lines)


def cut_in_table(doc: dict[str, Any]) -> str:
    """How many cut-ins the run's data has, and every controller's figures over them."""
    found = doc.get("cut_ins")
    if not found:
        return "The demo did not evaluate cut-ins."
    if not found["scenarios"]:
        return (
            "The bundled sample has **0 cut-ins**: each of its followers keeps one leader for "
            "its whole drive, so no closer leader ever appears."
        )
    lines = [
        f"{found['scenarios']} cut-ins.",
        "",
        "| controller | style | collisions | lowest headway after [s] | time to restore ω, "
        "mean / max [s] | never restored | peak deceleration, mean [m/s²] | steps below ω "
        "after restoring |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in found["summary"]:
        lines.append(
            f"| {r['controller']} | {r['style']} | {r['collisions']} | "
            f"{_number(r['min_headway_after'], 2)} | {_number(r['time_to_restore_mean_s'], 2)}"
            f" / {_number(r['time_to_restore_max_s'], 2)} | {r['never_restored']} | "
            f"{_number(r['peak_decel_mean'], 2)} | {r['violations_after_restore']} |"
        )
    return "\n".join(lines)


def _violations(row: dict[str, Any] | None) -> str:
    if row is None:
        return "–"
    return f"{row['avoidable_violations']:.1f} ({row['avoidable_violations_worst_seed']})"


def _unrecovered(row: dict[str, Any] | None) -> str:
    if row is None or row.get("unrecovered_traces") is None:
        return "–"
    return f"{row['unrecovered_traces']:.1f} ({row['unrecovered_traces_worst_seed']})"


def _clears(cdrl: dict[str, Any] | None, shield: dict[str, Any] | None) -> str:
    if cdrl is None or shield is None:
        return "–"
    safe = cdrl["avoidable_violations_worst_seed"] == 0
    recovers = not cdrl.get("unrecovered_traces_worst_seed")
    better = cdrl["rmse_to_regressor_after"] <= shield["rmse_to_regressor_after"]
    if safe and recovers and better:
        return "yes"
    reasons = ([] if better else ["higher RMSE"]) + ([] if safe else ["violates"])
    return "no: " + ", ".join(reasons + ([] if recovers else ["does not recover"]))


def replace_block(text: str, name: str, body: str) -> str:
    """`text` with the block between `<!-- results:name -->` and `<!-- /results:name -->`
    replaced by `body`; ValueError when the markers are missing."""
    pattern = re.compile(
        rf"(<!-- results:{re.escape(name)} -->\n).*?(<!-- /results:{re.escape(name)} -->)",
        re.DOTALL,
    )
    if not pattern.search(text):
        raise ValueError(f"no <!-- results:{name} --> block")
    return pattern.sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(2), text, count=1)
