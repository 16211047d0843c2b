"""The `aa-viz` command line: one subcommand per pipeline step, each registered by a module in
`aa_viz.commands`.

User errors print on one line and exit with code 2. SIGTERM and SIGHUP stop a command the way
Ctrl+C does (cleanups run, finished parts are kept): exit code 128 + the signal number."""

from __future__ import annotations

import _thread
import argparse
import contextlib
import importlib
import pkgutil
import signal
import sys
import threading
from collections.abc import Iterator

from aa_viz import __version__, commands
from data_adapters.errors import InputError

STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
"""Signals turned into `Stopped` (a KeyboardInterrupt), so that every `finally` and context
manager that cleans up after Ctrl+C also runs for them."""


class Stopped(KeyboardInterrupt):
    """Raised in the main thread when the process receives one of STOP_SIGNALS."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _interrupt_children() -> None:
    """Pass Ctrl+C on to this process's children (training workers, the replay server), as a
    terminal does for its foreground processes; each cleans up and ends."""
    try:
        import psutil

        children = psutil.Process().children()
    except Exception:  # no psutil, or no /proc: the children end with us (PR_SET_PDEATHSIG)
        return
    for child in children:
        with contextlib.suppress(Exception):
            child.send_signal(signal.SIGINT)


_received: list[int] = []  # the stop signals received by this process
_redeliveries: list[threading.Timer] = []  # interrupts lost in a callback, being delivered again
_previous_unraisablehook: list = []  # the hooks stop_signals replaced, innermost last

REDELIVERY_DELAY_S = 0.01
"""How long after an interrupt was lost inside a callback it is delivered again [s]: long enough
for that callback (a weakref callback of importlib's module locks, a __del__) to have returned."""


def _stop(signum: int, frame: object) -> None:
    _received.append(signum)
    _interrupt_children()
    raise Stopped(signum)


def _interrupt_in_native_code(err: BaseException) -> bool:
    """Whether `err` is Ctrl+C or a stop signal raised inside a Python callback of native code,
    which the native library (polars, through pyo3) hands back as a PanicException."""
    text = str(err)
    return type(err).__name__ == "PanicException" and (
        "KeyboardInterrupt" in text or "Stopped(" in text
    )


def _redeliver_lost_interrupt(unraisable: sys.UnraisableHookArgs) -> None:
    """sys.unraisablehook inside `stop_signals`: Python ignores an exception raised in some
    callbacks (weakref callbacks, __del__), so Ctrl+C or a stop signal that lands in one would be
    lost and the command would run on to the end. Deliver it again to the main thread a moment
    later; every other exception goes to the previous hook."""
    err = unraisable.exc_value
    if not isinstance(err, KeyboardInterrupt):
        _previous_unraisablehook[-1](unraisable)
        return
    signum = getattr(err, "signum", signal.SIGINT)
    timer = threading.Timer(REDELIVERY_DELAY_S, _thread.interrupt_main, args=(signum,))
    timer.daemon = True
    _redeliveries.append(timer)
    timer.start()


def _cancel_redeliveries() -> int | None:
    """Cancel the redeliveries not yet made; the signal of the last of them, if any."""
    pending = [t for t in _redeliveries if t.is_alive()]
    for timer in _redeliveries:
        timer.cancel()
    _redeliveries.clear()
    return pending[-1].args[0] if pending else None


@contextlib.contextmanager
def stop_signals() -> Iterator[None]:
    """While inside: STOP_SIGNALS raise Stopped, and an interrupt lost inside a callback is raised
    again (main thread only; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _stop) for s in STOP_SIGNALS}
    _previous_unraisablehook.append(sys.unraisablehook)
    sys.unraisablehook = _redeliver_lost_interrupt
    try:
        yield
        late = _cancel_redeliveries()
        if late is not None:  # lost just before the end: the command is still interrupted
            if late == signal.SIGINT:
                raise KeyboardInterrupt
            _stop(late, None)
    finally:
        _cancel_redeliveries()
        sys.unraisablehook = _previous_unraisablehook.pop()
        for s, handler in previous.items():
            signal.signal(s, handler)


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
        with stop_signals():
            code = args.func(args)
    except InputError as err:
        print(f"aa-viz {args.command}: error: {err}", file=sys.stderr)
        return 2
    except BaseException as err:
        if not isinstance(err, KeyboardInterrupt) and not _interrupt_in_native_code(err):
            raise
        signum = getattr(err, "signum", None) or (
            _received[-1] if "Stopped(" in str(err) and _received else signal.SIGINT
        )
        how = (
            "interrupted"
            if signum == signal.SIGINT
            else f"stopped by {signal.Signals(signum).name}"
        )
        print(f"aa-viz {args.command}: {how}; finished parts are kept", file=sys.stderr)
        return 128 + signum
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
