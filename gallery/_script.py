"""The command-line wrapper every gallery script shares: `python -m gallery.NAME RUN` builds the
artefact into RUN/figures and prints the written paths; user errors print one line, exit 2."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from aa_viz.runs import Run
from data_adapters.errors import InputError


def run_script(make: Callable[[Run], list[Path]], argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m gallery.NAME RUN", file=sys.stderr)
        return 2
    try:
        for path in make(Run.open(args[0])):
            print(path)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0
