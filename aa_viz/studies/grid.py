"""The grid of a study and its cells: `--grid NAME=V1,V2` options parsed against the fields of the
agent configs (SACConfig, EnvConfig, AgentTrainingConfig), and the cells they span, one per
(style, controller, seed, settings), each with a readable, file-system-safe key and its configs."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import re
import types
import typing
from dataclasses import dataclass
from typing import Any

from aa_viz.config import (
    STYLES,
    AgentTrainingConfig,
    ConfigValueError,
    EnvConfig,
    SACConfig,
    changed,
)
from aa_viz.control.pool import agents_to_train
from aa_viz.errors import OptionError

CONFIGS = (SACConfig, EnvConfig, AgentTrainingConfig)
"""The configs a cell trains with; every field of theirs is a setting, except NOT_SETTINGS."""
NOT_SETTINGS = ("seed", "seeds", "workers", "ego_drl_styles", "torch_threads", "device")
"""AgentTrainingConfig fields that say which cells a study has or where they run, not how an agent
trains: seeds are a cell's own axis (--seeds), the Ego_DRL styles pick its controllers, workers,
threads and the device say where and how many at once."""
ALIASES = {"lambda_measure": "violation_measure"}
"""Other names the grid accepts: the lambda measure is SACConfig.violation_measure."""
TUPLE_SEPARATOR = "x"
"""Between the widths of a network in a grid value and a cell key: actor_hidden=64x64x64,128x128."""
MAX_KEY = 200
"""[characters] longest cell key; a longer one is cut and ends in a hash of the whole."""
SAFE_KEY = re.compile(r"[A-Za-z0-9._=+-]+")


def setting_fields() -> dict[str, type]:
    """Every setting a grid may vary: field name -> the config class it belongs to (no field name
    is shared by two of CONFIGS)."""
    return {
        f.name: cls
        for cls in CONFIGS
        for f in dataclasses.fields(cls)
        if f.name not in NOT_SETTINGS
    }


def _hint(name: str) -> Any:
    return typing.get_type_hints(setting_fields()[name])[name]


def parse_value(text: str, hint: Any, option: str) -> Any:
    """`text` as a value of the annotated type `hint` (float, int, bool, str, a Literal, a tuple
    of numbers joined by TUPLE_SEPARATOR, or an optional one: "none"); OptionError naming
    `option` otherwise."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    word = text.strip()

    def bad(what: str) -> OptionError:
        return OptionError(f"{option}", f"{word!r} is not {what}", f"give {what}")

    if origin in (typing.Union, types.UnionType):
        if word.lower() == "none" and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return parse_value(word, inner, option)
    if origin is typing.Literal:
        if word not in args:
            raise bad(f"one of {', '.join(map(str, args))}")
        return word
    if origin is tuple:
        kind = args[0]
        try:
            return tuple(kind(part) for part in word.split(TUPLE_SEPARATOR) if part)
        except ValueError:
            what = "whole numbers" if kind is int else "numbers"
            raise bad(f"{what} joined by {TUPLE_SEPARATOR!r}, e.g. 64x64 or 0.5x0.5x4") from None
    if hint is bool:
        if word.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise bad("true or false")
        return word.lower() in ("true", "1", "yes")
    if hint is int:
        try:
            return int(word)
        except ValueError:
            raise bad("a whole number") from None
    if hint is float:
        try:
            return float(word)
        except ValueError:
            raise bad("a number") from None
    return word


def parse_grid(items: list[str]) -> dict[str, tuple]:
    """`NAME=V1,V2,...` options as {field name: values}, names by SETTING field (or ALIASES),
    values parsed to the field's type, each name once. OptionError naming the option otherwise,
    listing the valid names."""
    fields = setting_fields()
    grid: dict[str, tuple] = {}
    for item in items:
        option = f"--grid {item}"
        name, sep, values = item.partition("=")
        name = name.strip().replace("-", "_")
        name = ALIASES.get(name, name)
        if not sep or not values.strip():
            raise OptionError(
                option, "is not NAME=V1,V2,...", "give e.g. --grid cost_margin=0,0.05"
            )
        if name not in fields:
            valid = sorted([*fields, *ALIASES])
            raise OptionError(
                option,
                f"names no setting: {name!r} is not a field of SACConfig, EnvConfig or "
                "AgentTrainingConfig",
                f"use one of: {', '.join(valid)}",
            )
        if name in grid:
            raise OptionError(option, f"repeats {name!r}", "give each setting once, all values")
        parsed = tuple(parse_value(v, _hint(name), option) for v in values.split(","))
        if len(set(parsed)) != len(parsed):
            raise OptionError(option, "lists a value twice", "give each value once")
        grid[name] = parsed
    return grid


def format_value(value: Any) -> str:
    """A setting's value as it appears in a cell key (deterministic, file-system safe)."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, tuple):
        return TUPLE_SEPARATOR.join(str(v) for v in value)
    return str(value).lower() if value is None else str(value)


def cell_key(style: str, controller: str, seed: int, settings: tuple[tuple[str, Any], ...]) -> str:
    """`<style>-<controller>-seed<seed>` then `__<name>=<value>` per setting in name order: the
    name of the cell's folder."""
    parts = [f"{style}-{controller}-seed{seed}"]
    parts += [f"{name}={format_value(value)}" for name, value in sorted(settings)]
    key = "__".join(parts)
    assert SAFE_KEY.fullmatch(key), key
    if len(key) > MAX_KEY:
        key = f"{key[: MAX_KEY - 14]}__{hashlib.sha256(key.encode()).hexdigest()[:12]}"
    return key


@dataclass(frozen=True)
class Cell:
    """One training of a study: an agent (`controller`) of `style` with `seed`, trained with the
    study's base configs changed by `settings` ((field name, value) pairs in name order)."""

    style: str
    controller: str
    seed: int
    settings: tuple[tuple[str, Any], ...] = ()

    @property
    def key(self) -> str:
        return cell_key(self.style, self.controller, self.seed, self.settings)

    @property
    def label(self) -> str:
        """The settings as one readable string (`cost_margin=0.05, violation_measure=step`), or
        "base" without any."""
        return ", ".join(f"{n}={format_value(v)}" for n, v in self.settings) or "base"

    def configs(
        self, base: tuple[SACConfig, EnvConfig, AgentTrainingConfig]
    ) -> tuple[SACConfig, EnvConfig, AgentTrainingConfig]:
        """The base configs with this cell's settings and seed (one seed, in this process), the
        environment's for the cell's style (EnvConfig.for_style);
        OptionError naming the cell when a setting makes a config invalid."""
        fields = setting_fields()
        try:
            out = []
            for cfg in base:
                changes = {n: v for n, v in self.settings if fields[n] is type(cfg)}
                if isinstance(cfg, AgentTrainingConfig):
                    changes |= {"seed": self.seed, "seeds": 1, "workers": 1}
                out.append(changed(cfg, changes))
        except ConfigValueError as err:
            raise OptionError(
                f"study cell {self.key}", f"{err.where} {err.problem}", err.fix
            ) from err
        sac, env, train = out
        return sac, env.for_style(self.style), train


def cells(
    styles: list[str], ego_drl_styles: tuple[str, ...], seeds: list[int], grid: dict[str, tuple]
) -> list[Cell]:
    """Every cell: the agents of aa_viz.control.pool.agents_to_train (C-DRL per style, Ego_DRL
    for `ego_drl_styles`), each with every seed and every combination of the grid's values, in
    that order."""
    names = sorted(grid)
    combos = [
        tuple(zip(names, values, strict=True))
        for values in itertools.product(*map(grid.get, names))
    ]
    return [
        Cell(style, controller, seed, settings)
        for style, controller in agents_to_train(styles, ego_drl_styles)
        for seed in seeds
        for settings in combos
    ]


def parse_styles(text: str) -> list[str]:
    """`all` or a comma-separated list of styles, in STYLES order."""
    names = list(STYLES) if text.strip() == "all" else [s.strip() for s in text.split(",") if s]
    unknown = [s for s in names if s not in STYLES]
    if unknown or not names:
        raise OptionError(
            f"--styles {text}",
            f"names no style {unknown}" if unknown else "names no style",
            f"give all or a comma-separated subset of {','.join(STYLES)}",
        )
    return [s for s in STYLES if s in names]
