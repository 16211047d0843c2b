"""The acceleration predictors as closed-loop controllers: IDM, Gipps and a style's DNN regressor,
each a function from the driving state to an acceleration [m/s^2] (aa_viz.driving.drive)."""

from __future__ import annotations

import torch

from aa_viz.driving.drive import Controller, predict
from aa_viz.predictors.gipps import GippsParams, gipps_accel
from aa_viz.predictors.idm import IDMParams, idm_accel
from aa_viz.predictors.regressor import Regressor


def idm_controller(p: IDMParams) -> Controller:
    """IDM (aa_viz.predictors.idm) as a controller."""
    return lambda s: idm_accel(s["ego_v"], s["gap"], s["rel_v"], p)


def gipps_controller(p: GippsParams) -> Controller:
    """Gipps (aa_viz.predictors.gipps) as a controller."""
    return lambda s: gipps_accel(s["ego_v"], s["gap"], s["rel_v"], p)


def dnn_controller(model: Regressor) -> Controller:
    """A style's DNN regressor as a controller: Eq. (3) inputs from the state, no gradients."""
    model.eval()

    def act(s: dict[str, torch.Tensor]) -> torch.Tensor:
        return predict(model, s)

    return act
