"""Benchmark of `aa_viz.sinks.rollout_recording.record_rollouts`: time and file size to record
100 traces x 7 controllers, and whole-series `send_columns` against row-by-row `rr.log`.

Both write the same content; the ratio is printed last, and row-by-row is measured on --compare
traces to keep the run short.

Usage: .venv/bin/python benchmarks/bench_record.py [--traces 100] [--steps 250] [--compare 10]"""

from __future__ import annotations

import argparse
import tempfile
import time
from itertools import product
from pathlib import Path

import numpy as np
import polars as pl
import rerun as rr

from aa_viz.sinks.palette import CONTROLLER_COLORS, hex_to_rgb
from aa_viz.sinks.rerun_streams import entity_part, log_lanes, markdown, rrd_stream
from aa_viz.sinks.rollout_recording import (
    SERIES,
    record_rollouts,
    rollout_blueprint,
    trace_events,
    trace_info,
    trace_view,
)
from aa_viz.sinks.scene import scene_from_rollouts
from data_adapters.schema import CONTROLLERS, ROLLOUT, STYLES

DT = 0.08


def synthetic_rollouts(n_traces: int, steps: int, seed: int = 0) -> pl.DataFrame:
    """`n_traces` traces x 7 controllers x `steps` steps in the ROLLOUT schema: a leader at ~25 m/s
    with random accelerations, each controller's gap a random walk around 30 m."""
    rng = np.random.default_rng(seed)
    n = n_traces * len(CONTROLLERS) * steps
    trace = np.repeat(np.arange(n_traces), len(CONTROLLERS) * steps)
    controller = np.tile(np.repeat(np.arange(len(CONTROLLERS)), steps), n_traces)
    step = np.tile(np.arange(steps), n_traces * len(CONTROLLERS))
    t = step * DT
    lead_v = 25.0 + rng.normal(0, 0.3, n)
    gap = 30.0 + np.cumsum(rng.normal(0, 0.3, (n // steps, steps)), axis=1).reshape(-1)
    ego_v = lead_v + rng.normal(0, 0.5, n)
    lead_x = 100.0 + 25.0 * t
    frame = pl.DataFrame(
        {
            "trace_id": [f"bench:01:{i:05d}:0" for i in trace],
            "controller": np.array(CONTROLLERS)[controller],
            "style": np.array(STYLES)[trace % 3],
            "step": step,
            "t": t,
            "ego_x": lead_x - gap - 4.5,
            "ego_v": ego_v,
            "ego_a": rng.normal(0, 0.5, n),
            "lead_x": lead_x,
            "lead_v": lead_v,
            "lead_a": rng.normal(0, 0.4, n),
            "gap": gap,
            "headway": gap / ego_v,
            "jerk": rng.normal(0, 1, n),
            "reward_human": rng.normal(-0.1, 0.05, n),
            "reward_comfort": rng.uniform(0.5, 1, n),
            "cost": (gap / ego_v < 1.0).astype(float),
            "lagrange": np.where(controller >= 5, rng.uniform(0, 1, n), np.nan),
        }
    )
    return frame.with_columns(pl.col("lagrange").fill_nan(None)).select(
        [pl.col(c).cast(d) for c, d in ROLLOUT.items()]
    )


def record_row_by_row(
    rollouts: pl.DataFrame, lengths: pl.DataFrame, trace_ids: list[str], path: Path
) -> None:
    """The baseline: the same entities and values as record_rollouts, one `rr.log` per step."""
    scenes = {t: scene_from_rollouts(rollouts, lengths, t) for t in trace_ids}
    blueprint = rollout_blueprint([trace_view(t, scenes[t]) for t in trace_ids])
    with rrd_stream(path, "row-by-row", blueprint, "row-by-row") as rec:
        for trace_id in trace_ids:
            root = f"/{entity_part(trace_id)}"
            rows = rollouts.filter(pl.col("trace_id") == trace_id).sort("controller", "step")
            boxes = scenes[trace_id].boxes
            for b in boxes.iter_rows(named=True):
                controller, part = b["vehicle"].split("/")
                rec.set_time("step", sequence=b["frame"])
                rec.set_time("time", duration=b["t"])
                rec.log(
                    f"{root}/road/{controller}/{part}",
                    rr.Boxes2D(
                        centers=[b["x"], b["y"]], half_sizes=[b["length"] / 2, b["width"] / 2]
                    ),
                )
            for r in rows.iter_rows(named=True):
                rec.set_time("step", sequence=r["step"])
                rec.set_time("time", duration=r["t"])
                rec.log(
                    f"{root}/road/{r['controller']}/gap",
                    rr.Arrows2D(
                        origins=[r["ego_x"] - r["lead_x"] + 2.0, 0.0], vectors=[r["gap"], 0.0]
                    ),
                )
                for key, column, _ in SERIES:
                    if r[column] is not None:
                        rec.log(f"{root}/series/{key}/{r['controller']}", rr.Scalars(r[column]))
            for r in rows.unique("step", keep="first").iter_rows(named=True):
                rec.set_time("step", sequence=r["step"])
                rec.set_time("time", duration=r["t"])
                rec.log(f"{root}/series/headway/omega", rr.Scalars(1.0))
                rec.log(f"{root}/series/speed/lead", rr.Scalars(r["lead_v"]))
            for e in trace_events(rows, 1.0).iter_rows(named=True):
                rec.set_time("step", sequence=e["frame"])
                rec.set_time("time", duration=e["t"])
                rec.log(f"{root}/events", rr.TextLog(e["text"], level=e["level"]))
            for (key, _, _), controller in product(SERIES, CONTROLLERS):
                rec.log(
                    f"{root}/series/{key}/{controller}",
                    rr.SeriesLines(
                        colors=[hex_to_rgb(CONTROLLER_COLORS[controller])], names=[controller]
                    ),
                    static=True,
                )
            log_lanes(rec, f"{root}/road/lanes", scenes[trace_id].lanes)
            markdown(
                rec,
                f"{root}/info",
                trace_info(trace_id, rows["style"][0], None, None, list(CONTROLLERS)),
            )


def timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--traces", type=int, default=100)
    parser.add_argument(
        "--steps", type=int, default=250, help="steps per rollout (250 x 0.08 s = 20 s)"
    )
    parser.add_argument(
        "--compare", type=int, default=10, help="traces for the send_columns vs rr.log comparison"
    )
    args = parser.parse_args()
    rollouts = synthetic_rollouts(args.traces, args.steps)
    ids = rollouts["trace_id"].unique(maintain_order=True).to_list()
    lengths = pl.DataFrame({"trace_id": ids, "ego_length": 4.0, "lead_length": 5.0})
    with tempfile.TemporaryDirectory() as tmp:
        # A first, small recording pays the one-time imports outside the measurement.
        record_rollouts(rollouts, lengths, ids[:1], Path(tmp) / "warm-up.rrd", key="bench")
        full = Path(tmp) / "full.rrd"
        seconds = timed(lambda: record_rollouts(rollouts, lengths, ids, full, key="bench"))
        print(
            f"record_rollouts: {args.traces} traces x {len(CONTROLLERS)} controllers "
            f"x {args.steps} steps ({rollouts.height:,} rollout rows): {seconds:.2f} s, "
            f"{full.stat().st_size / 2**20:.1f} MiB"
        )
        part = ids[: args.compare]
        columns = timed(
            lambda: record_rollouts(rollouts, lengths, part, Path(tmp) / "c.rrd", key="bench")
        )
        rows = timed(record_row_by_row, rollouts, lengths, part, Path(tmp) / "r.rrd")
        print(
            f"same content, {len(part)} traces: send_columns {columns:.2f} s "
            f"({(Path(tmp) / 'c.rrd').stat().st_size / 2**20:.1f} MiB), "
            f"row-by-row rr.log {rows:.2f} s "
            f"({(Path(tmp) / 'r.rrd').stat().st_size / 2**20:.1f} MiB)"
        )
        print(f"send_columns speed-up over row-by-row logging: {rows / columns:.1f}x")


if __name__ == "__main__":
    main()
