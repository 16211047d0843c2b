"""Predictor benchmarks on CPU: DNN regressor training and inference, IDM-MAE calibration, and
batched closed-loop rollouts against a per-trace Python loop.

The regressor is Table I's "normal" network (training samples/s, inference rows/s); the
calibration runs on 1 M rows; the rollout steps/s are batched over all test traces against the
loop (same IDM, same Eq. 12; the ratio is printed last). Times are CPU seconds of this process
(one thread), so other work on a shared machine does not count against it.

Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_predictors.py [--rows 1000000]"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import polars as pl
import torch

from aa_viz.config import STYLES, CalibrationConfig, regressor_preset, replace
from aa_viz.data.batches import batch_traces
from aa_viz.data.splits import split_traces
from aa_viz.driving.drive import drive
from aa_viz.predictors.calibrate import fit_open_loop
from aa_viz.predictors.controllers import idm_controller
from aa_viz.predictors.idm import IDM_PRESETS, IDMParams
from aa_viz.predictors.regressor import Regressor, feature_matrix, train_regressor
from aa_viz.predictors.synthetic_traces import idm_tags

DT = 0.08


def python_loop_trace(lead_x, lead_v, ego_x, ego_v, length, p: IDMParams) -> list[float]:
    """One trace, plain Python floats: IDM (the same formula as aa_viz.predictors.idm) then
    Eq. 12."""
    gaps = []
    for k in range(len(lead_x)):
        gap = lead_x[k] - ego_x - length
        s_star = p.s0 + max(
            0.0, ego_v * p.T + ego_v * (ego_v - lead_v[k]) / (2.0 * math.sqrt(p.a * p.b))
        )
        a = p.a * (1.0 - (ego_v / p.v0) ** p.delta - (s_star / max(gap, 0.1)) ** 2)
        a = max(-ego_v / DT, min(4.0, max(-4.0, a)))
        gaps.append(gap)
        ego_x, ego_v = ego_x + ego_v * DT + 0.5 * a * DT * DT, max(ego_v + a * DT, 0.0)
    return gaps


def bench_regressor(tags: pl.DataFrame) -> None:
    cfg = replace(regressor_preset("normal"), max_epochs=1, max_train_rows=50_000, patience=1)
    rows = (
        tags.drop_nulls()
        .head(80_000)
        .with_columns(
            split=pl.when(pl.int_range(pl.len()) % 8 == 0)
            .then(pl.lit("val"))
            .otherwise(pl.lit("train"))
        )
    )
    start = time.process_time()
    model, _ = train_regressor(rows, cfg, style="normal", progress=False)
    seconds = time.process_time() - start
    print(
        "regressor training (256-256-128, batch 64): "
        f"{model.meta['rows']['train'] / seconds:,.0f} samples/s"
    )
    x = torch.from_numpy(feature_matrix(tags.drop_nulls().head(500_000)))
    model = Regressor(cfg, x.mean(0), x.std(0)).eval()
    with torch.no_grad():
        model(x[:1000])
        start = time.process_time()
        for chunk in x.split(65536):
            model(chunk)
    print(f"regressor inference: {len(x) / (time.process_time() - start):,.0f} rows/s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=1_000_000)
    args = parser.parse_args()
    print(f"torch threads: {torch.get_num_threads()}")
    steps = 500
    normal = dict.fromkeys(STYLES, IDM_PRESETS["normal"])
    tags, _ = idm_tags(
        n_traces=max(3, args.rows // steps), steps=steps, noise=0.1, seed=0, params=normal
    )
    print(
        f"synthetic rows driven by the normal IDM preset, ego_a noise sd 0.1 m/s^2: {tags.height:,}"
    )
    bench_regressor(tags)

    start = time.process_time()
    cal = fit_open_loop("idm", tags, CalibrationConfig(), progress=False)
    print(
        f"IDM-MAE calibration on {cal.n:,} rows: {time.process_time() - start:.1f} s "
        f"(MAE {cal.loss:.4f} m/s^2, noise floor 0.0798; {cal.params})"
    )

    splits = split_traces(tags["trace_id"].unique())
    ids = splits.filter(pl.col("split") == "test")["trace_id"].to_list()
    batch = batch_traces(tags, ids)
    p = IDM_PRESETS["normal"]
    start = time.process_time()
    track = drive(batch, idm_controller(p), DT)
    batched = batch.n * batch.steps / (time.process_time() - start)
    n_loop = min(batch.n, 40)
    arrays = {
        k: batch[k].numpy()
        for k in ("lead_x", "lead_v", "ego_x", "ego_v", "lead_length", "ego_length")
    }
    start = time.process_time()
    loop_gaps = [
        python_loop_trace(
            arrays["lead_x"][i].tolist(),
            arrays["lead_v"][i].tolist(),
            float(arrays["ego_x"][i, 0]),
            float(arrays["ego_v"][i, 0]),
            0.5 * float(arrays["lead_length"][i, 0] + arrays["ego_length"][i, 0]),
            p,
        )
        for i in range(n_loop)
    ]
    looped = n_loop * batch.steps / (time.process_time() - start)
    np.testing.assert_allclose(np.array(loop_gaps), track["gap"][:n_loop].numpy(), atol=1e-6)
    print(f"closed-loop rollout, batched over all {batch.n} test traces: {batched:,.0f} steps/s")
    print(
        f"closed-loop rollout, per-trace Python loop ({n_loop} traces, same trajectories): "
        f"{looped:,.0f} steps/s"
    )
    print(f"{batched / looped:.1f}x")


if __name__ == "__main__":
    main()
