"""DNN regressor: learns a known function, early stopping, save/load identity, clear errors for bad
files; trace and row splits."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest
import torch

from aa_viz.config import REGRESSOR_PRESETS, RegressorConfig, regressor_preset
from aa_viz.data.splits import split_rows, split_traces, with_split
from aa_viz.errors import ModelFileError, OptionError
from aa_viz.predictors.regressor import FEATURES, Regressor, train_regressor

TINY = RegressorConfig(
    hidden=(32, 32, 16), dropout=(0.0, 0.0, 0.0), lr=5e-3, batch_size=32, max_epochs=20, patience=5
)


def known_rows(n: int = 1600, seed: int = 0, noise: float = 0.05) -> pl.DataFrame:
    """a = 0.5 (lead_v - ego_v) - 0.1 (headway - 1.5) + N(0, noise^2); the other inputs are
    distractors."""
    rng = np.random.default_rng(seed)
    cols = {f: rng.uniform(-1.0, 1.0, n) for f in FEATURES}
    cols |= {
        "lead_v": rng.uniform(15, 30, n),
        "ego_v": rng.uniform(15, 30, n),
        "headway": rng.uniform(0.5, 3.0, n),
    }
    ego_a = (
        0.5 * (cols["lead_v"] - cols["ego_v"])
        - 0.1 * (cols["headway"] - 1.5)
        + noise * rng.standard_normal(n)
    )
    split = np.where(
        np.arange(n) % 20 < 13, "train", np.where(np.arange(n) % 20 < 16, "val", "test")
    )
    return pl.DataFrame({**cols, "ego_a": ego_a, "split": split})


@pytest.fixture(scope="module")
def trained():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    return train_regressor(known_rows(), TINY, style="normal", progress=False)


def test_learns_a_known_function(trained):
    model, history = trained
    test = known_rows().filter(pl.col("split") == "test")
    mae = float(np.abs(model.predict(test) - test["ego_a"].to_numpy()).mean())
    # Predicting the median gives an MAE of about 0.5 * E|lead_v - ego_v| = 0.5 * 15 / 3
    # = 2.5 m/s^2; the noise floor is 0.05 * sqrt(2 / pi) = 0.04. A fitted model must remove at
    # least 95 % of the error.
    baseline = float(np.abs(test["ego_a"] - test["ego_a"].median()).mean())
    assert baseline > 2.0
    assert mae < 0.05 * baseline
    assert model.meta["test_mae"] == pytest.approx(mae, rel=1e-4)
    assert history["epoch"].to_list() == list(range(1, history.height + 1))
    assert history["val_mae"][-1] < history["val_mae"][0]


def test_early_stopping_stops_after_patience_epochs_without_improvement():
    frozen = RegressorConfig(hidden=(8, 8, 8), lr=0.0, max_epochs=50, patience=3)
    _, history = train_regressor(known_rows(300), frozen, progress=False)
    assert (
        history.height == 1 + frozen.patience
    )  # epoch 1 sets the best; no later one improves by 0.001


def test_forward_applies_the_stored_scaler(trained):
    model, _ = trained
    x = torch.from_numpy(known_rows(16).select(FEATURES).to_numpy())
    with torch.no_grad():
        expected = model.net((x.float() - model.mean) / model.std).squeeze(-1)
        out64, out32 = model(x), model(x.float())
    assert out64.dtype == torch.float64 and out32.dtype == torch.float32 and out64.shape == (16,)
    torch.testing.assert_close(out32, expected)
    torch.testing.assert_close(out64.float(), expected)


def test_save_load_gives_identical_predictions(trained, tmp_path):
    model, _ = trained
    model.save(tmp_path / "dnn_normal")
    doc = json.loads((tmp_path / "dnn_normal.json").read_text())
    assert doc["features"] == list(FEATURES) and len(doc["meta"]["training_data_sha256"]) == 64
    loaded = Regressor.load(tmp_path / "dnn_normal.json")
    assert not loaded.training and loaded.cfg == model.cfg
    rows = known_rows(200, seed=3)
    np.testing.assert_array_equal(loaded.predict(rows), model.predict(rows))


def test_missing_corrupt_or_foreign_files_raise_model_file_error(trained, tmp_path):
    model, _ = trained
    with pytest.raises(ModelFileError, match="does not exist"):
        Regressor.load(tmp_path / "nothing.json")
    model.save(tmp_path / "m")
    (tmp_path / "m.safetensors").write_bytes(b"\x80\x04 not a tensor file")
    with pytest.raises(ModelFileError, match=r"m\.safetensors.*cannot be loaded"):
        Regressor.load(tmp_path / "m")
    (tmp_path / "f.json").write_text(json.dumps({"format": "someone-else", "weights": "f.pt"}))
    with pytest.raises(ModelFileError, match="not an aa-viz regressor"):
        Regressor.load(tmp_path / "f.json")
    (tmp_path / "g.json").write_text("{ not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        Regressor.load(tmp_path / "g.json")
    model.save(tmp_path / "h")
    doc = json.loads((tmp_path / "h.json").read_text())
    doc["features"] = doc["features"][::-1]
    (tmp_path / "h.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="has features"):
        Regressor.load(tmp_path / "h.json")


def test_too_few_rows_is_an_option_error():
    with pytest.raises(OptionError, match="validation rows"):
        train_regressor(known_rows(40).with_columns(split=pl.lit("train")), TINY, progress=False)


def test_presets_follow_table_one():
    assert [REGRESSOR_PRESETS[s].hidden for s in ("aggressive", "normal", "conservative")] == [
        (256, 128, 64),
        (256, 256, 128),
        (256, 128, 64),
    ]
    assert {REGRESSOR_PRESETS[s].batch_size for s in ("normal", "conservative")} == {64}
    assert REGRESSOR_PRESETS["aggressive"].batch_size == 32
    assert regressor_preset("normal", "quick").max_epochs < regressor_preset("normal").max_epochs


def test_trace_split_is_deterministic_and_keeps_traces_whole():
    ids = [f"t{i:03d}" for i in range(100)]
    a, b = split_traces(ids, seed=7), split_traces(list(reversed(ids)), seed=7)
    assert a.equals(b)
    assert a["split"].value_counts().sort("split").rows() == [
        ("test", 20),
        ("train", 65),
        ("val", 15),
    ]
    assert not a.equals(split_traces(ids, seed=8))
    rows = pl.DataFrame({"trace_id": np.repeat(ids, 5), "step": np.tile(np.arange(5), 100)})
    joined = with_split(rows, a)
    assert joined.group_by("trace_id").agg(pl.col("split").n_unique())["split"].max() == 1


def test_row_split_shares_and_determinism():
    rows = pl.DataFrame(
        {
            "trace_id": np.repeat([f"t{i}" for i in range(10)], 20),
            "step": np.tile(np.arange(20), 10),
        }
    )
    out = split_rows(rows, seed=1)
    assert out["split"].value_counts().sort("split").rows() == [
        ("test", 40),
        ("train", 130),
        ("val", 30),
    ]
    assert out.equals(split_rows(rows.reverse(), seed=1))
    assert out.group_by("trace_id").agg(pl.col("split").n_unique())["split"].max() > 1


def test_bad_fractions_are_an_option_error():
    with pytest.raises(OptionError, match="summing to 1"):
        split_traces(["a", "b"], fractions=(0.5, 0.5, 0.5))
