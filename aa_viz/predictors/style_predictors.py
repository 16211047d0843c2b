"""Per-style predictors of a run folder: which rows and traces belong to a style, fitting IDM-MAE
and Gipps, training the DNN regressors, and loading them all back from `models/`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from aa_viz.config import STYLES, CalibrationConfig, EnvConfig, RegressorConfig
from aa_viz.data.batches import TraceBatch, batch_traces
from aa_viz.data.splits import ensure_splits, style_trace_ids, with_split
from aa_viz.errors import OptionError, RunError
from aa_viz.predictors.calibrate import (
    Calibration,
    fit_closed_loop,
    fit_open_loop,
    load_calibration,
    save_calibration,
)
from aa_viz.predictors.gipps import GippsParams
from aa_viz.predictors.idm import IDM_PRESETS, IDMParams
from aa_viz.predictors.regressor import Regressor, train_regressor
from aa_viz.predictors.shield import (
    OlderShieldError,
    ShieldParams,
    fit_shield,
    load_shield,
    save_shield,
)
from aa_viz.runs import Run

DEFAULT_CALIBRATION = CalibrationConfig()
FIT_FILES = {"idm": "idm_mae", "gipps": "gipps"}
"""Calibrated model kind -> file stem in models/ (`<stem>_<style>.json`) and controller name."""


def check_styles(styles) -> tuple[str, ...]:
    """`styles` as a tuple, or OptionError naming the first that is not one of STYLES."""
    bad = [s for s in styles if s not in STYLES]
    if bad:
        raise OptionError(
            f"style {bad[0]!r}", "is not a driving style", f"use any of: {', '.join(STYLES)}"
        )
    return tuple(styles)


def style_rows(tags: pl.DataFrame, style: str) -> pl.DataFrame:
    """The rows tagged with `style` (the paper's "driver behavior dataset"; a row may carry two
    tags)."""
    return tags.filter(pl.col(f"is_{style}"))


def regressor_rows(
    tags: pl.DataFrame, splits: pl.DataFrame, style: str, cfg: RegressorConfig
) -> pl.DataFrame:
    """The `style` rows with the split column its regressor is trained and tested on (as cfg's
    split_by, split and seed say)."""
    return with_split(style_rows(tags, style), splits, cfg.split_by, cfg.split, cfg.seed)


def style_traces(
    trace_styles: pl.DataFrame, splits: pl.DataFrame, style: str, split: str
) -> list[str]:
    """Ids of the `style` traces in `split` (closed loop, RL agents):
    aa_viz.data.splits.style_trace_ids."""
    return style_trace_ids(splits, trace_styles, style)[split]


def style_batch(
    tags: pl.DataFrame,
    trace_styles: pl.DataFrame,
    splits: pl.DataFrame,
    style: str,
    split: str,
) -> TraceBatch | None:
    """The TraceBatch of the `style` traces in `split` (rows from `tags`), or None when there are
    none."""
    ids = style_traces(trace_styles, splits, style, split)
    return batch_traces(tags, ids) if ids else None


def fit_baselines(
    run: Run,
    kinds=("idm", "gipps"),
    styles=STYLES,
    cfg: CalibrationConfig = DEFAULT_CALIBRATION,
    progress: bool = True,
) -> dict[tuple[str, str], Calibration]:
    """Calibrate each kind per style on the style's training rows (open loop) or training traces
    (closed loop), save `models/<idm_mae|gipps>_<style>.json` and record the manifest step."""
    tags = run.read("tags", "aa-viz fit")
    splits = ensure_splits(run)
    closed = cfg.objective == "closed_loop"
    trace_styles = run.read("trace_styles", "aa-viz fit") if closed else None
    out = {}
    for style in check_styles(styles):
        if closed:
            fit, data = fit_closed_loop, style_batch(tags, trace_styles, splits, style, "train")
            if data is None:
                raise RunError(
                    str(run.path),
                    f"has no training traces labelled {style!r}",
                    "classify more data or drop the style",
                )
        else:
            fit, data = (
                fit_open_loop,
                with_split(style_rows(tags, style), splits).filter(pl.col("split") == "train"),
            )
        for kind in kinds:
            cal = fit(kind, data, cfg, progress)
            save_calibration(
                model_path(run, FIT_FILES[kind], style, ".json"),
                cal,
                style,
                config=dataclasses.asdict(cfg),
            )
            out[(kind, style)] = cal
    run.record_step(
        "fit",
        cfg,
        counts={f"{k}_{s}": c.loss for (k, s), c in out.items()},
        outputs=[f"models/{FIT_FILES[k]}_{s}.json" for k, s in out],
    )
    return out


def train_regressors(
    run: Run,
    configs: dict[str, RegressorConfig],
    profile: str = "paper",
    progress: bool = True,
) -> dict[str, tuple[Regressor, pl.DataFrame]]:
    """Train and save `models/dnn_<style>` and `regressor_history_<style>.parquet` per style of
    `configs` (e.g. regressor_preset(style, profile)); rows split as each config's split_by says;
    records the manifest step."""
    tags = run.read("tags", "aa-viz train-regressors")
    trace_styles = run.read("trace_styles", "aa-viz train-regressors")
    splits = ensure_splits(run)
    out = {}
    check_styles(configs)
    for style, cfg in configs.items():
        rows = regressor_rows(tags, splits, style, cfg)
        model, history = train_regressor(rows, cfg, style=style, progress=progress)
        model.meta["profile"] = profile
        model.save(model_path(run, "dnn", style, ".json"))
        run.write_table(f"regressor_history_{style}", history)
        fit_style_shield(run, style, model, tags, trace_styles, splits)
        out[style] = (model, history)
    run.record_step(
        "train-regressors",
        configs,
        inputs=[run.table_path("tags")],
        counts={s: m.meta for s, (m, _) in out.items()},
        outputs=[
            "splits.parquet",
            *[f"models/dnn_{s}.safetensors" for s in out],
            *[f"models/shield_{s}.json" for s in out],
        ],
    )
    return out


def model_path(run: Run, stem: str, style: str, suffix: str) -> Path:
    """`RUN/models/<stem>_<style><suffix>` (the folder is created)."""
    return run.subdir("models") / f"{stem}_{style}{suffix}"


@dataclass(frozen=True)
class StylePredictors:
    """The fitted predictors of one style."""

    dnn: Regressor
    idm: IDMParams
    idm_mae: IDMParams
    gipps: GippsParams
    shield: ShieldParams


def load_predictors(run: Run, style: str) -> StylePredictors:
    """Load the style's DNN, IDM-MAE and Gipps from `models/` (IDM is the style's preset)."""
    dnn_json = model_path(run, "dnn", style, ".json")
    if not dnn_json.is_file():
        raise RunError(
            str(dnn_json),
            "missing (needed by aa-viz evaluate)",
            "run `aa-viz train-regressors RUN` first",
        )
    fitted = {}
    for kind, stem in FIT_FILES.items():
        path = model_path(run, stem, style, ".json")
        if not path.is_file():
            raise RunError(
                str(path), "missing (needed by aa-viz evaluate)", "run `aa-viz fit RUN` first"
            )
        fitted[kind] = load_calibration(path).params
    dnn = Regressor.load(dnn_json)
    shield = style_shield(run, style, dnn)
    return StylePredictors(dnn, IDM_PRESETS[style], fitted["idm"], fitted["gipps"], shield)


def style_shield(run: Run, style: str, dnn: Regressor, within_limit: bool = False) -> ShieldParams:
    """The style's shield parameters from `models/shield_<style>.json` (those fitted within the
    agents' action-change limit with `within_limit`); a run from before the shield, or with one
    fitted by an earlier rule, has it fitted on the training traces now (fit_style_shield)."""
    shield_json = model_path(run, "shield", style, ".json")
    if shield_json.is_file():
        try:
            return load_shield(shield_json, within_limit)
        except OlderShieldError:
            pass
    tags, trace_styles = run.read("tags", "aa-viz evaluate"), run.read("trace_styles")
    fit_style_shield(run, style, dnn, tags, trace_styles, ensure_splits(run))
    return load_shield(shield_json, within_limit)


def fit_style_shield(
    run: Run,
    style: str,
    dnn: Regressor,
    tags: pl.DataFrame,
    trace_styles: pl.DataFrame,
    splits: pl.DataFrame,
) -> ShieldParams:
    """The style's shield parameters fitted on its training traces
    (aa_viz.predictors.shield.fit_shield), and those fitted within the agents' action-change limit
    (EnvConfig.max_delta_a), saved to `models/shield_<style>.json`; returns the first."""
    train = style_batch(tags, trace_styles, splits, style, "train")
    if train is None:
        raise RunError(
            str(run.path),
            f"has no training traces labelled {style!r} to fit the shield on",
            "classify more data or drop the style",
        )
    return save_style_shield(run, style, dnn, train)


def save_style_shield(run: Run, style: str, dnn: Regressor, train: TraceBatch) -> ShieldParams:
    """Fit the style's shield on its training traces `train`, without and within the agents'
    action-change limit, and save both to `models/shield_<style>.json`; returns the first."""
    path = model_path(run, "shield", style, ".json")
    env = EnvConfig()
    params, grid = fit_shield(train, dnn, env)
    limited = fit_shield(train, dnn, env, env.max_delta_a)
    save_shield(path, params, style, grid, (env.max_delta_a, *limited))
    return params
