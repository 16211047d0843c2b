"""IDM-MAE / Gipps calibration: recovers known IDM parameters from noisy IDM-driven data (open and
closed loop), improves Gipps, and reads back its JSON, rejecting corrupt or foreign files."""

from __future__ import annotations

import json

import polars as pl
import pytest
import torch

from aa_viz.config import CalibrationConfig
from aa_viz.data.batches import batch_traces
from aa_viz.errors import ModelFileError, OptionError
from aa_viz.predictors.calibrate import (
    closed_loop_loss,
    fit_closed_loop,
    fit_open_loop,
    load_calibration,
    open_loop_loss,
    save_calibration,
)
from aa_viz.predictors.gipps import GippsParams
from aa_viz.predictors.idm import IDMParams
from aa_viz.predictors.synthetic_traces import idm_tags

TRUE = IDMParams(v0=30.0, T=1.2, s0=3.0, a=1.4, b=2.0)
FAST = CalibrationConfig(population=24, generations=30, polish_iterations=200)


def tensors(rows: pl.DataFrame) -> dict[str, torch.Tensor]:
    return {
        c: torch.from_numpy(rows[c].to_numpy(writable=True))
        for c in ("ego_v", "gap", "rel_v", "ego_a")
    }


@pytest.fixture(scope="module")
def rows():
    tags, _ = idm_tags(
        n_traces=12,
        steps=200,
        noise=0.1,
        seed=5,
        params=dict.fromkeys(("aggressive", "normal", "conservative"), TRUE),
    )
    return tags


def test_open_loop_recovers_known_idm_parameters(rows):
    cal = fit_open_loop("idm", rows, FAST, progress=False)
    p = cal.params
    assert p.T == pytest.approx(TRUE.T, abs=0.05) and p.a == pytest.approx(TRUE.a, abs=0.1)
    assert p.b == pytest.approx(TRUE.b, abs=0.3) and p.s0 == pytest.approx(TRUE.s0, abs=0.5)
    assert p.v0 == pytest.approx(TRUE.v0, abs=2.0)
    # the noise has sd 0.1, so E|noise| = 0.1 sqrt(2 / pi) = 0.0798 is the floor the fit must reach
    assert cal.loss == pytest.approx(0.0798, abs=0.01) and cal.n == rows.height


def test_open_loop_loss_is_vectorised_over_a_population(rows):
    cols = tensors(rows)
    loss = open_loop_loss("idm", cols, chunk_cells=1000)  # chunks must not change the result
    pop = [[30.0, 1.2, 3.0, 1.4, 2.0], [33.3, 1.5, 2.0, 1.0, 1.5]]
    both = loss(pop)
    assert both.shape == (2,) and both[0] < both[1]
    assert both[1] == pytest.approx(open_loop_loss("idm", cols)([pop[1]])[0], rel=1e-12)


def test_gipps_fit_beats_its_defaults(rows):
    cal = fit_open_loop("gipps", rows, FAST, progress=False)
    assert isinstance(cal.params, GippsParams)
    cols = tensors(rows)
    d = GippsParams()
    default_loss = open_loop_loss("gipps", cols)([[d.v0, d.tau, d.s0, d.a, d.b, d.b_lead]])[0]
    assert cal.loss < 0.5 * default_loss


def test_closed_loop_recovers_spacing(rows):
    batch = batch_traces(rows.filter(pl.col("step") < 120))
    cfg = CalibrationConfig(population=16, generations=20, polish_iterations=40, search_traces=4)
    cal = fit_closed_loop("idm", batch, cfg, progress=False)
    assert cal.objective == "closed_loop" and cal.n == 4
    # the recorded gaps are noise-free, so the true parameters score 0 m; the defaults score metres
    d = IDMParams()
    loss = closed_loop_loss("idm", batch)
    default, truth = loss([[d.v0, d.T, d.s0, d.a, d.b], [TRUE.v0, TRUE.T, TRUE.s0, TRUE.a, TRUE.b]])
    assert truth == pytest.approx(0.0, abs=1e-9) and default > 0.5
    assert cal.loss < 0.25 * default


def test_json_round_trip_and_bad_files(rows, tmp_path):
    cal = fit_open_loop(
        "idm",
        rows,
        CalibrationConfig(population=8, generations=2, polish_iterations=0),
        progress=False,
    )
    path = save_calibration(tmp_path / "idm_mae_normal.json", cal, "normal")
    assert load_calibration(path) == cal
    with pytest.raises(ModelFileError, match="does not exist"):
        load_calibration(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        load_calibration(tmp_path / "bad.json")
    (tmp_path / "foreign.json").write_text(json.dumps({"v0": 30}))
    with pytest.raises(ModelFileError, match="not an aa-viz calibration"):
        load_calibration(tmp_path / "foreign.json")
    doc = json.loads(path.read_text())
    doc["params"]["colour"] = "red"
    (tmp_path / "extra.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="bad fields"):
        load_calibration(tmp_path / "extra.json")


def test_unknown_model_is_an_option_error(rows):
    with pytest.raises(OptionError, match="cannot be calibrated"):
        fit_open_loop("ovm", rows, FAST, progress=False)
