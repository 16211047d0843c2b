"""Benchmark of the Streamlit explorer at highD scale: first full render and filter-change times
with 3 M synthetic tagged rows, measured in headless Chromium.

The ratio printed last compares a filter change against the same change after Streamlit's caches
are cleared (an app without caching).

The server is started as `aa-viz app RUN` starts it (apps/serve.py: imports and the Styles page's
caches before serving); "server start" is from launch until it answers its health check. The
first full render is from navigating a fresh browser to the served page until the caption, the
three charts, the per-style table, the metrics and the sidebar filters are drawn and the script has
finished; it is measured on --repeat freshly started servers (median, then each), with the
stages inside it. The browser harness is tests/browser.py of this checkout.

Usage: .venv/bin/python benchmarks/app_timing.py [--rows N] [--traces K] [--keep DIR]
[--repeat R]"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl

from aa_viz.runs import Run
from aa_viz.styles.classify import label_traces
from data_adapters.schema import FOLLOWING, TAG_COLUMNS, conform

# The browser harness is not installed with the package: import it from this checkout.
ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from tests.browser import chromium_page, explorer_server, wait_charts, wait_idle  # noqa: E402

DT = 0.08
TABLE = '[data-testid="stMarkdownContainer"] table'


def synthetic_tags(n_rows: int, n_traces: int, seed: int = 0) -> pl.DataFrame:
    """`n_rows` highD-like tagged rows (tags schema) in `n_traces` traces over 60 recordings:
    log-normal headways around 1.3 s, tags from the headway band plus ~5 % double tags."""
    rng = np.random.default_rng(seed)
    per_trace = n_rows // n_traces
    trace = np.repeat(np.arange(n_traces), per_trace)
    step = np.tile(np.arange(per_trace, dtype=np.int32), n_traces)
    n = trace.size
    recording = trace % 60 + 1
    ego_v = np.repeat(rng.uniform(12.0, 35.0, n_traces), per_trace) + rng.normal(0.0, 0.5, n)
    headway = np.exp(rng.normal(np.log(1.3), 0.35, n))
    ego_a = rng.normal(0.0, 0.5, n)
    lead_v = ego_v + rng.normal(0.0, 0.8, n)
    double = rng.random(n) < 0.05
    frame = pl.DataFrame(
        {
            "recording_id": recording,
            "trace_id": trace,
            "step": step,
            "t": step * DT,
            "ego_v": ego_v,
            "ego_a": ego_a,
            "headway": headway,
            "lead_v": lead_v,
            "lead_a": rng.normal(0.0, 0.4, n),
            "truck": np.repeat(rng.random(n_traces) < 0.2, per_trace),
            "double": double,
        }
    )
    return conform(
        frame.lazy()
        .with_columns(
            recording_id=pl.col("recording_id").cast(pl.String).str.zfill(2),
            trace_id=pl.format(
                "bench:{}:{}:0",
                pl.col("recording_id").cast(pl.String).str.zfill(2),
                pl.col("trace_id").cast(pl.String).str.zfill(5),
            ),
            follower_id=pl.col("trace_id").cast(pl.Int64),
            leader_id=pl.col("trace_id").cast(pl.Int64) + 100_000,
            ego_x=pl.col("ego_v") * pl.col("t"),
            ego_length=pl.lit(4.5),
            lead_length=pl.lit(4.5),
            gap=pl.col("headway") * pl.col("ego_v"),
            rel_v=pl.col("lead_v") - pl.col("ego_v"),
            lead_a_lag1=pl.col("lead_a"),
            lead_a_lag2=pl.col("lead_a"),
            lead_v_lag1=pl.col("lead_v"),
            lead_v_lag2=pl.col("lead_v"),
            vehicle_class=pl.when("truck").then(pl.lit("truck")).otherwise(pl.lit("car")),
            is_aggressive=(pl.col("headway") <= 1.0)
            | (pl.col("double") & (pl.col("headway") <= 1.2)),
            is_normal=pl.col("headway").is_between(1.0, 1.5, closed="right") | pl.col("double"),
            is_conservative=pl.col("headway") > 1.5,
            rule=pl.lit("bench"),
        )
        .with_columns(lead_x=pl.col("ego_x") + pl.col("gap") + 4.5),
        {**FOLLOWING, **TAG_COLUMNS},
    ).collect()


def write_run(folder: Path, n_rows: int, n_traces: int) -> Path:
    """A run folder with the synthetic tags, their trace_styles and an ingest manifest entry."""
    run = Run.create(folder)
    tags = synthetic_tags(n_rows, n_traces)
    run.write_table("tags", tags)
    run.write_table("trace_styles", label_traces(tags))
    run.record_step(
        "ingest",
        config={"source": "synthetic"},
        counts=[{"filter": "input", "rows_left": tags.height}],
        extra={"source": "synthetic", "attribution": "Synthetic benchmark rows."},
    )
    return run.path


def change_filter(page, label: str, option: str, expect_gone: str) -> float:
    """[s] from pressing Enter on `option` in the sidebar multiselect `label` until the page,
    charts included, is redrawn (the old caption `expect_gone` replaced)."""
    wait_idle(page)
    page.get_by_test_id("stMultiSelect").filter(has_text=label).locator("input").click()
    page.keyboard.type(option, delay=50)
    page.get_by_role("option", name=option, exact=True).wait_for()
    start = time.perf_counter()
    page.keyboard.press("Enter")
    page.get_by_text(expect_gone).wait_for(state="detached")
    wait_idle(page)
    wait_charts(page, 3)
    elapsed = time.perf_counter() - start
    page.keyboard.press("Escape")
    return elapsed


def clear_caches(page) -> None:
    """Streamlit's own "Clear caches" (key C, then the dialog's button)."""
    page.evaluate("() => document.activeElement && document.activeElement.blur()")
    page.keyboard.press("c")
    page.get_by_role("button", name="Clear caches").click()
    page.get_by_role("button", name="Clear caches").wait_for(state="detached")


def caption(page) -> str:
    return page.get_by_text("tagged actions in").inner_text()


# What the Styles page draws besides its charts and table: (test id, how many).
WIDGETS = (("stMetricValue", 3), ("stMultiSelect", 3), ("stSlider", 1))


def wait_widgets(page, timeout_ms: float) -> None:
    """Wait until the page's metrics and sidebar filters are drawn (not loading placeholders)."""
    checks = " && ".join(
        f"document.querySelectorAll('[data-testid={tid}]').length >= {n}" for tid, n in WIDGETS
    )
    page.wait_for_function(f"() => {checks}", timeout=timeout_ms)


def first_render(page, url: str) -> dict[str, float]:
    """[s] from navigating to `url` until the Styles page shows its caption, until it has drawn its
    three charts, and until its table, metrics and sidebar filters are drawn too and the script has
    finished (full)."""
    start = time.perf_counter()
    page.goto(url)
    page.get_by_text("tagged actions in").wait_for(timeout=120_000)
    stages = {"to caption": time.perf_counter() - start}
    wait_charts(page, 3, 120_000)
    stages["to charts"] = time.perf_counter() - start
    page.locator(TABLE).first.wait_for(timeout=120_000)
    wait_widgets(page, 120_000)
    wait_idle(page, 120_000)
    stages["full"] = time.perf_counter() - start
    return stages


def warm_up_line(log: Path) -> str:
    """What the server printed about its warm-up (apps/serve.py), or "" if nothing."""
    found = re.search(r"aa-viz app: (.*)", log.read_text(errors="replace"))
    return found.group(1).strip() if found else ""


def measure_first(run: Path, log: Path) -> tuple[float, dict[str, float], str]:
    """Server start [s], first-render stages [s] and the warm-up line, on a fresh server and
    browser."""
    start = time.perf_counter()
    with explorer_server(run, log) as url:
        started = time.perf_counter() - start
        with chromium_page() as page:
            stages = first_render(page, url)
    return started, stages, warm_up_line(log)


def measure_changes(run: Path, log: Path) -> dict[str, float]:
    """Cached-view filter changes, and the same changes with caches cleared (median [s])."""
    with explorer_server(run, log) as url, chromium_page() as page:
        first_render(page, url)
        # Each change widens the selection, so every step computes new statistics.
        cached = [
            change_filter(page, label, option, caption(page))
            for label, option in [
                ("Recording", "07"),
                ("Recording", "11"),
                ("Vehicle class", "car"),
            ]
        ]
        cold = []
        for option in ("19", "23", "31"):
            clear_caches(page)
            cold.append(change_filter(page, "Recording", option, caption(page)))
    return {
        "filter change": statistics.median(cached),
        "filter change, caches cleared": statistics.median(cold),
    }


def report_first(results: list[tuple[float, dict[str, float], str]]) -> None:
    """Print server start, its warm-up and the first-render stages: median over the repeats, and
    each."""

    def line(name: str, values: list[float]) -> None:
        each = " ".join(f"{v:.2f}" for v in values)
        print(f"  {name:<32} {statistics.median(values):6.2f} s  (each: {each})")

    line("server start (until healthy)", [started for started, _, _ in results])
    print(f"    server warm-up: {results[-1][2] or 'not reported'}")
    for stage in results[0][1]:
        line(f"first render, {stage}", [stages[stage] for _, stages, _ in results])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--rows", type=int, default=3_000_000, help="tagged rows [default: 3,000,000]"
    )
    parser.add_argument("--traces", type=int, default=6_000, help="traces [default: 6,000]")
    parser.add_argument("--keep", type=Path, default=None, help="write the run here and keep it")
    parser.add_argument(
        "--repeat", type=int, default=3, help="fresh servers for the first render [default: 3]"
    )
    args = parser.parse_args(argv if argv is not None else [])
    with tempfile.TemporaryDirectory(prefix="aa-viz-app-bench-") as tmp:
        folder = args.keep or Path(tmp) / "run"
        start = time.perf_counter()
        if not (folder / "tags.parquet").is_file():
            write_run(folder, args.rows, args.traces)
        rows = pl.scan_parquet(folder / "tags.parquet").select(pl.len()).collect().item()
        print(f"app timing: {rows:,} tagged rows ready in {time.perf_counter() - start:.1f} s")
        log = Path(tmp) / "streamlit.log"
        firsts = [measure_first(folder, log) for _ in range(max(1, args.repeat))]
        times = measure_changes(folder, log)
    report_first(firsts)
    for name, seconds in times.items():
        print(f"  {name:<32} {seconds:6.2f} s")
    print("  targets: first render (full) <= 3 s, filter change <= 1 s")
    print(f"{times['filter change, caches cleared'] / times['filter change']:.1f}x")


if __name__ == "__main__":
    main(sys.argv[1:])
