"""Hand-built ROLLOUT, lengths, TRACKS and tags tables (values simple enough to check by hand) and
.rrd read-back helpers, shared by the recording, scene and replay tests."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
from rerun.chunk import RrdReader

from data_adapters.schema import ROLLOUT, TRACKS

RERUN = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
TRACE_A = "highd:01:0001:0"
TRACE_B = "highd:01:0002:0"
EGO_LENGTH, LEAD_LENGTH = 4.0, 5.0

# trace A: gaps [m] per controller at ego_v = 20 m/s (headway = gap / 20)
GAPS_A = {
    "human": [30.0, 30.0, 30.0, 30.0, 30.0, 30.0],
    "dnn": [25.0, 10.0, -0.5, 3.0, 5.0, 6.0],  # violation from step 1, collision at step 2
    "cdrl": [25.0, 18.0, 15.0, 22.0, 19.0],  # violations start at steps 1 and 4; ends a step early
}


def _controller(trace: str, style: str, controller: str, gaps: list[float]) -> pl.DataFrame:
    step = np.arange(len(gaps))
    t = step * 0.08
    gap = np.asarray(gaps)
    lead_x = 50.0 + 20.0 * t
    headway = gap / 20.0
    agent = controller in ("cdrl", "ego_drl")
    return pl.DataFrame(
        {
            "trace_id": trace,
            "controller": controller,
            "style": style,
            "step": step,
            "t": t,
            "ego_x": lead_x - gap - (EGO_LENGTH + LEAD_LENGTH) / 2,
            "ego_v": 20.0,
            "ego_a": 0.1 * step,
            "lead_x": lead_x,
            "lead_v": 20.0 + 0.5 * step,
            "lead_a": 0.0,
            "gap": gap,
            "headway": headway,
            "jerk": 0.0,
            "reward_human": None if controller == "human" else -0.01 * step,
            "reward_comfort": 0.9,
            "cost": (headway < 1.0).astype(float),
            "lagrange": 0.1 * step if agent else None,
        }
    ).select([pl.col(c).cast(d) for c, d in ROLLOUT.items()])


def rollouts() -> pl.DataFrame:
    """Trace A with human, dnn and cdrl rollouts (6, 6 and 5 steps); trace B with human only (4)."""
    parts = [_controller(TRACE_A, "normal", c, g) for c, g in GAPS_A.items()]
    parts.append(_controller(TRACE_B, "aggressive", "human", [20.0, 21.0, 22.0, 23.0]))
    return pl.concat(parts)


def lengths() -> pl.DataFrame:
    return pl.DataFrame(
        {"trace_id": [TRACE_A, TRACE_B], "ego_length": EGO_LENGTH, "lead_length": LEAD_LENGTH}
    )


def trace_styles() -> pl.DataFrame:
    return pl.DataFrame(
        {
            "trace_id": [TRACE_A, TRACE_B],
            "n_steps": [6, 4],
            "share_aggressive": [0.1, 0.7],
            "share_normal": [0.6, 0.2],
            "share_conservative": [0.3, 0.1],
            "label": ["normal", "aggressive"],
        }
    )


def tracks() -> pl.DataFrame:
    """Recording 01 at 25 Hz, frames 0-9: vehicle 1 (lane 2, y 1.75) behind vehicle 2 (lane 2),
    vehicle 3 (truck, lane 3, y 5.25) only in frames 5-9; x = x0 + 30 t."""
    rows = []
    for vid, x0, y, lane, frames, cls in (
        (1, 0.0, 1.75, 2, range(10), "car"),
        (2, 40.0, 1.75, 2, range(10), "car"),
        (3, 10.0, 5.25, 3, range(5, 10), "truck"),
    ):
        for f in frames:
            rows.append(
                {
                    "recording_id": "01",
                    "vehicle_id": vid,
                    "frame": f,
                    "t": f / 25,
                    "x": x0 + 30 * f / 25,
                    "y": y,
                    "v": 30.0,
                    "a": 0.0,
                    "length": 12.0 if cls == "truck" else 4.0,
                    "width": 2.0,
                    "lane_id": lane,
                    "leader_id": 2 if vid == 1 else None,
                    "vehicle_class": cls,
                }
            )
    return pl.DataFrame(rows).select([pl.col(c).cast(d) for c, d in TRACKS.items()])


def tags() -> pl.DataFrame:
    """Vehicle 1's car-following samples at t = 0.02, 0.10, ..., 0.34 s: aggressive before 0.2 s,
    then normal (offset by 0.02 s so that no track frame is equally near two samples)."""
    t = 0.02 + np.arange(5) * 0.08
    return pl.DataFrame(
        {
            "recording_id": "01",
            "trace_id": "sample:01:0001:0",
            "follower_id": 1,
            "leader_id": 2,
            "t": t,
            "is_aggressive": t < 0.2,
            "is_normal": t >= 0.2,
            "is_conservative": False,
            "rule": "r",
        }
    )


def read_rrd(path: Path) -> dict[str, dict[str, list]]:
    """Temporal data of the first recording in `path`: entity -> column (timelines and components,
    e.g. "step", "Scalars:scalars") -> values in row order, chunks of one entity concatenated."""
    out: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).store().stream().to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        entity = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name != "rerun.controls.RowId":
                entity.setdefault(name, []).extend(batch.column(name).to_pylist())
    for entity in out.values():
        order = np.argsort(
            entity.get("step", entity.get("frame", entity.get("episode"))), kind="stable"
        )
        for name in entity:
            entity[name] = [entity[name][i] for i in order]
    return out


def read_static(path: Path) -> dict[str, dict[str, list]]:
    """Static data of the first recording: entity -> component -> values."""
    out: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).store().stream().to_chunks():
        if chunk.is_static:
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name != "rerun.controls.RowId":
                    out.setdefault(chunk.entity_path, {})[name] = batch.column(name).to_pylist()
    return out


def verify(path: Path) -> None:
    """`rerun rrd verify` must accept the file."""
    res = subprocess.run(
        [RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
