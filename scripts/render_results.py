"""Render the README's results table (and the agents section's) from the committed results
artefact docs/results/demo.json; with --demo RUN, first copy RUN/results.json (written by
`aa-viz demo`) into docs/results/demo.json.

    python scripts/render_results.py --demo runs/demo   # after make demo
    python scripts/render_results.py                     # re-render from the committed JSON
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from aa_viz.sinks.results import FORMAT, replace_block, results_table, targets_table
from data_adapters.io import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]
DEMO_JSON = ROOT / "docs" / "results" / "demo.json"
TARGETS = (ROOT / "README.md", ROOT / "docs" / "sections" / "agents.md")
BLOCK = "demo"


def render(doc: dict) -> dict[Path, str]:
    """Each target file's text with its demo and targets blocks rendered from `doc`."""
    out = {}
    for path in TARGETS:
        text = replace_block(path.read_text(), BLOCK, results_table(doc))
        out[path] = replace_block(text, "targets", targets_table(doc))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, help="a demo run folder whose results.json to take")
    args = parser.parse_args(argv)
    if args.demo is not None:
        doc = json.loads((args.demo / "results.json").read_text())
        if doc.get("format") != FORMAT:
            sys.exit(f"{args.demo / 'results.json'}: not an aa-viz results document")
        write_text_atomic(DEMO_JSON, json.dumps(doc, indent=1, sort_keys=True) + "\n")
    doc = json.loads(DEMO_JSON.read_text())
    for path, text in render(doc).items():
        write_text_atomic(path, text)
        print(f"rendered {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
