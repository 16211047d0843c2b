"""Options shared by the subcommands: the fields of a frozen config dataclass as CLI options
(`--prefix-field-name`), the config built back from parsed arguments, and the TCP port check.

Every documented config field is thereby settable from the CLI."""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any

from aa_viz.config import changed, field_docs
from aa_viz.errors import OptionError


def _dest(prefix: str, name: str) -> str:
    return f"{prefix}_{name}" if prefix else name


def _parse_tuple(text: str, kind: type) -> tuple:
    try:
        return tuple(kind(part.strip()) for part in text.split(",") if part.strip())
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected comma-separated {kind.__name__}"
        ) from err


TRUE, FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def _parse_bool(text: str) -> bool:
    word = text.strip().lower()
    if word not in TRUE + FALSE:
        raise argparse.ArgumentTypeError(f"{text!r}: expected true or false")
    return word in TRUE


def add_config_options(parser: argparse.ArgumentParser, cls: type, prefix: str = "") -> None:
    """Add one option per field of `cls` (defaults None: unset options keep the config default)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    summary = " ".join((cls.__doc__ or "").split())  # as one line, however the docstring wraps
    group = parser.add_argument_group(f"{cls.__name__} ({summary})".strip())
    for f in dataclasses.fields(cls):
        flag = "--" + _dest(prefix, f.name).replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else None
        help_text = f"{docs.get(f.name, '')} [default: {default}]".replace("%", "%%")
        kwargs: dict[str, Any] = {"dest": _dest(prefix, f.name), "default": None, "help": help_text}
        if isinstance(default, bool):
            kwargs["type"] = _parse_bool
        elif isinstance(default, tuple):
            kind = typing.get_args(hints[f.name])[0]
            kwargs["type"] = lambda s, k=kind: _parse_tuple(s, k)
        elif typing.get_origin(hints.get(f.name)) is typing.Literal:
            kwargs["choices"] = list(typing.get_args(hints[f.name]))
        elif default is not None:
            kwargs["type"] = type(default)
        else:  # an optional field (`float | None`): parse as its non-None type
            kwargs["type"] = next(
                (t for t in typing.get_args(hints.get(f.name)) if t in (int, float)), str
            )
        group.add_argument(flag, **kwargs)


def config_from_args(
    cls: type, args: argparse.Namespace, prefix: str = "", base: Any = None
) -> Any:
    """Build `cls` from `base` (or its defaults) with every option the user set."""
    changes = {}
    for f in dataclasses.fields(cls):
        value = getattr(args, _dest(prefix, f.name), None)
        if value is not None:
            changes[f.name] = value
    try:
        return changed(base, changes) if base is not None else cls(**changes)
    except (TypeError, ValueError) as err:
        raise OptionError(
            f"options of {cls.__name__}", str(err), "see --help for each field"
        ) from err


def check_port(port: int) -> None:
    """Raise OptionError unless `port` (given as --port) is a TCP port number."""
    if not 1 <= port <= 65535:
        raise OptionError(f"--port {port}", "is not a TCP port", "give a number from 1 to 65535")


def add_force_option(parser: argparse.ArgumentParser) -> None:
    """--force: use stale inputs as they are (aa_viz.runs.Run.check)."""
    parser.add_argument(
        "--force",
        action="store_true",
        help="use input tables even when the manifest says they are stale (their inputs changed "
        "since they were written, or a command stopped before recording them)",
    )
