"""The bundled OpenACC sample: loads as PAIRS at 10 Hz, is small, holds only the manual runs,
carries its CC BY 4.0 attribution, and its builder round-trips the reader's output."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from data_adapters import openacc, sample
from data_adapters.errors import MissingFileError
from data_adapters.schema import PAIRS, require_columns

FIXTURES = Path(__file__).parent / "fixtures" / "openacc"


def test_sample_loads_as_pairs_with_attribution():
    data = sample.read()
    pairs = data.pairs.collect()
    require_columns(pairs.schema, PAIRS, "sample")
    assert data.source == "sample" and data.hz == 10.0
    assert data.inputs[0].stat().st_size < 5_000_000
    assert "Open ACC Database" in data.attribution and "CC BY 4.0" in data.attribution
    assert "changes were made" in data.attribution
    assert sorted(pairs["recording_id"].unique()) == [name[:-4] for name in sample.MANUAL_RUNS]
    assert pairs["acc_mode"].unique().to_list() == ["manual"]
    assert (
        pairs.select(pl.col("ego_v", "lead_v", "gap", "ego_a").is_finite().all()).row(0)
        == (True,) * 4
    )


def test_sample_keeps_the_pairs_identity():
    pairs = sample.read().pairs.collect()
    np.testing.assert_allclose(
        pairs["lead_x"] - pairs["ego_x"], pairs["gap"] + pairs["ego_length"], atol=1e-5
    )


def test_build_round_trips_the_reader(tmp_path):
    out = sample.build(FIXTURES, tmp_path / "s.parquet", names=("handling_part40_cut.csv",))
    stored = pl.read_parquet(out)
    expected = openacc.read(FIXTURES / "handling_part40_cut.csv").pairs.collect()
    assert stored.schema["gap"] == pl.Float32 and stored.schema["ego_x"] == pl.Float64
    assert stored.height == expected.height
    np.testing.assert_allclose(stored["gap"], expected["gap"], rtol=1e-6)
    assert stored["vehicle_model"].to_list() == expected["vehicle_model"].to_list()


def test_build_names_a_missing_source(tmp_path):
    with pytest.raises(MissingFileError, match=r"handling_part22\.csv"):
        sample.build(tmp_path, tmp_path / "s.parquet")
    assert not (tmp_path / "s.parquet").exists()
