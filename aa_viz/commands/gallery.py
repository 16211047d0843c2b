"""`aa-viz figure NAME RUN` and `aa-viz report RUN`: build one gallery artefact, or every artefact
and the HTML report, from a run folder's tables."""

from __future__ import annotations

import argparse
import importlib
import sys

from aa_viz.errors import OptionError
from aa_viz.runs import Run, stale_summary
from gallery import ARTEFACTS
from gallery.build_report import build, check_inputs


def run_figure(args: argparse.Namespace) -> int:
    if args.name not in ARTEFACTS:
        raise OptionError(
            f"figure {args.name!r}",
            "is not a gallery artefact",
            f"use one of: {', '.join(ARTEFACTS)}",
        )
    run = Run.open(args.run)
    for line in stale_summary(check_inputs(run, "aa-viz figure"), run.path):
        print(f"aa-viz figure: warning: {line}", file=sys.stderr)
    for path in importlib.import_module(f"gallery.{args.name}").make(run):
        print(path)
    return 0


def run_report(args: argparse.Namespace) -> int:
    run = Run.open(args.run)
    path = build(run)
    print(f"wrote {path} (open it in a browser)")
    for line in stale_summary(run.stale(), run.path):
        print(f"aa-viz report: warning: {line}", file=sys.stderr)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    fig = subparsers.add_parser(
        "figure",
        help="build one report figure or table into RUN/figures",
        description="Build one gallery artefact (PNG and PDF, or CSV) from the run's tables.",
    )
    fig.add_argument("name", help="artefact name, e.g. style_pdfs, predictor_table, inference")
    fig.add_argument("run", help="run folder")
    fig.set_defaults(func=run_figure)
    rep = subparsers.add_parser(
        "report",
        help="write RUN/report.html with every figure and table",
        description="Build every artefact and one self-contained HTML report.",
    )
    rep.add_argument("run", help="run folder")
    rep.set_defaults(func=run_report)
