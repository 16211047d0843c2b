"""`aa-viz app [RUN] [--port N] [--host H]`: start the Streamlit style explorer on a run folder
(or the bundled sample), bound to 127.0.0.1 unless told otherwise, without usage statistics."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import apps
from aa_viz.commands._options import check_port
from aa_viz.sinks import explorer


def explorer_script() -> Path:
    """apps/explorer.py of the installed `apps` package, beside apps/serve.py that serves it."""
    return Path(apps.__file__).with_name("explorer.py")


def streamlit_command(run: str | None, port: int, host: str) -> list[str]:
    """The `python apps/serve.py ...` command line for `run`: `streamlit run apps/explorer.py` with
    these flags, after importing the explorer's modules and filling its caches for `run`."""
    command = [
        sys.executable,
        str(explorer_script().with_name("serve.py")),
        "--server.address",
        host,
        "--server.port",
        str(port),
        "--server.headless",
        "true",
        "--browser.gatherUsageStats",
        "false",
    ]
    return [*command, "--", "--run", str(Path(run).resolve())] if run else command


def run_app(args: argparse.Namespace) -> int:
    check_port(args.port)
    if args.run:
        explorer.open_run(args.run)
    print(
        f"aa-viz app: http://{args.host}:{args.port}  (Ctrl+C stops it)",
        file=sys.stderr,
        flush=True,
    )
    # Become the server (no child left behind when this process is stopped or killed).
    command = streamlit_command(args.run, args.port, args.host)
    os.execv(command[0], command)
    return 0  # pragma: no cover (execv does not return)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "app",
        help="open the Streamlit style explorer on a run (default: the bundled sample)",
        description="Start the Streamlit style explorer (Styles, Traces, Data pages).",
    )
    parser.add_argument(
        "run",
        nargs="?",
        default=None,
        metavar="RUN",
        help="run folder with tags.parquet and trace_styles.parquet (default: the bundled sample)",
    )
    parser.add_argument("--port", type=int, default=8501, help="TCP port [default: 8501]")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind; 0.0.0.0 exposes the app to the network [default: 127.0.0.1]",
    )
    parser.set_defaults(func=run_app)
