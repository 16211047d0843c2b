"""The shielded regressor (`shielded_dnn`): a style's DNN with a discrete-time control-barrier
filter that keeps the time headway at or above omega; the bar the constrained agents must clear.

The barrier is h = gap - omega_s * v (h >= 0 is headway >= omega_s). With the leader's current
acceleration held over one step dt, the next h is linear in the ego's acceleration a, and the
discrete CBF condition h(t + dt) >= (1 - decay) h(t) gives an upper bound on a:

    a <= (decay * h + rel_v * dt + lead_a * dt^2 / 2) / (omega_s * dt + dt^2 / 2)

The shield applies min(a_dnn, bound) (then the usual limits [a_min, a_max]). Its two parameters,
the kept headway omega_s = omega + margin [s] and decay in (0, 1], are chosen on the style's
training traces only: the fewest avoidable violations (below omega after first reaching it), then
the fewest close calls (the same count against omega + CLOSE_CALL_MARGIN: a tie on violations goes
to the set that keeps a margin the leader's recorded-position noise cannot erase), then the lowest
RMSE to the regressor after recovery. A second set is fitted the same way with the
ego driven within the agents' action-change limit (EnvConfig.max_delta_a per step): the shield
that a shielded residual agent acts on (aa_viz.control.env.action_origin), since a filter that
brakes hard and late cannot be followed under that limit."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import polars as pl
import torch

from aa_viz.config import EnvConfig
from aa_viz.data.batches import TraceBatch
from aa_viz.driving.drive import Controller, drive, leader_features, predict
from aa_viz.errors import ModelFileError
from aa_viz.predictors.controllers import dnn_controller
from aa_viz.predictors.model_files import read_model_json
from data_adapters.io import write_text_atomic

FORMAT = "aa-viz-shield/2"
"""Marker in every shield JSON (2: fitted with close calls, and within the agents' limit)."""
OLDER_FORMATS = ("aa-viz-shield/1",)
"""Markers of shield JSONs fitted by an earlier rule: style_shield fits them again."""
CLOSE_CALL_MARGIN = 0.01
"""[s] the margin above omega that close calls are counted against. By measurement on the bundled
sample: the leader's recorded position moves by up to 0.095 m (99th percentile) more or less than
its recorded speed and acceleration say in one step, 0.007 s of headway at the ego's speed."""
MARGINS = (0.0, 0.02, 0.05, 0.1, 0.2, 0.3)
"""[s] candidate margins above omega for the kept headway omega_s. Our choice."""
DECAYS = (0.02, 0.05, 0.1, 0.2, 0.4, 1.0)
"""[-] candidate CBF decay rates per step: small = brake early and gently, 1 = only the next
step must be safe. Our choice."""


@dataclass(frozen=True)
class ShieldParams:
    """The shield's parameters (see the module docstring)."""

    omega: float = 1.0
    """[s] the headway the barrier keeps, omega + margin."""
    decay: float = 0.2
    """[-] the discrete CBF decay rate in (0, 1]."""

    def __post_init__(self) -> None:
        if not (self.omega > 0 and 0 < self.decay <= 1):
            raise ValueError(f"shield needs omega > 0 and 0 < decay <= 1, got {self}")


def shield_bound(
    state: dict[str, torch.Tensor],
    omega: float | torch.Tensor,
    decay: float | torch.Tensor,
    dt: float,
) -> torch.Tensor:
    """[m/s^2] the largest acceleration that keeps the discrete CBF condition for `state` (the
    uncapped `gap` and `rel_v` of aa_viz.driving.drive's state, the leader's `lead_a`); omega [s]
    and decay broadcast against the state (a population of [P, 1] parameters)."""
    h = state["gap"] - omega * state["ego_v"]
    reach = state["rel_v"] * dt + 0.5 * state["lead_a"] * dt * dt
    return (decay * h + reach) / (omega * dt + 0.5 * dt * dt)


def shield_filter(
    a: torch.Tensor,
    state: dict[str, torch.Tensor],
    omega: float | torch.Tensor,
    decay: float | torch.Tensor,
    dt: float,
) -> torch.Tensor:
    """[m/s^2] the acceleration `a` lowered to the shield's bound in `state` wherever it is above
    it: what the shield makes of the regressor's a_pred (omega and decay as in shield_bound)."""
    return torch.minimum(a, shield_bound(state, omega, decay, dt))


def shielded_controller(
    regressor: torch.nn.Module,
    omega: float | torch.Tensor,
    decay: float | torch.Tensor,
    dt: float,
) -> Controller:
    """The regressor's acceleration through shield_filter."""

    dnn = dnn_controller(regressor)
    return lambda s: shield_filter(dnn(s), s, omega, decay, dt)


def shield_controller(regressor: torch.nn.Module, p: ShieldParams, dt: float) -> Controller:
    """The shielded regressor with parameters `p`."""
    return shielded_controller(regressor, p.omega, p.decay, dt)


def shield_scores(
    batch: TraceBatch,
    regressor: torch.nn.Module,
    omegas: list[float],
    decays: list[float],
    env: EnvConfig,
    delta_limit: float | None = None,
) -> pl.DataFrame:
    """Per parameter pair (omega_s, decay), driven together as one population on `batch` (within
    the action-change limit `delta_limit` [m/s^2 per step], None: none): the avoidable violations
    (steps below env.omega after the headway first reached it, collisions included) and the RMSE
    [m/s^2] to the regressor after that point, and the close calls (the same count against
    env.omega + CLOSE_CALL_MARGIN)."""
    omega = torch.tensor(omegas, dtype=torch.float64).reshape(-1, 1)
    decay = torch.tensor(decays, dtype=torch.float64).reshape(-1, 1)
    controller = shielded_controller(regressor, omega, decay, env.dt)
    track = drive(batch, controller, env.dt, env, population=len(omegas), delta_limit=delta_limit)
    valid = batch.mask & track["alive"]
    below, recovered = below_after_reaching(track, valid, env.omega)
    close, reached_close = below_after_reaching(track, valid, env.omega + CLOSE_CALL_MARGIN)
    lead = leader_features(batch, slice(None))
    inputs = {name: value.expand_as(track["ego_v"]) for name, value in lead.items()}
    inputs |= {"ego_v": track["ego_v"], "headway": track["headway"].clamp(max=env.headway_cap)}
    a_pred = predict(regressor.eval(), {k: v[recovered] for k, v in inputs.items()})
    err = torch.zeros_like(track["ego_a"])
    err[recovered] = (track["ego_a"][recovered] - a_pred.to(torch.float64).reshape(-1)) ** 2
    n = recovered.sum(dim=(1, 2))
    return pl.DataFrame(
        {
            "omega": omegas,
            "decay": decays,
            "avoidable_violations": (below & recovered).sum(dim=(1, 2)).numpy(),
            "close_calls": (close & reached_close).sum(dim=(1, 2)).numpy(),
            "rmse_after": (err.sum(dim=(1, 2)) / n.clamp(min=1)).sqrt().numpy(),
        }
    )


def below_after_reaching(
    track: dict[str, torch.Tensor], valid: torch.Tensor, threshold: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per step of a drive `track`: below the headway `threshold` [s] (or collided), and at or
    after the first `valid` step at or above it."""
    below = (track["headway"] < threshold) | (track["gap"] <= 0)
    reached = torch.cummax((~below & valid).to(torch.int64), dim=-1).values.bool() & valid
    return below, reached


def fit_shield(
    batch: TraceBatch,
    regressor: torch.nn.Module,
    env: EnvConfig,
    delta_limit: float | None = None,
) -> tuple[ShieldParams, pl.DataFrame]:
    """The grid MARGINS x DECAYS scored on `batch` (training traces; driven within `delta_limit`,
    as shield_scores), and the best parameters (best_shield)."""
    pairs = list(product(MARGINS, DECAYS))
    omegas, decays = [env.omega + m for m, _ in pairs], [d for _, d in pairs]
    grid = shield_scores(batch, regressor, omegas, decays, env, delta_limit).with_columns(
        margin=pl.Series([m for m, _ in pairs])
    )
    return best_shield(grid)


def best_shield(grid: pl.DataFrame) -> tuple[ShieldParams, pl.DataFrame]:
    """The best parameters of a scored grid (shield_scores with a `margin` column): fewest
    avoidable violations, then fewest close calls, then lowest RMSE after recovery, then the
    smallest margin and decay; and the grid in that order."""
    grid = grid.sort("avoidable_violations", "close_calls", "rmse_after", "margin", "decay")
    best = grid.row(0, named=True)
    return ShieldParams(omega=best["omega"], decay=best["decay"]), grid


WITHIN_LIMIT = "within_limit"
"""The key of the parameters fitted within the agents' action-change limit in a shield JSON."""


def save_shield(
    path: Path,
    p: ShieldParams,
    style: str,
    grid: pl.DataFrame,
    within_limit: tuple[float, ShieldParams, pl.DataFrame] | None = None,
) -> Path:
    """Write the shield's parameters and fit grid, and those fitted within an action-change
    limit (`within_limit`: the limit [m/s^2 per step], parameters, grid)."""
    doc = {"format": FORMAT, "style": style, "params": dataclasses.asdict(p)}
    doc["fit"] = grid.to_dicts()
    if within_limit is not None:
        limit, q, limited = within_limit
        doc[WITHIN_LIMIT] = {
            "max_delta_a": limit,
            "params": dataclasses.asdict(q),
            "fit": limited.to_dicts(),
        }
    write_text_atomic(path, json.dumps(doc, indent=1))
    return path


class OlderShieldError(ModelFileError):
    """A shield JSON fitted by an earlier rule (OLDER_FORMATS)."""


def load_shield(path: Path, within_limit: bool = False) -> ShieldParams:
    """The shield parameters saved at `path` (those fitted within the agents' action-change
    limit with `within_limit`); ModelFileError for a missing or foreign file, OlderShieldError
    for one of an earlier fit rule."""
    fix = "re-run `aa-viz train-regressors RUN` to fit the shield again"
    doc = read_model_json(path, "shield", FORMAT, fix, older=OLDER_FORMATS)
    if doc["format"] in OLDER_FORMATS:
        raise OlderShieldError(f"shield {path}", "was fitted by an earlier rule", fix)
    if within_limit:
        doc = doc.get(WITHIN_LIMIT)
        if not isinstance(doc, dict):
            raise ModelFileError(f"shield {path}", f"has no {WITHIN_LIMIT} parameters", fix)
    params = doc.get("params")
    names = {f.name for f in dataclasses.fields(ShieldParams)}
    if not isinstance(params, dict) or set(params) != names:
        raise ModelFileError(f"shield {path}", f"needs params with exactly {sorted(names)}", fix)
    try:
        return ShieldParams(**{k: float(v) for k, v in params.items()})
    except (TypeError, ValueError) as err:
        raise ModelFileError(f"shield {path}", f"has invalid params ({err})", fix) from err
