"""Render the README's and the docs' results tables from the committed artefacts: the demo's
docs/results/demo.json, the ablation's docs/results/ablation.json (scripts/ablation.py) and the
benchmarks' benchmarks/results/*.json; with --demo RUN, first copy
RUN/results.json (written by `aa-viz demo`) into docs/results/demo.json.

    python scripts/render_results.py --demo runs/demo   # after make demo
    python scripts/render_results.py                     # re-render from the committed JSON
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from aa_viz.sinks.results import (
    FORMAT,
    adaptive_table,
    cut_in_table,
    identification_table,
    replace_block,
    results_table,
    targets_table,
    window_choice_table,
)
from aa_viz.studies.ablation import markdown as ablation_markdown
from data_adapters.io import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from benchmarks.results import figures_table, load_all, summary_table  # noqa: E402

DEMO_JSON = ROOT / "docs" / "results" / "demo.json"
ABLATION_JSON = ROOT / "docs" / "results" / "ablation.json"
WINDOWS_JSON = ROOT / "docs" / "results" / "identification_windows.json"
CUT_INS_JSON = ROOT / "docs" / "results" / "cut_ins_synthetic.json"
TARGETS = (ROOT / "README.md", ROOT / "docs" / "sections" / "agents.md")
BENCHMARKS_DOC = ROOT / "docs" / "sections" / "benchmarks.md"
RELIABILITY_DOC = ROOT / "docs" / "sections" / "reliability.md"
BLOCK = "demo"


def bounds_table() -> str:
    """The plausibility bounds of data_adapters.bounds and the network caps of aa_viz.config, as
    the code defines them."""
    from aa_viz import config
    from data_adapters import bounds

    lines = ["| quantity | range | why |", "|---|---|---|"]
    for value in vars(bounds).values():
        if isinstance(value, bounds.Bound):
            lines.append(f"| {value.quantity} | {value.describe()} | {value.reason} |")
    lo, hi = bounds.ACCEL_POLYORDER
    lines.append(f"| Savitzky-Golay order | {lo} to {hi} | orders above follow the noise |")
    caps = {
        "hidden layer width": (config.MAX_LAYER_WIDTH, "units", "16 times the paper's widest"),
        "hidden layers": (config.MAX_HIDDEN_LAYERS, "layers", "the paper's have 2 or 3"),
        "parameters of one network": (config.MAX_PARAMETERS, "", "40 MB of float32"),
        "replay buffer": (config.MAX_BUFFER, "transitions", "20 times Table III's 1 M"),
    }
    for label, (cap, unit, why) in caps.items():
        lines.append(f"| {label} | at most {cap:,} {unit} | {why}; checked before allocation |")
    return "\n".join(lines) + "\n"


def render(doc: dict, benchmarks: list[dict] | None = None) -> dict[Path, str]:
    """Each target file's text with its blocks rendered: demo and targets from `doc`; the
    benchmarks summary (README and docs/sections/benchmarks.md) and each benchmark's figures
    (`bench-<name>` in benchmarks.md) from `benchmarks` (default: the committed results)."""
    benchmarks = load_all() if benchmarks is None else benchmarks
    out = {}
    for path in TARGETS:
        text = replace_block(path.read_text(), BLOCK, results_table(doc))
        out[path] = replace_block(text, "targets", targets_table(doc))
    readme = ROOT / "README.md"
    out[readme] = replace_block(out[readme], "benchmarks", summary_table(benchmarks))
    ablation = json.loads(ABLATION_JSON.read_text())
    judged = targets_table({"targets": ablation["targets"]["quick"]})
    out[readme] = replace_block(out[readme], "ablation_targets_quick", judged)
    text = replace_block(BENCHMARKS_DOC.read_text(), "benchmarks", summary_table(benchmarks))
    for bench in benchmarks:
        text = replace_block(text, f"bench-{bench['name']}", figures_table(bench))
    out[BENCHMARKS_DOC] = text
    out[RELIABILITY_DOC] = replace_block(RELIABILITY_DOC.read_text(), "bounds", bounds_table())
    adaptive = ROOT / "docs" / "sections" / "adaptive.md"
    text = replace_block(adaptive.read_text(), "identification", identification_table(doc))
    text = replace_block(text, "adaptive", adaptive_table(doc))
    text = replace_block(text, "cut_ins", cut_in_table(doc))
    synthetic = {"cut_ins": json.loads(CUT_INS_JSON.read_text())}
    text = replace_block(text, "cut_ins_synthetic", cut_in_table(synthetic))
    windows = json.loads(WINDOWS_JSON.read_text())
    out[adaptive] = replace_block(text, "windows", window_choice_table(windows))
    agents = ROOT / "docs" / "sections" / "agents.md"
    text = replace_block(out[agents], "ablation", ablation_markdown(ablation))
    for length, rows in ablation["targets"].items():
        text = replace_block(text, f"ablation_targets_{length}", targets_table({"targets": rows}))
    out[agents] = text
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
