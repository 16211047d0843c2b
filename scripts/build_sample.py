"""Maintainer script: rebuild data_adapters/data/openacc_sample.parquet from the OpenACC files.

Usage: .venv/bin/python scripts/build_sample.py [SRC_DIR]
(SRC_DIR defaults to ../shared/data/openacc_zalazone)."""

import sys
from pathlib import Path

from data_adapters.sample import SAMPLE_FILE, build

ROOT = Path(__file__).resolve().parent.parent
src = (
    Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT.parent / "shared" / "data" / "openacc_zalazone"
)
out = build(src, ROOT / "data_adapters" / "data" / SAMPLE_FILE)
print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
