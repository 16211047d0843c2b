"""`aa-viz fit RUN`, `aa-viz train-regressors RUN` and `aa-viz evaluate RUN`: calibrate IDM-MAE and
Gipps, train the per-style DNN regressors, and compare them open and closed loop (Table II)."""

from __future__ import annotations

import argparse

import polars as pl

from aa_viz.commands._options import add_config_options, add_force_option, config_from_args
from aa_viz.config import (
    STYLES,
    CalibrationConfig,
    CutInConfig,
    IdentifierConfig,
    RegressorConfig,
    regressor_preset,
)
from aa_viz.control.agent_evaluation import evaluate_run
from aa_viz.control.cut_in_evaluation import cut_in_summary, evaluate_cut_ins
from aa_viz.control.device import DEVICES
from aa_viz.control.seed_summary import headline
from aa_viz.data.batches import BATCH_COLUMNS
from aa_viz.driving.drive import FEATURES
from aa_viz.errors import OptionError
from aa_viz.predictors.style_predictors import FIT_FILES, fit_baselines, train_regressors
from aa_viz.runs import Run

FLAGS = tuple(f"is_{style}" for style in STYLES)
SPLIT_COLUMNS = ("trace_id", "split")
LABEL_COLUMNS = ("trace_id", "label", *(f"share_{style}" for style in STYLES))
TRACE_COLUMNS = ("trace_id", "step", *BATCH_COLUMNS)
"""Columns of a table that traces are batched from (closed loop, agents)."""
OPEN_LOOP_COLUMNS = ("trace_id", *FLAGS, "ego_a", "ego_v", "gap", "rel_v")
REGRESSOR_COLUMNS = ("trace_id", *FLAGS, "ego_a", *FEATURES)


def _styles(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def check_split_inputs(run: Run, needed_by: str, tables: dict, force: bool) -> None:
    """Run.check of `tables` with splits.parquet, or following.parquet to split when there is
    none yet (aa_viz.data.splits.ensure_splits)."""
    if not run.has("splits"):
        tables = {**tables, "following": ("trace_id",)}
    run.check(needed_by, tables, {"splits": SPLIT_COLUMNS}, force=force)


def run_fit(args: argparse.Namespace) -> int:
    run = Run.open(args.run)
    kinds = _styles(args.models)
    bad = [k for k in kinds if k not in FIT_FILES]
    if bad:
        raise OptionError(
            f"--models {args.models}",
            f"{bad[0]!r} cannot be fitted",
            f"use any of: {', '.join(FIT_FILES)}",
        )
    cfg = config_from_args(CalibrationConfig, args, prefix="fit")
    tables: dict = {"tags": OPEN_LOOP_COLUMNS}
    if cfg.objective == "closed_loop":
        tables = {"tags": (*OPEN_LOOP_COLUMNS, *TRACE_COLUMNS), "trace_styles": LABEL_COLUMNS}
    check_split_inputs(run, "aa-viz fit", tables, args.force)
    fits = fit_baselines(run, kinds, _styles(args.styles), cfg, progress=not args.quiet)
    for (kind, style), cal in fits.items():
        unit = "m/s^2 MAE" if cal.objective == "open_loop" else "m gap RMSE"
        print(
            f"{FIT_FILES[kind]:<8}{style:<13}loss {cal.loss:.4f} {unit} on {cal.n:,} "
            f"({cal.seconds:.1f} s): {cal.params}"
        )
    return 0


def run_train(args: argparse.Namespace) -> int:
    run = Run.open(args.run)
    configs = {
        style: config_from_args(
            RegressorConfig, args, prefix="dnn", base=regressor_preset(style, args.profile)
        )
        for style in _styles(args.styles)
    }
    check_split_inputs(run, "aa-viz train-regressors", {"tags": REGRESSOR_COLUMNS}, args.force)
    trained = train_regressors(run, configs, args.profile, progress=not args.quiet)
    for style, (model, _) in trained.items():
        m = model.meta
        print(
            f"dnn {style:<13}epochs {m['epochs']:>3}  val MAE {m['val_mae']:.4f}  "
            f"test MAE {m['test_mae']:.4f} m/s^2"
            f"  (split by {model.cfg.split_by}; rows {m['rows']})"
        )
    return 0


def _printed_tables() -> pl.Config:
    """How the evaluation tables print: every row and column, 4 decimals, no shape line."""
    return pl.Config(
        tbl_rows=-1,
        tbl_cols=-1,
        tbl_width_chars=200,
        float_precision=4,
        tbl_hide_dataframe_shape=True,
    )


def format_tables(tables: dict[str, pl.DataFrame]) -> str:
    """The open-loop table beside the paper's Table II, the closed-loop summary, the cross-style
    matrix."""
    cross = tables["eval_cross_style"].pivot(
        "trace_style", index="regressor_style", values="spacing_rmse"
    )
    with _printed_tables():
        return "\n".join(
            [
                "Open loop on test rows (Table II; paper_mae = the paper's MAE), m/s^2:",
                str(
                    tables["eval_open_loop"].select(
                        "style",
                        "model",
                        "n_rows",
                        "mae",
                        "paper_mae",
                        "share_under_0_21",
                        "p80_error",
                    )
                ),
                "Closed loop on test traces (Eq. 12; errors against the recorded drive):",
                str(tables["eval_closed_loop_summary"]),
                "Cross-style: spacing RMSE [m] of each style's DNN (rows) on each style's "
                "test traces (columns):",
                str(cross),
            ]
        )


def run_evaluate_cut_ins(run: Run, args: argparse.Namespace) -> int:
    cfg = config_from_args(CutInConfig, args, prefix="cut_in")
    tables = evaluate_cut_ins(run, _styles(args.styles), args.device, cfg)
    count = tables["cut_in_events"].height
    if not count:
        print(
            f"aa-viz evaluate --scenarios cut_in: {run.path}'s data has no cut-in (a follower "
            "whose new leader appears closer); wrote empty cut-in tables"
        )
        return 0
    with _printed_tables():
        print(
            f"{count} cut-ins: every controller after the cut-in (lowest headway [s], time to "
            "restore 1 s [s], peak deceleration [m/s^2], steps below 1 s after restoring):"
        )
        print(cut_in_summary(tables["eval_cut_ins"]))
    return 0


def run_evaluate(args: argparse.Namespace) -> int:
    run = Run.open(args.run)
    if args.scenarios == "cut_in":
        run.check(
            "aa-viz evaluate --scenarios cut_in",
            {"following": TRACE_COLUMNS},
            folders=("models",),
            force=args.force,
        )
        return run_evaluate_cut_ins(run, args)
    run.check(
        "aa-viz evaluate",
        {
            "tags": tuple(dict.fromkeys([*REGRESSOR_COLUMNS, *OPEN_LOOP_COLUMNS, *TRACE_COLUMNS])),
            "splits": SPLIT_COLUMNS,
            "trace_styles": LABEL_COLUMNS,
        },
        {"following": TRACE_COLUMNS} if (run.path / "agents").is_dir() else None,
        folders=("models", "agents"),
        force=args.force,
    )
    identifier = config_from_args(IdentifierConfig, args, prefix="identifier")
    tables = evaluate_run(
        run,
        _styles(args.styles),
        progress=not args.quiet,
        device=args.device,
        identifier=identifier,
    )
    print(format_tables(tables))
    if tables["eval_controllers"].height:
        with _printed_tables():
            print(
                "Every controller on the test traces: RMSE to the regressor after the headway "
                "first reaches 1 s [m/s^2] (mean over seeds, 95 % interval; paper_rmse = the "
                "paper's), avoidable violations (steps), lambda:"
            )
            print(headline(tables["eval_controllers"]))
    return 0


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run",
        metavar="RUN",
        help="run folder with tags.parquet and trace_styles.parquet (aa-viz classify)",
    )
    parser.add_argument(
        "--styles",
        default=",".join(STYLES),
        help=f"comma-separated styles [default: {','.join(STYLES)}]",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    add_force_option(parser)


def register(subparsers: argparse._SubParsersAction) -> None:
    fit = subparsers.add_parser(
        "fit",
        help="calibrate IDM-MAE and Gipps per style (open-loop MAE or closed-loop spacing)",
        description="Fit IDM (v0, T, s0, a, b) and Gipps per style on the training split; write "
        "models/idm_mae_<style>.json and models/gipps_<style>.json.",
    )
    _common(fit)
    fit.add_argument(
        "--models", default="idm,gipps", help="comma-separated: idm, gipps [default: idm,gipps]"
    )
    add_config_options(fit, CalibrationConfig, prefix="fit")
    fit.set_defaults(func=run_fit)

    train = subparsers.add_parser(
        "train-regressors",
        help="train the per-style DNN acceleration regressors (Table I)",
        description="Train models/dnn_<style> (safetensors + JSON) on each style's tagged rows; "
        "write splits.parquet.",
    )
    _common(train)
    train.add_argument(
        "--profile",
        choices=["quick", "paper"],
        default="paper",
        help="paper: Table I as is; quick: few epochs and a row cap (the sample in < 2 min) "
        "[default: paper]",
    )
    add_config_options(train, RegressorConfig, prefix="dnn")
    train.set_defaults(func=run_train)

    ev = subparsers.add_parser(
        "evaluate",
        help="compare DNN, IDM, IDM-MAE and Gipps open and closed loop (Table II)",
        description="Write eval_open_loop, eval_closed_loop(_summary), eval_cross_style and "
        "rollouts to RUN and print them.",
    )
    _common(ev)
    ev.add_argument(
        "--device",
        choices=DEVICES,
        default="auto",
        help="where the agents' networks run: auto (cuda when torch sees a GPU), cpu or cuda",
    )
    ev.add_argument(
        "--scenarios",
        choices=("test", "cut_in"),
        default="test",
        help="test: every controller on the held-out test traces; cut_in: on the cut-ins of the "
        "run's data (a closer leader appears), into eval_cut_ins.parquet [default: test]",
    )
    add_config_options(ev, IdentifierConfig, prefix="identifier")
    add_config_options(ev, CutInConfig, prefix="cut_in")
    ev.set_defaults(func=run_evaluate)
