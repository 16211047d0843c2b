"""The C-DRL training ablation (aa_viz.studies.ablation) on a run folder.

    python scripts/ablation.py run runs/demo                 # quick length, every factor
    python scripts/ablation.py run runs/demo --length quick3x --factors base,selection-rmse
    python scripts/ablation.py run runs/demo --factors selection-rmse --styles normal  # one style
    python scripts/ablation.py record runs/demo              # records of studies run elsewhere
    python scripts/ablation.py within-limit runs/demo        # DNN and shield at the agents' limit
    python scripts/ablation.py render                        # docs/results/ablation.{json,md}
    python scripts/render_results.py                         # the docs' block from the JSON

`run` trains each factor's study with `aa-viz study` (resumable: run it again to continue) and
writes its record, docs/results/ablation/<study>.json (its per-seed rows; those of styles it
recorded before and did not train now are kept, so a study may train a style at a time);
`record` writes the records of the studies finished in a run; `render` reads the records and
the demo's docs/results/demo.json (the shielded DNN's figures, the bar)."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

from aa_viz.config import STYLES
from aa_viz.errors import InputError
from aa_viz.runs import Run
from aa_viz.studies.ablation import (
    LENGTHS,
    LIMITED,
    STUDIES,
    ablation_tables,
    limited_reference,
    markdown,
    merge_records,
    study_arguments,
    study_record,
)
from data_adapters.io import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results"
RECORDS = OUT / "ablation"


def chosen(names: str | None) -> list:
    picked = names.split(",") if names else [f.name for f in STUDIES]
    unknown = sorted(set(picked) - {f.name for f in STUDIES})
    if unknown:
        sys.exit(f"--factors: unknown {unknown}; use some of {[f.name for f in STUDIES]}")
    return [f for f in STUDIES if f.name in picked]


def write_record(run: Path, length: str, factor) -> None:
    doc = study_record(run, length, factor)
    if doc is None:
        return
    RECORDS.mkdir(parents=True, exist_ok=True)
    path = RECORDS / f"{doc['study']}.json"
    if path.is_file():  # the styles recorded before and not trained now are kept
        try:
            doc = merge_records(json.loads(path.read_text()), doc, factor)
        except InputError as err:
            sys.exit(str(err))
    write_text_atomic(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    print(f"wrote {path.relative_to(ROOT)} ({len(doc['per_seed'])} seed rows)", flush=True)


def run(args: argparse.Namespace) -> int:
    aa_viz = shutil.which("aa-viz") or str(Path(sys.executable).with_name("aa-viz"))
    styles = tuple(args.styles.split(",")) if args.styles else STYLES
    for factor in chosen(args.factors):
        command = [aa_viz, *study_arguments(args.run, args.length, factor, args.seeds, styles)]
        print(" ".join(command), flush=True)
        done = subprocess.run(command, check=False)
        if done.returncode:
            return done.returncode
        write_record(args.run, args.length, factor)
    return 0


def record(args: argparse.Namespace) -> int:
    for length in LENGTHS:
        for factor in chosen(args.factors):
            write_record(args.run, length, factor)
    return 0


def within_limit(args: argparse.Namespace) -> int:
    doc = limited_reference(Run(args.run))
    RECORDS.mkdir(parents=True, exist_ok=True)
    write_text_atomic(RECORDS / LIMITED, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    print(f"wrote {(RECORDS / LIMITED).relative_to(ROOT)} ({len(doc['rows'])} rows)", flush=True)
    return 0


def render(args: argparse.Namespace) -> int:
    results = json.loads((OUT / "demo.json").read_text())
    doc = ablation_tables(RECORDS, results)
    OUT.mkdir(parents=True, exist_ok=True)
    write_text_atomic(OUT / "ablation.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    write_text_atomic(OUT / "ablation.md", markdown(doc))
    print(markdown(doc))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("run", help="train the ablation's studies")
    train.add_argument("run", type=Path)
    train.add_argument("--length", choices=list(LENGTHS), default="quick")
    train.add_argument("--factors", help="comma-separated factor names (default: all)")
    train.add_argument("--seeds", type=int, help="seeds per study (default: the study's own)")
    train.add_argument("--styles", help="comma-separated styles (default: every style)")
    records = sub.add_parser("record", help="write the records of the studies finished in RUN")
    records.add_argument("run", type=Path)
    records.add_argument("--factors", help="comma-separated factor names (default: all)")
    limit = sub.add_parser(
        "within-limit", help="record the DNN and the shield driven within the agents' limit"
    )
    limit.add_argument("run", type=Path)
    sub.add_parser("render", help="write docs/results/ablation.json and .md from the records")
    args = parser.parse_args(argv)
    commands = {"run": run, "record": record, "within-limit": within_limit, "render": render}
    return commands[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
