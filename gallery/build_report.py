"""`aa-viz report RUN`: builds every gallery artefact and writes one self-contained `report.html`.

The report embeds the figures and shows our values beside the paper's, the data attribution and
the run's manifest."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import polars as pl

from aa_viz import __version__
from aa_viz.runs import Run
from aa_viz.sinks.html import Section, render
from data_adapters.errors import InputError
from data_adapters.io import write_text_atomic
from gallery import ARTEFACTS
from gallery._script import run_script

NAME = "report"
CAPTIONS = {
    "style_pdfs": (
        "Acceleration and headway PDFs per style (paper Fig. catAnalysis); dotted: modes."
    ),
    "predictor_errors": (
        "Open-loop MAE per style and model, log scale; black ticks: the paper's Table II."
    ),
    "driver_predictions": (
        "One held-out trace per style driven in closed loop by each predictor (Fig. staticPlots)."
    ),
    "cross_style": (
        "Headway RMSE [s] of each style's regressor on each style's traces: "
        "the diagonal should be lowest."
    ),
    "reward_components": (
        "Human-similarity reward against |a − a_pred| and 4PL comfort reward "
        "against jerk (Fig. rewardtrend)."
    ),
    "training_curves": (
        "C-DRL evaluation return and the weights λ / 1 − λ over training (Fig. learning)."
    ),
    "inference_aggressive": (
        "C-DRL, aggressive style, held-out trace (Fig. aggDriver); Ego_DRL beside it."
    ),
    "inference_normal": "C-DRL, normal style, held-out trace (Fig. nrmlDriver).",
    "inference_conservative": "C-DRL, conservative style, held-out trace (Fig. consDriver).",
}
TABLE_TITLES = {
    "style_table": (
        "Tags per style, double tags, braking/accelerating shares and PDF modes "
        "(paper columns highlighted)"
    ),
    "predictor_table": "Table II: open-loop prediction error (paper_mae: the paper's value)",
    "closed_loop_table": "Closed loop along held-out traces, mean per trace",
    "cross_style": "Cross-style matrix: each style's regressor on each style's traces",
    "agents_table": "C-DRL and Ego_DRL on held-out traces (paper_rmse: the paper's value)",
}
SECTIONS = {
    "styles": ("Driving styles", ("style_table", "style_pdfs")),
    "predictors": (
        "Acceleration predictors",
        ("predictor_table", "driver_predictions", "closed_loop_table", "cross_style"),
    ),
    "agents": (
        "Constrained DRL agents",
        ("reward_components", "training_curves", "agents_table", "inference"),
    ),
}


def build_artefacts(run: Run) -> tuple[dict[str, list[Path]], dict[str, str]]:
    """Run every gallery script; returns (paths per artefact, why each missing one is missing)."""
    built, missing = {}, {}
    for name in ARTEFACTS:
        try:
            built[name] = importlib.import_module(f"gallery.{name}").make(run)
        except InputError as err:
            missing[name] = str(err)
    return built, missing


def _fill(
    section: Section, names: tuple[str, ...], built: dict[str, list[Path]], missing: dict[str, str]
) -> None:
    for name in names:
        if name in missing:
            section.missing(name.replace("_", " "), missing[name])
            continue
        for path in built.get(name, []):
            if path.suffix == ".csv":
                section.table(pl.read_csv(path), TABLE_TITLES.get(name, name))
            elif path.suffix == ".png":
                section.image(path, CAPTIONS.get(path.stem, path.stem))


def _data_section(run: Run) -> Section:
    section = Section("data", "Data")
    ingest = run.last_step("ingest") or {}
    config = ingest.get("config") or {}
    section.text(
        f"Run folder: {run.path}. Source: {config.get('source', ingest.get('source', 'unknown'))}."
    )
    attribution = ingest.get("attribution")
    if attribution:
        section.parts.append("<h3>Data attribution</h3>")
        section.text(str(attribution), cls="attribution")
    counts = ingest.get("counts")
    if isinstance(counts, list) and counts:
        section.table(pl.DataFrame(counts), "Vehicles, traces and rows removed by each filter")
    return section


def _recordings_section(run: Run) -> Section:
    section = Section("recordings", "Recordings")
    files = sorted((run.path / "recordings").glob("*.rrd"))
    if not files:
        section.missing("Rerun recordings", f"run `aa-viz record {run.path}`")
    for path in files:
        section.text(f"{path.name} ({path.stat().st_size / 1e6:.1f} MB): open with `rerun {path}`")
    return section


def _manifest_section(run: Run) -> Section:
    section = Section("manifest", "Manifest")
    section.text(
        "Every command that wrote into this run, with its configuration, versions and input hashes."
    )
    section.json(run.manifest())
    return section


def build(run: Run) -> Path:
    """Build every artefact into RUN/figures and write RUN/report.html; returns its path."""
    built, missing = build_artefacts(run)
    sections = [_data_section(run)]
    for sid, (title, names) in SECTIONS.items():
        section = Section(sid, title)
        _fill(section, names, built, missing)
        sections.append(section)
    sections += [_recordings_section(run), _manifest_section(run)]
    html = render(
        f"aa-viz report — {run.path.name}",
        sections,
        footer=f"aa-viz {__version__}. Figures are drawn from the run's tables only.",
    )
    return write_text_atomic(run.path / "report.html", html)


def make(run: Run) -> list[Path]:
    return [build(run)]


if __name__ == "__main__":
    sys.exit(run_script(make))
