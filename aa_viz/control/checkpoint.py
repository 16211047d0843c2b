"""Checkpoints without pickles: a nested state (dicts, lists, tensors, numbers, strings) split into
a safetensors file of its tensors and a JSON file of the rest, joined back exactly on load."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from aa_viz.errors import ModelFileError
from data_adapters.io import atomic_path, write_text_atomic

TENSOR, INT_KEYS, TUPLE = "__tensor__", "__int_keys__", "__tuple__"


def _split(value: Any, path: str, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(value, torch.Tensor):
        tensors[path] = value.detach().contiguous().clone()
        return {TENSOR: path}
    if isinstance(value, dict):
        int_keys = bool(value) and all(isinstance(k, int) for k in value)
        body = {str(k): _split(v, f"{path}.{k}", tensors) for k, v in value.items()}
        return {INT_KEYS: body} if int_keys else body
    if isinstance(value, tuple):
        return {TUPLE: [_split(v, f"{path}.{i}", tensors) for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [_split(v, f"{path}.{i}", tensors) for i, v in enumerate(value)]
    return value


def _join(value: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(value, dict):
        if TENSOR in value:
            return tensors[value[TENSOR]]
        if INT_KEYS in value:
            return {int(k): _join(v, tensors) for k, v in value[INT_KEYS].items()}
        if TUPLE in value:
            return tuple(_join(v, tensors) for v in value[TUPLE])
        return {k: _join(v, tensors) for k, v in value.items()}
    if isinstance(value, list):
        return [_join(v, tensors) for v in value]
    return value


def save_state(path: Path, state: dict[str, Any]) -> None:
    """Write `path`.safetensors and `path`.json atomically (tensors first, so the JSON marks
    completion)."""
    tensors: dict[str, torch.Tensor] = {}
    tree = _split(state, "s", tensors)
    with atomic_path(path.with_suffix(".safetensors")) as tmp:
        save_file(tensors, str(tmp))
    write_text_atomic(path.with_suffix(".json"), json.dumps(tree, indent=1) + "\n")


def load_state(path: Path) -> dict[str, Any]:
    """Read a state written by save_state, or raise ModelFileError naming the file."""
    meta, weights = path.with_suffix(".json"), path.with_suffix(".safetensors")
    try:
        tree = json.loads(meta.read_text(encoding="utf-8"))
        return _join(tree, load_file(str(weights)))
    except (OSError, ValueError, KeyError, SafetensorError) as err:
        raise ModelFileError(
            f"{weights} / {meta}",
            f"cannot be read as an aa-viz checkpoint ({err})",
            "delete the agent folder and train again (without --resume)",
        ) from err
