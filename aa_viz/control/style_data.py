"""A style's traces and regressor from a run folder, for training and evaluating its agents: the
traces labelled with the style in each split (paper Sec. IV-D), with a documented fallback."""

from __future__ import annotations

from torch import nn

from aa_viz.data import splits
from aa_viz.data.batches import TraceBatch, batch_traces
from aa_viz.predictors.shield import ShieldParams
from aa_viz.runs import Run


def style_trace_ids(
    run: Run, style: str, needed_by: str = "aa-viz train-agents"
) -> dict[str, list[str]]:
    """Trace ids per split ("train", "val", "test") for `style` (see
    aa_viz.data.splits.style_trace_ids)."""
    return splits.style_trace_ids(
        run.read("splits", needed_by), run.read("trace_styles", needed_by), style
    )


def style_batches(
    run: Run, style: str, needed_by: str = "aa-viz train-agents"
) -> dict[str, TraceBatch]:
    """The style's traces per split as padded batches (see style_trace_ids)."""
    following = run.scan("following", needed_by)
    return {
        split: batch_traces(following, ids)
        for split, ids in style_trace_ids(run, style, needed_by).items()
    }


def load_regressor(run: Run, style: str) -> nn.Module:
    """The style's DNN regressor `<run>/models/dnn_<style>.safetensors` (written by
    train-regressors)."""
    from aa_viz.predictors.regressor import Regressor

    return Regressor.load(run.path / "models" / f"dnn_{style}.safetensors")


def load_style_shield(run: Run, style: str) -> ShieldParams:
    """The style's shield parameters fitted within the agents' action-change limit
    (aa_viz.predictors.style_predictors.style_shield): what an agent with EnvConfig.action_space
    "shielded_residual" acts on."""
    from aa_viz.predictors.style_predictors import style_shield

    return style_shield(run, style, load_regressor(run, style), within_limit=True)
