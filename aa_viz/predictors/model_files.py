"""Reading the JSON half of a saved model (regressor, calibration): one place that turns a missing,
corrupt or foreign file into a ModelFileError naming the file and how to rebuild it.

Also the config dataclass a saved model records, rebuilt from its JSON fields."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, TypeVar

from aa_viz.errors import ModelFileError

Config = TypeVar("Config")


def read_model_json(path: Path, what: str, fmt: str, fix: str) -> dict[str, Any]:
    """The JSON object at `path`, which must carry `"format": fmt`; ModelFileError otherwise."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ModelFileError(f"{what} {path}", "does not exist", fix) from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ModelFileError(f"{what} {path}", f"is not valid JSON ({err})", fix) from err
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise ModelFileError(f"{what} {path}", f"is not an aa-viz {what} (no format {fmt!r})", fix)
    return doc


def config_from_json(cls: type[Config], fields: dict[str, Any]) -> Config:
    """The config dataclass `cls` from its saved fields, lists (JSON's tuples) back to tuples."""
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
