"""Reading the JSON half of a saved model (regressor, calibration, agent): one place that turns a
missing, corrupt, foreign or crafted file into a ModelFileError naming the file, the field and how
to rebuild it.

Also the config dataclass a saved model records, rebuilt from its JSON fields and validated
against the dataclass (unknown keys, wrong types, out-of-range values, network sizes), and the
tensor shapes of a safetensors file read from its header alone: everything a loader needs to
refuse a crafted file before it allocates anything."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from aa_viz.config import ConfigValueError
from aa_viz.errors import ModelFileError, OptionError

Config = TypeVar("Config")


def read_model_json(
    path: Path, what: str, fmt: str, fix: str, older: tuple[str, ...] = ()
) -> dict[str, Any]:
    """The JSON object at `path`, which must carry `"format": fmt` (or one of the `older` formats,
    for the caller to tell apart); ModelFileError otherwise."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ModelFileError(f"{what} {path}", "does not exist", fix) from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise ModelFileError(f"{what} {path}", f"is not valid JSON ({err})", fix) from err
    if not isinstance(doc, dict) or doc.get("format") not in (fmt, *older):
        raise ModelFileError(f"{what} {path}", f"is not an aa-viz {what} (no format {fmt!r})", fix)
    return doc


def check_keys(
    doc: Any, allowed: tuple[str, ...], where: str, fix: str, required: tuple[str, ...] = ()
) -> dict[str, Any]:
    """`doc` as a JSON object with only `allowed` keys and every `required` one; ModelFileError
    naming `where` and the first unknown or missing key otherwise."""
    if not isinstance(doc, dict):
        raise ModelFileError(where, f"is {type(doc).__name__}, not a JSON object", fix)
    unknown = [k for k in doc if k not in allowed]
    if unknown:
        raise ModelFileError(
            f"{where}: field {unknown[0]!r}",
            f"is not a known field (known: {', '.join(allowed)})",
            fix,
        )
    missing = [k for k in required if k not in doc]
    if missing:
        raise ModelFileError(f"{where}: field {missing[0]!r}", "is missing", fix)
    return doc


def number(
    value: Any, where: str, fix: str, low: float = -math.inf, high: float = math.inf
) -> float:
    """`value` as a float when it is a finite JSON number within [low, high]; ModelFileError
    naming `where` otherwise (a string, a boolean, NaN, a value out of range)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ModelFileError(where, f"is {value!r}, not a number", fix)
    if not math.isfinite(value) or not low <= value <= high:
        raise ModelFileError(where, f"is {value!r}, outside {low:g} to {high:g}", fix)
    return float(value)


def _from_json(value: Any) -> Any:
    """JSON lists back to the tuples the config dataclasses hold (nested ones too)."""
    return tuple(_from_json(v) for v in value) if isinstance(value, list) else value


def config_from_json(
    cls: type[Config], fields: Any, where: str | None = None, fix: str = "rebuild the file"
) -> Config:
    """The config dataclass `cls` from its saved fields (lists back to tuples), validated: an
    unknown field, a value of the wrong type or out of its range (the dataclass's own checks,
    network sizes included) raises ModelFileError naming `where` (default: the class) and the
    field. A field missing from the file takes its default (files from before it existed)."""
    where = where or f"saved {cls.__name__}"  # type: ignore[attr-defined]
    names = tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]
    check_keys(fields, names, where, fix)
    try:
        return cls(**{k: _from_json(v) for k, v in fields.items()})
    except ConfigValueError as err:
        raise ModelFileError(f"{where}: field {err.field!r}", err.problem, fix) from err
    except (OptionError, TypeError, ValueError) as err:
        raise ModelFileError(where, f"has bad fields ({err})", fix) from err


def tensor_shapes(path: Path, what: str, fix: str) -> dict[str, tuple[tuple[int, ...], str]]:
    """{name: (shape, dtype)} of every tensor in the safetensors file `path`, read from its header
    only (nothing is loaded); ModelFileError for a missing or unreadable file."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            return {
                name: (tuple(f.get_slice(name).get_shape()), f.get_slice(name).get_dtype())
                for name in f.keys()
            }
    except FileNotFoundError as err:
        raise ModelFileError(f"{what} {path}", "does not exist", fix) from err
    except (OSError, SafetensorError, ValueError, RuntimeError) as err:
        raise ModelFileError(
            f"{what} {path}",
            f"cannot be loaded ({type(err).__name__}: {str(err)[:120]})",
            fix,
        ) from err


def check_shapes(
    path: Path,
    expected: Mapping[str, tuple[int, ...]],
    what: str,
    fix: str,
    dtype: str = "F32",
) -> None:
    """ModelFileError unless the safetensors file `path` holds exactly the tensors `expected`,
    each of its shape and `dtype`; read from the header, before anything is allocated."""
    found = tensor_shapes(path, what, fix)
    for name in (*expected, *found):
        if name not in found:
            raise ModelFileError(f"{what} {path}", f"lacks the tensor {name!r}", fix)
        if name not in expected:
            raise ModelFileError(f"{what} {path}", f"holds an unknown tensor {name!r}", fix)
        shape, kind = found[name]
        if shape != tuple(expected[name]) or kind != dtype:
            raise ModelFileError(
                f"{what} {path}",
                f"tensor {name!r} is {kind} {list(shape)}, expected {dtype} "
                f"{list(expected[name])} (its JSON describes another model)",
                fix,
            )
