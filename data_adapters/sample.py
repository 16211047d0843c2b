"""The bundled real sample: PAIRS from the four manually driven OpenACC ZalaZONE runs, shipped as
package data with its CC BY 4.0 attribution; the default dataset when none is given."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import polars as pl

from data_adapters import openacc
from data_adapters.bounds import PAIRS_BOUNDS, check_columns
from data_adapters.errors import MissingFileError
from data_adapters.io import atomic_path
from data_adapters.schema import PAIRS, PairData, conform

SAMPLE_FILE = "openacc_sample.parquet"
ATTRIBUTION_FILE = "ATTRIBUTION.md"

MANUAL_RUNS = (
    "handling_part22.csv",
    "handling_part26.csv",
    "handling_part35.csv",
    "handling_part40.csv",
)
"""The campaign files whose header says ACC,0: the whole run driven manually (PROVENANCE.md)."""

FLOAT32 = ("ego_v", "ego_a", "ego_length", "lead_v", "lead_a", "lead_length", "gap")
"""Columns stored as Float32 (GNSS speeds and gaps carry far less than 7 significant digits);
t, ego_x and lead_x stay Float64 so that lead_x - ego_x = gap + length holds to 1e-6 m."""


def build(src_dir: str | Path, out: str | Path, names: tuple[str, ...] = MANUAL_RUNS) -> Path:
    """Read the campaign files `names` in `src_dir` with the OpenACC reader and write their pairs
    to `out` (Parquet, zstd) atomically. Maintainers run it via scripts/build_sample.py."""
    src = Path(src_dir)
    parts = [openacc.read(src / name).pairs for name in names]
    table = pl.concat(parts).with_columns(pl.col(FLOAT32).cast(pl.Float32)).collect()
    with atomic_path(out) as tmp:
        table.write_parquet(tmp, compression="zstd", compression_level=19, statistics=False)
    return Path(out)


def read() -> PairData:
    """The bundled sample as PairData (source "sample", 10 Hz, attribution from ATTRIBUTION.md)."""
    data = resources.files("data_adapters") / "data"
    sample, attribution = data / SAMPLE_FILE, data / ATTRIBUTION_FILE
    if not sample.is_file() or not attribution.is_file():
        raise MissingFileError(
            f"package data data_adapters/data/{SAMPLE_FILE}",
            "is not installed",
            "reinstall aa-viz, or rebuild it with scripts/build_sample.py",
        )
    with resources.as_file(sample) as path:
        pairs = pl.read_parquet(path)
        inputs = (Path(path),)
    check_columns(
        pairs,
        PAIRS_BOUNDS,
        lambda row, name: f"package data data_adapters/data/{SAMPLE_FILE}: column {name!r}",
        lambda *_: "reinstall aa-viz, or rebuild the sample with scripts/build_sample.py",
    )
    return PairData(
        pairs=conform(pairs.lazy(), PAIRS),
        source="sample",
        hz=openacc.HZ,
        inputs=inputs,
        attribution=attribution.read_text(encoding="utf-8"),
    )
