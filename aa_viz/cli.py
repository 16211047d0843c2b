"""The `aa-viz` command line: one subcommand per pipeline step, each registered by a module in
`aa_viz.commands`.

User errors print on one line and exit with code 2."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from aa_viz import __version__, commands
from data_adapters.errors import InputError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aa-viz",
        description="Human-like, safe car-following: styles, predictors, SAC-Lagrangian agents, "
        "made visible.",
    )
    parser.add_argument("--version", action="version", version=f"aa-viz {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"aa_viz.commands.{info.name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except InputError as err:
        print(f"aa-viz {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"aa-viz {args.command}: interrupted; finished parts are kept", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
