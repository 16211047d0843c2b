"""The explorer's server for `aa-viz app`: imports what the first page render needs and fills the
Styles page's caches for the run in this process, then serves the explorer here (`streamlit run`).

Usage: python apps/serve.py [STREAMLIT RUN FLAGS] [-- --run RUN]"""

from __future__ import annotations

import contextlib
import inspect
import logging
import sys
import time
from collections.abc import Iterator
from pathlib import Path

EXPLORER = Path(__file__).with_name("explorer.py")


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Hold back warnings: before serving, Streamlit warns once per cache that no server runtime
    exists yet (none does; the caches filled now are the ones its sessions read)."""
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(logging.NOTSET)


def warm_up(script_args: list[str]) -> str:
    """Import the explorer's modules, fill the run's caches, and build the module table of `inspect`
    (Streamlit's first element in a process inspects the call stack); one line of times [s]."""
    start = time.perf_counter()
    import pyarrow  # noqa: F401  (tables travel to the browser as Arrow)

    with _quiet():
        from apps import cached  # streamlit, polars, aa_viz

        stages = {"imports": time.perf_counter() - start}
        try:
            stages |= cached.warm(cached.run_argument(script_args))
        except Exception as err:  # only time is lost: the page shows the same error and its fix
            return f"not warmed up ({err}); the page says what to do"
    inspect.stack()
    parts = ", ".join(f"{name} {seconds:.2f} s" for name, seconds in stages.items())
    return f"warmed up in {time.perf_counter() - start:.2f} s ({parts})"


def main(argv: list[str]) -> None:
    """Warm up, then run `streamlit run apps/explorer.py FLAGS -- SCRIPT_ARGS` in this process."""
    split = argv.index("--") if "--" in argv else len(argv)
    flags, script_args = argv[:split], argv[split + 1 :]
    print(f"aa-viz app: {warm_up(script_args)}", file=sys.stderr, flush=True)
    from streamlit.web import cli

    cli.main(args=["run", str(EXPLORER), *flags, "--", *script_args], prog_name="streamlit")


if __name__ == "__main__":
    main(sys.argv[1:])
