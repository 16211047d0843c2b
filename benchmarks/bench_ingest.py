"""Benchmark of ingest: raw highD-format CSV (synthetic, full highD scale by default) to
following.parquet with the library, against a pandas reference.

The reference reads data the way the official highD tools do (pandas.read_csv, then a per-track
groupby). Each side runs in its own child process so its time and peak RSS are its own. Prints the
figures, then the ratio pandas / ours last.

    .venv/bin/python benchmarks/bench_ingest.py                      # 60 recordings, ~13 M rows
    .venv/bin/python benchmarks/bench_ingest.py --recordings 2 --scale 0.2   # a quick run
"""

from __future__ import annotations

import argparse
import hashlib
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CACHE = Path(__file__).resolve().parent / ".cache"
SIDES = {
    "ours": "ours: CSV -> following.parquet (highd + following, polars)",
    "pandas": "pandas reference (read_csv + per-track groupby)",
    "ingest": "aa-viz ingest end to end (+ tracks.parquet, input hashes)",
}


# --- data --------------------------------------------------------------------------------
def synthetic_data(recordings: int, scale: float, cache: Path) -> tuple[Path, float]:
    """Folder of synthetic highD recordings for (recordings, scale), generated once and cached;
    returns it and the seconds spent generating (0 when cached)."""
    from data_adapters import synthetic, traffic_sim
    from data_adapters.io import write_text_atomic
    from data_adapters.synthetic import SyntheticConfig, generate

    cfg = SyntheticConfig(n_recordings=recordings, duration_s=300.0 * scale)
    code = b"".join(Path(m.__file__).read_bytes() for m in (synthetic, traffic_sim))
    folder = cache / f"synthetic-{hashlib.sha256(repr(cfg).encode() + code).hexdigest()[:12]}"
    if (folder / "complete.json").is_file():
        return folder, 0.0
    start = time.perf_counter()
    generate(folder, cfg, progress=True)
    write_text_atomic(folder / "complete.json", json.dumps({"config": repr(cfg)}))
    return folder, time.perf_counter() - start


# --- the library -------------------------------------------------------------------------
def run_ours(folder: Path, out: Path) -> dict:
    from aa_viz.data.extract import extract_batches
    from aa_viz.data.ingest import read_highd_batches

    following = extract_batches(read_highd_batches(folder, keep_tracks=False)).following
    following.write_parquet(out / "following.parquet")
    return {"rows": following.height, "traces": following["trace_id"].n_unique()}


def run_ingest(folder: Path, out: Path) -> dict:
    from aa_viz.data.ingest import ingest

    run = ingest(source="highd", path=folder, out=out / "run")
    summary = run.last_step("ingest")["summary"]
    return {"rows": summary["rows"], "traces": summary["traces"]}


# --- the pandas reference ----------------------------------------------------------------
def _pandas_piece(ego: dict, lead: dict, lo: int, hi: int, ratio: int, cfg, hz: float):
    """One trace (rows lo:hi of the follower, one leader, all fast) resampled every `ratio`
    frames, with gap, headway, rel_v and lags; None when shorter than cfg.min_duration_s."""
    import pandas as pd

    rows = np.arange(lo, hi, ratio)
    if len(rows) < 3 or (rows[-1] - rows[2]) / hz < cfg.min_duration_s - 1e-9:
        return None
    li = ego["frame"][rows] - lead["frame"][0]
    out = pd.DataFrame(
        {
            "t": (ego["frame"][rows] - 1) / hz,
            "ego_x": ego["x"][rows],
            "ego_v": ego["v"][rows],
            "ego_a": ego["a"][rows],
            "lead_x": lead["x"][li],
            "lead_v": lead["v"][li],
            "lead_a": lead["a"][li],
        }
    )
    out["gap"] = out["lead_x"] - out["ego_x"] - (ego["length"] + lead["length"]) / 2
    out["headway"] = out["gap"] / out["ego_v"]
    out["rel_v"] = out["lead_v"] - out["ego_v"]
    for k in (1, 2):
        out[f"lead_a_lag{k}"] = out["lead_a"].shift(k)
        out[f"lead_v_lag{k}"] = out["lead_v"].shift(k)
    out = out.iloc[2:].reset_index(drop=True)
    out.insert(0, "step", np.arange(len(out), dtype=np.int32))
    return out


def _pandas_track(ego: dict, tracks: dict, cfg, hz: float) -> list:
    """Traces of one follower: runs of one leader at speed >= min_speed, cut to the frames where
    that leader is in view."""
    prec, frame = ego["precedingId"], ego["frame"]
    ok = (prec != 0) & (ego["v"] >= cfg.min_speed)
    same = ok[1:] & ok[:-1] & (prec[1:] == prec[:-1])
    starts = np.flatnonzero(ok & ~np.concatenate([[False], same]))
    ends = np.flatnonzero(ok & ~np.concatenate([same, [False]])) + 1
    ratio = round(cfg.dt * hz)
    out = []
    for lo, hi in zip(starts, ends, strict=True):
        lead = tracks.get(prec[lo])
        if lead is None:
            continue
        lo = max(lo, lo + lead["frame"][0] - frame[lo])
        hi = min(hi, hi + lead["frame"][-1] - frame[hi - 1])
        piece = _pandas_piece(ego, lead, lo, hi, ratio, cfg, hz) if hi > lo else None
        if piece is not None:
            out.append(piece.assign(leader_id=prec[lo], lead_length=lead["length"]))
    return out


def _pandas_recording(folder: Path, rec: str, cfg) -> list:
    import pandas as pd

    raw = pd.read_csv(folder / f"{rec}_tracks.csv")
    meta = pd.read_csv(folder / f"{rec}_tracksMeta.csv").set_index("id")
    hz = float(pd.read_csv(folder / f"{rec}_recordingMeta.csv")["frameRate"].iloc[0])
    tracks = {}
    for vid, g in raw.groupby("id", sort=True):  # as the highD tools: one dict of arrays per track
        sign = -1.0 if meta.at[vid, "drivingDirection"] == 1 else 1.0
        tracks[vid] = {
            "frame": g["frame"].to_numpy(),
            "precedingId": g["precedingId"].to_numpy(),
            "x": sign * (g["x"].to_numpy() + g["width"].to_numpy() / 2),
            "v": sign * g["xVelocity"].to_numpy(),
            "a": sign * g["xAcceleration"].to_numpy(),
            "length": float(g["width"].iloc[0]),
        }
    out = []
    for vid, ego in tracks.items():
        if (
            meta.at[vid, "class"].lower() not in cfg.vehicle_classes
            or meta.at[vid, "numLaneChanges"] > 0
        ):
            continue
        for k, piece in enumerate(_pandas_track(ego, tracks, cfg, hz)):
            out.append(
                piece.assign(
                    recording_id=rec,
                    trace_id=f"highd:{rec}:{vid:04d}:{k}",
                    follower_id=vid,
                    ego_length=ego["length"],
                    vehicle_class="car",
                )
            )
    return out


def run_pandas(folder: Path, out: Path) -> dict:
    import pandas as pd

    from aa_viz.config import FollowingConfig

    cfg = FollowingConfig()
    recs = sorted(p.name.removesuffix("_tracks.csv") for p in folder.glob("*_tracks.csv"))
    following = pd.concat(
        [piece for rec in recs for piece in _pandas_recording(folder, rec, cfg)], ignore_index=True
    )
    following.to_parquet(out / "following.parquet")
    return {"rows": len(following), "traces": following["trace_id"].nunique()}


# --- driver ------------------------------------------------------------------------------
def child(side: str, folder: Path) -> None:
    """Run one side in this process and print its figures as one JSON line."""
    with tempfile.TemporaryDirectory(prefix=f"bench-ingest-{side}-") as tmp:
        start = time.perf_counter()
        figures = {"ours": run_ours, "pandas": run_pandas, "ingest": run_ingest}[side](
            folder, Path(tmp)
        )
        figures["seconds"] = time.perf_counter() - start
    usage = resource.getrusage(resource.RUSAGE_SELF)
    figures["peak_rss_mb"] = usage.ru_maxrss / 1024
    figures["cpu_seconds"] = usage.ru_utime + usage.ru_stime
    print(json.dumps(figures))


def measure(side: str, folder: Path) -> dict:
    done = subprocess.run(
        [sys.executable, __file__, "--child", side, "--data", str(folder)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        sys.exit(f"{side} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--recordings", type=int, default=60, help="synthetic recordings [default: 60, highD]"
    )
    parser.add_argument(
        "--scale", type=float, default=1.0, help="recording length x 300 s [default: 1]"
    )
    parser.add_argument("--cache", type=Path, default=CACHE, help="where generated data are kept")
    parser.add_argument("--no-ingest", action="store_true", help="skip the end-to-end ingest run")
    parser.add_argument("--child", choices=sorted(SIDES), help=argparse.SUPPRESS)
    parser.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.data)
        return
    folder, gen_s = synthetic_data(args.recordings, args.scale, args.cache)
    csv = sorted(folder.glob("*.csv"))
    mb = sum(p.stat().st_size for p in csv) / 1e6
    rows = sum(1 for p in folder.glob("*_tracks.csv") for _ in open(p, "rb")) - args.recordings
    print(
        f"synthetic highD: {args.recordings} recordings, {rows / 1e6:.2f} M track rows, "
        f"{mb:.0f} MB CSV "
        f"({f'generated in {gen_s:.0f} s' if gen_s else 'cached'}; {folder})"
    )
    sides = [s for s in ("ours", "pandas", "ingest") if not (s == "ingest" and args.no_ingest)]
    print(
        f"{'side':60s} {'wall s':>7s} {'CPU s':>7s} {'MB/s':>6s} {'peak RSS MB':>11s} "
        f"{'rows':>9s} {'traces':>6s}"
    )
    results = {}
    for side in sides:  # each line as soon as its side is done
        r = results[side] = measure(side, folder)
        print(
            f"{SIDES[side]:60s} {r['seconds']:7.1f} {r['cpu_seconds']:7.1f} "
            f"{mb / r['seconds']:6.1f} "
            f"{r['peak_rss_mb']:11.0f} {r['rows']:9d} {r['traces']:6d}",
            flush=True,
        )
    ours, ref = results["ours"], results["pandas"]
    ratio = ref["seconds"] / ours["seconds"]
    print(
        f"CPU-time ratio pandas / ours (less sensitive to a loaded machine): "
        f"{ref['cpu_seconds'] / ours['cpu_seconds']:.1f}x"
    )
    print(
        f"targets: >= 10x faster: {ratio >= 10}; peak RSS < 6 GB: {ours['peak_rss_mb'] < 6144}; "
        f"under 60 s: {ours['seconds'] < 60}"
    )
    print(f"{ratio:.1f}x")


if __name__ == "__main__":
    main()
