"""Frozen configuration dataclasses with the paper's values as defaults. Every field documents its
unit and its source (equation, table or section of Selvaraj et al. 2024, or the cited work)."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import numbers
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, NoReturn

from aa_viz.errors import OptionError
from data_adapters.bounds import ACCELERATION, HEADWAY, SPEED, TIME_STEP, Bound
from data_adapters.schema import STYLES

Profile = Literal["quick", "paper"]


# --- validation ----------------------------------------------------------------------------
# Every config checks its fields when built (from code, the command line or a saved model's
# JSON): types first, then each value against its documented range, so that an absurd value
# (dt = -1, a_min > a_max, NaN) is an OptionError naming the option, not NaN metrics later.
OPTION_PREFIXES: dict[str, str] = {
    "FollowingConfig": "",
    "StylesConfig": "styles",
    "TraceLabelConfig": "label",
    "RegressorConfig": "dnn",
    "CalibrationConfig": "fit",
    "EnvConfig": "",
    "SACConfig": "",
    "AgentTrainingConfig": "",
    "IdentifierConfig": "identifier",
    "CutInConfig": "cut_in",
}
"""The command-line prefix of each config's fields (aa_viz.commands: `--dnn-hidden` for
RegressorConfig.hidden, `--dt` for EnvConfig.dt in train-agents and FollowingConfig.dt in
ingest), so that an error names the option to change."""

MAX_LAYER_WIDTH = 4096
"""[units] widest hidden layer of any network (the regressor, the actor, the critics): 16 times
the paper's widest (256, Tables I and III). A saved model asking for more is refused before
anything is allocated (hidden=[20000, 20000, 8] would take 1.6 GB). Our choice."""
MAX_HIDDEN_LAYERS = 8
"""[layers] most hidden layers of any network (the paper's have 2 or 3). Our choice."""
MAX_PARAMETERS = 10_000_000
"""[parameters] most weights and biases of one network: 40 MB of float32 (the paper's largest,
the 256-256-128 regressor, has about 100 k). Our choice."""
MAX_BUFFER = 20_000_000
"""[transitions] largest replay buffer: 20 times Table III's 1 M, 1.3 GB at 64 bytes per
transition. Our choice."""
MAX_POPULATION = 10_000
"""[candidates] largest differential-evolution population per generation. Our choice."""


class ConfigValueError(OptionError):
    """An invalid config value, naming the option and the config field it sets (`field`), so that
    a saved model's loader can name the field of the file instead."""

    def __init__(self, config: str, field: str, problem: str, fix: str) -> None:
        self.config, self.field = config, field
        super().__init__(f"option {option_name(config, field)} ({config}.{field})", problem, fix)

    def __reduce__(self):  # pickles with its four fields (errors cross process pools)
        return type(self), (self.config, self.field, self.problem, self.fix)


def option_name(config: str, name: str) -> str:
    """The command-line option that sets field `name` of the config class named `config`."""
    prefix = OPTION_PREFIXES.get(config, "")
    return "--" + (f"{prefix}_{name}" if prefix else name).replace("_", "-")


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_number(value: Any) -> bool:
    """A real number (numpy's included), not a boolean."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _type_problem(value: Any, hint: Any) -> str | None:
    """What `value` should be instead, when it is not of the annotated type `hint`."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is float:
        return None if _is_number(value) else "a number"
    if hint is int:
        whole = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        return None if whole else "a whole number"
    if hint is bool:
        return None if isinstance(value, bool) else "true or false"
    if hint is str:
        return None if isinstance(value, str) else "text"
    if origin is Literal:
        ok = any(type(value) is type(a) and value == a for a in args)
        return None if ok else f"one of {', '.join(map(str, args))}"
    if origin in (typing.Union, types.UnionType):
        problems = [_type_problem(value, a) for a in args if a is not type(None)]
        if (value is None and type(None) in args) or any(p is None for p in problems):
            return None
        return " or ".join(p for p in problems if p) + (" or null" if type(None) in args else "")
    if origin is tuple:
        element = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        plural = {float: "numbers", int: "whole numbers", str: "strings", bool: "booleans"}
        what = f"a list of {plural.get(element, 'values')}" if element else "a list"
        if not isinstance(value, tuple):
            return what
        if element is None and len(value) != len(args):
            return f"a list of {len(args)} values"
        kinds = [element] * len(value) if element else list(args)
        return what if any(_type_problem(v, k) for v, k in zip(value, kinds, strict=True)) else None
    return None


def _fail(cfg: Any, name: str, problem: str, fix: str) -> NoReturn:
    raise ConfigValueError(type(cfg).__name__, name, f"is {getattr(cfg, name)!r}: {problem}", fix)


def check_types(cfg: Any) -> None:
    """ConfigValueError for the first field whose value is not of its annotated type."""
    for f in dataclasses.fields(cfg):
        problem = _type_problem(getattr(cfg, f.name), _hints(type(cfg))[f.name])
        if problem:
            _fail(cfg, f.name, f"must be {problem}", f"give {problem}")


def _range_text(low: float, high: float, low_open: bool, high_open: bool, unit: str) -> str:
    if low > -math.inf and high < math.inf and not (low_open or high_open):
        text = f"from {low:g} to {high:g}"
    else:
        parts = []
        if low > -math.inf:
            parts.append(f"{'>' if low_open else '>='} {low:g}")
        if high < math.inf:
            parts.append(f"{'<' if high_open else '<='} {high:g}")
        text = " and ".join(parts) if parts else "a finite number"
    return f"{text} {unit}".strip()


def check_range(
    cfg: Any,
    name: str,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
    fix: str = "",
    allow_inf: bool = False,
) -> None:
    """ConfigValueError unless field `name` (a number, or each number of a tuple) is finite (or
    +inf where `allow_inf`) and within [low, high] (ends excluded where open)."""
    value = getattr(cfg, name)
    for v in value if isinstance(value, tuple) else (value,):
        finite = math.isfinite(v) or (allow_inf and v == math.inf)
        above = v > low if low_open else v >= low
        below = v < high if high_open else v <= high
        if not (finite and above and (below or (allow_inf and v == math.inf))):
            rule = _range_text(low, high, low_open, high_open, unit)
            finite_first = "finite and " if not math.isfinite(v) and "finite" not in rule else ""
            _fail(cfg, name, f"must be {finite_first}{rule}", fix or f"give a value {rule}")


def check_bound(cfg: Any, name: str, bound: Bound, fix: str = "") -> None:
    """ConfigValueError unless field `name` lies within the plausibility bound `bound`."""
    check_range(
        cfg,
        name,
        bound.low,
        bound.high,
        low_open=bound.low_open,
        unit=bound.unit,
        fix=fix or f"give a {bound.quantity} {bound.describe()} ({bound.reason.split(';')[0]})",
    )


def mlp_parameters(n_in: int, hidden: tuple[int, ...], n_out: int) -> int:
    """Weights and biases of a fully connected network n_in -> hidden... -> n_out."""
    sizes = (n_in, *hidden, n_out)
    return sum(a * b + b for a, b in itertools.pairwise(sizes))


def _check_network(cfg: Any, name: str, n_in: int, n_out: int) -> None:
    """ConfigValueError unless field `name` lists 1 to MAX_HIDDEN_LAYERS widths of 1 to
    MAX_LAYER_WIDTH units, and the network has at most MAX_PARAMETERS parameters."""
    hidden = getattr(cfg, name)
    if not 1 <= len(hidden) <= MAX_HIDDEN_LAYERS:
        _fail(
            cfg,
            name,
            f"must list 1 to {MAX_HIDDEN_LAYERS} hidden layer widths",
            "give e.g. 256,128,64",
        )
    check_range(
        cfg, name, 1, MAX_LAYER_WIDTH, unit="units", fix=f"give widths of 1 to {MAX_LAYER_WIDTH}"
    )
    count = mlp_parameters(n_in, hidden, n_out)
    if count > MAX_PARAMETERS:
        _fail(
            cfg,
            name,
            f"gives {count:,} parameters, above the maximum {MAX_PARAMETERS:,}",
            "give narrower or fewer layers",
        )


@dataclass(frozen=True)
class FollowingConfig:
    """Car-following trace extraction (paper Sec. IV-A)."""

    dt: float = 0.08
    """[s] analysis step; the paper's sampling interval Delta t = 80 ms (Sec. III-C, IV-A)."""
    min_duration_s: float = 10.0
    """[s] shortest trace kept; "minimum 10 s of data" (Sec. IV-A)."""
    min_speed: float = 6.0
    """[m/s] ego speed must stay at or above this throughout a trace (Sec. IV-A); a slower sample
    splits the trace and each piece of min_duration_s or more is kept."""
    vehicle_classes: tuple[str, ...] = ("car",)
    """follower classes kept, lower case; "vehicle type classification" (Sec. IV-A)."""
    lane_change: Literal["drop_vehicle", "split"] = "drop_vehicle"
    """"absence of lane changes" (Sec. IV-A): drop every vehicle that changes lane (default), or
    split its trace at each lane change."""
    max_gap_s: float = 0.3
    """[s] a hole in the source data longer than this splits a trace; shorter holes (a few samples)
    are bridged by interpolation. Our choice."""
    max_duration_s: float | None = None
    """[s] cut traces longer than this into consecutive windows of round(max_duration_s / dt) steps,
    each a trace of its own (the trace id's last field counts the windows); a last window shorter
    than min_duration_s is dropped. None or inf keeps whole traces; `aa-viz ingest` sets 20 s for
    the sources sample and openacc when unset. Our choice."""

    def __post_init__(self) -> None:
        check_types(self)
        check_bound(self, "dt", TIME_STEP, "give the analysis step in seconds (the paper: 0.08)")
        check_range(self, "min_duration_s", 0.0, unit="s", fix="give seconds >= 0 (paper: 10)")
        check_range(self, "min_speed", 0.0, SPEED.high, unit="m/s", fix="give m/s >= 0 (paper: 6)")
        check_range(self, "max_gap_s", 0.0, unit="s", fix="give seconds >= 0 (default 0.3)")
        if self.max_duration_s is not None:
            check_range(
                self,
                "max_duration_s",
                0.0,
                low_open=True,
                unit="s",
                allow_inf=True,
                fix="give seconds > 0, or inf for whole traces",
            )


@dataclass(frozen=True)
class CutInConfig:
    """Cut-in scenarios from data (aa_viz.data.cut_ins): which leader changes of a follower count
    as a cut-in (the new leader appears closer), and the window kept around each."""

    min_gap_jump_m: float = 3.0
    """[m] the gap must fall by at least this from the last sample with the old leader to the
    first with the new one. Our choice: well above highD's position noise (decimetres), below one
    car length, so a merging car counts and a leader's id flicker at the same gap does not."""
    min_before_s: float = 2.0
    """[s] the old leader must have been followed at least this long (its first to its last
    sample): the follower was car-following before the cut-in. Our choice."""
    min_after_s: float = 4.0
    """[s] the new leader must then be followed at least this long (its first to its last
    sample): the merging car stays, it is not a passing flicker of the leader id. Our choice."""
    before_s: float = 4.0
    """[s] a scenario starts this long before the cut-in (later where the old leader's samples or
    the trace start later). Our choice: enough steady following to start a controller from."""
    after_s: float = 12.0
    """[s] a scenario ends this long after the cut-in (earlier where the new leader's samples or
    the trace end earlier). Our choice: room for the headway to recover after a close cut-in."""

    def __post_init__(self) -> None:
        check_types(self)
        check_range(self, "min_gap_jump_m", 0.0, low_open=True, unit="m", fix="give metres > 0")
        for name in ("min_before_s", "before_s"):
            check_range(self, name, 0.0, unit="s", fix="give seconds >= 0")
        for name in ("min_after_s", "after_s"):
            check_range(self, name, 0.0, low_open=True, unit="s", fix="give seconds > 0")


@dataclass(frozen=True)
class StylesConfig:
    """Rule-based classifier thresholds (paper Sec. III-A, Kesting et al. 2008; rule table:
    aa_viz.styles.classify)."""

    headway_aggressive: float = 1.0
    """[s] aggressive drivers keep a headway at or below this; the edge between branches H1
    (headway <= this) and H2 (Sec. III-A, Kesting et al. 2008)."""
    headway_normal: float = 1.5
    """[s] normal drivers aim for about this headway; the edge between branches H2 (headway <= this)
    and H3. Conservative drivers aim for 1.8 s and above, a target inside H3 that the tree reaches
    by its H3 leaves, not by a split (Sec. III-A, Kesting et al. 2008)."""
    rel_v_deadband: float = 0.3
    """[m/s] the gap counts as steady while |rel_v| <= this, closing below -this, opening above.
    Our choice (a little above highD's speed noise)."""
    accel_deadband: float = 0.1
    """[m/s^2] ego and lead accelerations count as matched while |lead_a - ego_a| <= this. Our
    choice (it puts the acceleration modes of the tags near the paper's -0.2 / 0 / +0.2,
    Sec. IV-B)."""
    horizon: float = 2.0
    """[s] anticipation horizon tau: an acceleration difference that works against the current
    rel_v reverses it when rel_v + tau * (lead_a - ego_a) leaves the closing (opening) band.
    Our choice (Sec. III-A: the difference anticipates the coming change of rel_v)."""

    def __post_init__(self) -> None:
        check_types(self)
        for name in ("headway_aggressive", "headway_normal", "horizon"):
            check_bound(self, name, HEADWAY)
        for name in ("rel_v_deadband", "accel_deadband"):
            check_range(self, name, 0.0, fix="give a finite, non-negative dead band")
        if not 0.0 < self.headway_aggressive < self.headway_normal:
            raise OptionError(
                "options headway_aggressive / headway_normal",
                f"need 0 < {self.headway_aggressive} < {self.headway_normal}",
                "give a smaller aggressive than normal headway, both in seconds",
            )
        for name in ("rel_v_deadband", "accel_deadband"):
            if not getattr(self, name) >= 0.0:
                raise OptionError(f"option {name}", "must be >= 0", "give a non-negative dead band")
        if not self.horizon > 0.0:
            raise OptionError(
                "option horizon", "must be > 0", "give the anticipation horizon in seconds"
            )


@dataclass(frozen=True)
class IdentifierConfig:
    """Online style identification (aa_viz.styles.online): the trailing window, the hysteresis,
    the learnt classifier, and the spliced traces of its evaluation
    (aa_viz.styles.identification_eval)."""

    window_s: float = 10.0
    """[s] length W of the trailing window both identifiers read (the driver's last W seconds).
    Chosen by measurement on runs/demo among 2, 4, 6, 8, 10 s
    (aa_viz.styles.identification_eval.window_table): the highest accuracy on warm steps and
    share of traces held for both identifiers."""
    dt: float = 0.08
    """[s] sample step of the traces; a window holds round(window_s / dt) samples. The paper's
    Delta t = 80 ms (FollowingConfig.dt)."""
    margin: float = 0.1
    """[-] hysteresis: the identified style changes only when another style's share (or
    probability) exceeds every other style's, the current one's included, by more than this.
    Our choice."""
    hidden: tuple[int, ...] = (16,)
    """[units] hidden layer widths of the learnt classifier, an MLP with ReLU. Our choice (small:
    8 inputs, 3 outputs)."""
    epochs: int = 300
    """[epochs] full-batch Adam steps of the learnt classifier's training. Our choice."""
    learning_rate: float = 0.01
    """[-] Adam step size of the learnt classifier. Our choice."""
    balanced: bool = False
    """weight each training row by the inverse of its label's row count (True), or every row
    alike (False). Our choice, by measurement on runs/demo: balancing lowered the learnt
    identifier's accuracy on warm steps at every window."""
    seed: int = 0
    """seed of the learnt classifier's initial weights."""
    splice_at_s: float = 10.0
    """[s] a spliced trace keeps this much of its first trace before the join. Our choice."""
    min_after_s: float = 10.0
    """[s] a spliced trace keeps at least this much of its second trace after the join. Our
    choice."""
    headway_tolerance: float = 0.1
    """[s] a join needs |headway difference| <= this between the first trace's state it replaces
    and the second trace's state it continues with. Our choice."""
    speed_tolerance: float = 1.0
    """[m/s] a join needs |ego speed difference| <= this, as for headway_tolerance. Our
    choice."""
    splices_per_change: int = 20
    """[traces] spliced traces kept per ordered pair of styles (the best-matching joins). Our
    choice."""

    def __post_init__(self) -> None:
        check_types(self)
        check_range(self, "window_s", 0.0, low_open=True, unit="s", fix="give seconds > 0")
        check_bound(self, "dt", TIME_STEP, "give the sample step in seconds (the paper: 0.08)")
        check_range(self, "margin", 0.0, 1.0, fix="give a share from 0 to 1")
        _check_network(self, "hidden", 8, 3)
        check_range(self, "epochs", 1, fix="give a whole number >= 1")
        check_range(self, "learning_rate", 0.0, low_open=True, fix="give a step size > 0")
        check_range(self, "seed", 0, fix="give a whole number >= 0")
        for name in ("splice_at_s", "min_after_s"):
            check_range(self, name, 0.0, low_open=True, unit="s", fix="give seconds > 0")
        for name in ("headway_tolerance", "speed_tolerance"):
            check_range(self, name, 0.0, fix="give a tolerance >= 0")
        check_range(self, "splices_per_change", 1, fix="give a whole number >= 1")


@dataclass(frozen=True)
class TraceLabelConfig:
    """How a trace's label follows from the shares of its action tags (paper Sec. III-A)."""

    min_share: float = 0.0
    """[-] the largest share must reach this for a label; otherwise the label is null. Our
    choice."""
    tie_break: tuple[str, ...] = ("normal", "conservative", "aggressive")
    """order that breaks ties between equal largest shares. Our choice."""

    def __post_init__(self) -> None:
        check_types(self)
        if not 0.0 <= self.min_share <= 1.0:
            raise OptionError(
                "option min_share", f"{self.min_share} is not in [0, 1]", "give a share from 0 to 1"
            )
        if sorted(self.tie_break) != sorted(STYLES):
            raise OptionError(
                "option tie_break",
                f"{','.join(self.tie_break)!r} is not an order of the three styles",
                f"list each of {', '.join(STYLES)} once, e.g. normal,conservative,aggressive",
            )


REGRESSOR_INPUTS = 8
"""Inputs of the regressor: the eight Eq. (3) features (aa_viz.driving.drive.FEATURES)."""


@dataclass(frozen=True)
class RegressorConfig:
    """DNN acceleration regressor of one style (paper Sec. III-B, Eq. 3-4, Table I)."""

    hidden: tuple[int, ...] = (256, 128, 64)
    """units of the three hidden layers (Table I)."""
    dropout: tuple[float, ...] = (0.2, 0.15, 0.1)
    """dropout rate after each hidden layer (Table I)."""
    lr: float = 1e-4
    """Adam learning rate (Table I)."""
    batch_size: int = 64
    """mini-batch size (Table I)."""
    min_delta: float = 0.001
    """[m/s^2] early stopping: a validation MAE improvement below this counts as none
    (Sec. IV-C)."""
    patience: int = 5
    """[epochs] early stopping patience (Sec. IV-C)."""
    max_epochs: int = 200
    """[epochs] upper bound on training length. Our choice (the paper stops early)."""
    split: tuple[float, float, float] = (0.65, 0.15, 0.20)
    """train / validation / test shares (Sec. IV-C)."""
    split_by: Literal["trace", "row"] = "trace"
    """the paper does not say; by trace (no trace crosses splits) by default, by row as an
    option."""
    seed: int = 0
    """seed of the row split (by="row"), weight initialisation and batch order."""
    max_train_rows: int = 0
    """[rows] cap on training rows, a seeded random subset (0: all). Our choice; the quick profile
    sets it."""

    def __post_init__(self) -> None:
        check_types(self)
        _check_network(self, "hidden", REGRESSOR_INPUTS, 1)
        if len(self.dropout) != len(self.hidden):
            _fail(
                self,
                "dropout",
                f"lists {len(self.dropout)} rates for {len(self.hidden)} hidden layers",
                "give one dropout rate per hidden layer",
            )
        check_range(self, "dropout", 0.0, 1.0, high_open=True, fix="give rates from 0 to < 1")
        check_range(self, "lr", 0.0, 1.0, fix="give a learning rate >= 0 (Table I: 1e-4)")
        check_range(self, "batch_size", 1, fix="give a whole number >= 1 (Table I: 32 or 64)")
        check_range(self, "min_delta", 0.0, unit="m/s^2", fix="give m/s^2 >= 0 (paper: 0.001)")
        check_range(self, "patience", 0, fix="give epochs >= 0 (paper: 5)")
        check_range(self, "max_epochs", 1, fix="give epochs >= 1")
        check_range(self, "split", 0.0, 1.0, fix="give three shares from 0 to 1")
        if abs(sum(self.split) - 1.0) > 1e-6 or not min(self.split[:2]) > 0:
            _fail(
                self,
                "split",
                "must be train, validation and test shares summing to 1, train and validation "
                "above 0",
                "give e.g. 0.65,0.15,0.2 (Sec. IV-C)",
            )
        check_range(self, "seed", 0, fix="give a whole number >= 0")
        check_range(self, "max_train_rows", 0, fix="give rows >= 0 (0: all)")


# Table I, per style.
REGRESSOR_PRESETS: dict[str, RegressorConfig] = {
    "aggressive": RegressorConfig(hidden=(256, 128, 64), batch_size=32),
    "normal": RegressorConfig(hidden=(256, 256, 128), batch_size=64),
    "conservative": RegressorConfig(hidden=(256, 128, 64), batch_size=64),
}

QUICK_REGRESSOR = {"max_epochs": 8, "max_train_rows": 12_000, "lr": 1e-3}
"""Changes of the `quick` profile (sized so that all three styles train quickly on the bundled
sample): fewer epochs, a row cap, and a 10x learning rate to make up for them. Our choice."""


def regressor_preset(style: str, profile: Profile = "paper") -> RegressorConfig:
    """Table I config of `style`; with profile "quick" the QUICK_REGRESSOR changes applied."""
    if style not in REGRESSOR_PRESETS:
        raise OptionError(
            f"style {style!r}", "is not a driving style", f"use one of: {', '.join(STYLES)}"
        )
    cfg = REGRESSOR_PRESETS[style]
    return dataclasses.replace(cfg, **QUICK_REGRESSOR) if profile == "quick" else cfg


@dataclass(frozen=True)
class CalibrationConfig:
    """IDM-MAE / Gipps calibration (paper Sec. IV-C, "IDM-MAE": parameters chosen to minimise the
    MAE)."""

    objective: Literal["open_loop", "closed_loop"] = "open_loop"
    """open_loop: MAE [m/s^2] of predicted vs measured ego acceleration on the style's training rows
    (the paper's IDM-MAE); closed_loop: RMSE [m] of the simulated gap along the style's training
    traces."""
    population: int = 32
    """candidate parameter vectors per generation of differential evolution. Our choice."""
    generations: int = 40
    """differential-evolution generations of the global stage. Our choice."""
    search_rows: int = 50_000
    """[rows] random subset on which the global stage runs; the polish then uses all rows. Our
    choice."""
    search_traces: int = 48
    """[traces] random subset of training traces for the closed-loop objective. Our choice."""
    polish_iterations: int = 100
    """bounded Nelder-Mead iterations of the polish on all rows (0: none). Our choice."""
    seed: int = 0

    def __post_init__(self) -> None:
        check_types(self)
        check_range(self, "population", 1, MAX_POPULATION, fix="give candidates >= 1 (32)")
        check_range(self, "generations", 1, fix="give generations >= 1 (40)")
        check_range(self, "search_rows", 1, fix="give rows >= 1 (50000)")
        check_range(self, "search_traces", 1, fix="give traces >= 1 (48)")
        check_range(self, "polish_iterations", 0, fix="give iterations >= 0 (0: no polish)")
        check_range(self, "seed", 0, fix="give a whole number >= 0")


@dataclass(frozen=True)
class EnvConfig:
    """Car-following environment (paper Sec. III-C, Eq. 5-12)."""

    dt: float = 0.08
    """[s] control interval Delta t = 80 ms (Sec. III-C, Eq. 12)."""
    a_min: float = -4.0
    """[m/s^2] lowest acceleration action (Sec. III-C)."""
    a_max: float = 4.0
    """[m/s^2] highest acceleration action (Sec. III-C)."""
    max_delta_a: float = 0.24
    """[m/s^2 per step] limit on the change between consecutive actions (Sec. III-C, Salles
    et al. 2022)."""
    omega: float = 1.0
    """[s] safety headway: cost psi = 1 when headway < omega (Eq. 6, Sec. IV-D)."""
    cost_margin: float = 0.0
    """[s] constraint tightening: the agent's cost psi (cost critic, state entry, multiplier) counts
    headways below omega + cost_margin, while violations are reported against omega. 0 is the paper;
    a few hundredths of a second keep a trained agent's brief dips (to 0.99 s, say) above omega. Our
    choice."""
    margin_cost: float = 1.0
    """[-] the agent's cost psi of a step at or above omega but below omega + cost_margin (a step
    below omega costs 1, one at or above omega + cost_margin 0). 1: one threshold at omega +
    cost_margin; 0.5: two levels, so the cost critic tells a step just above omega from one below
    it, and an agent that is inside the margin anyway still pays for sinking under omega. Our
    choice, by the ablation (docs/sections/agents.md)."""
    headway_cap: float = 10.0
    """[s] the headway the agent observes (and the regressor receives) is capped here, so a nearly
    stopped ego (headway = gap / 0.1 m/s) does not feed huge inputs. Our choice."""
    limit_start_episode: int = 100
    """[episodes] curriculum (Sec. III-C: "initial episodes allow unrestricted changes"): before
    this many finished training episodes any change within [a_min, a_max] is allowed. Default: the
    end of the 100 random exploration episodes (Table III). Our choice."""
    limit_ramp_episodes: int = 200
    """[episodes] curriculum: from limit_start_episode the change limit tightens linearly from
    a_max - a_min (no limit) to max_delta_a over this many episodes; 0 switches it on at once. Our
    choice."""
    episode_steps: int = 0
    """[steps] 0: a training episode runs a whole trace from its start to its end (Sec. IV-D).
    N > 0: it runs a window of at most N steps from a random start in the trace (the human's state
    there), for long traces. Evaluation and inference always run whole traces. Our choice."""
    agent_state: Literal["eq7", "eq7_lead_lags"] = "eq7"
    """what the agent observes: "eq7" is Eq. 7's six entries (aa_viz.control.env.OBS_NAMES);
    "eq7_lead_lags" adds the leader's acceleration and speed at t - dt and t - 2 dt, the
    regressor's own lag inputs (Table I), so the actor sees what the model it imitates sees. Not
    in the paper; docs/sections/agents.md has the ablation."""
    action_space: Literal["acceleration", "delta", "residual", "shielded_residual"] = "acceleration"
    """what the actor outputs: "acceleration", the acceleration itself in [a_min, a_max] (Sec.
    III-C), limited to the previous one +- the curriculum's change limit; "delta", the change
    Delta a in [-max_delta_a, max_delta_a] added to the previous acceleration, so that every
    action it can take is one the step executes (the curriculum's limit never binds);
    "residual", a correction in [a_min, a_max] added to the style's regressor's a_pred at the
    state (residual RL, Johannink et al. 2019): a zero action imitates the regressor exactly, and
    the agent learns where to depart from it; "shielded_residual", the same correction added to
    the style's shielded regressor's acceleration (aa_viz.predictors.shield, the shielded_dnn
    controller, fitted on training traces only): a zero action drives as shielded_dnn, and the
    agent learns where the shield brakes more than it must and where the regressor alone would
    be unsafe. Not in the paper; docs/sections/agents.md has the ablation."""
    residual_bound: float = 4.0
    """[m/s^2] the largest correction the actor of a residual or shielded residual action space
    outputs (the others ignore it): the default is a_max, any acceleration in range; a smaller
    one keeps the random exploration and the learnt policy near the regressor (or the shield).
    Our choice."""
    style_residual_bounds: tuple[float, ...] = ()
    """[m/s^2] a residual_bound per style, in the order aggressive, normal, conservative
    (aa_viz.config.STYLES): each style's agents use their own (EnvConfig.for_style) in place of
    residual_bound. Empty: residual_bound for every style; giving --residual-bound alone clears
    them, so that one bound then holds for every style. Our choice, by the ablation
    (docs/sections/agents.md)."""
    safety_layer: bool = False
    """lower every acceleration an agent commands to the largest one from which braking as fast
    as the action-change limit allows, then at a_min, to a standstill keeps the headway at or
    above omega + aa_viz.predictors.shield.CLOSE_CALL_MARGIN all the way, once it is at or above
    omega (below omega, a trace that starts too close: no further below), the leader braking as it
    does until it stands still or holding its speed, and keeps 1 m to a leader braking at a_min
    from now (aa_viz.control.safety_layer): a safety layer on the actions (Dalal et al. 2018),
    applied before the step's limits in training, validation and evaluation alike. Off: the paper,
    the agent alone keeps the constraint. Our choice, by the ablation (docs/sections/agents.md)."""
    layer_cost: float = 0.0
    """[-] with the safety layer, the agent's cost psi of a step whose executed acceleration the
    layer lowered: the step costs the larger of psi and layer_cost, so the cost critic and the
    multiplier see the layer's interventions (once the episode has recovered, as any cost) and the
    agent learns to keep off the layer's bound rather than lean on it (shields that charge the
    agent for their interventions, Alshiekh et al. 2018). 0: the layer's interventions are free;
    the default, since on the bundled sample 0.5 trained the same aggressive agents (the layer
    lowered only steps the cost margin already charged). Our choice, by the ablation
    (docs/sections/agents.md)."""

    def __post_init__(self) -> None:
        check_types(self)
        check_bound(self, "dt", TIME_STEP, "give the control interval in seconds (paper: 0.08)")
        for name in ("a_min", "a_max"):
            check_bound(self, name, ACCELERATION, "give m/s^2 within +-20 (paper: -4 and 4)")
        if not self.a_min < self.a_max:
            _fail(
                self,
                "a_min",
                f"must be below --a-max {self.a_max}",
                "give a_min < a_max, e.g. --a-min -4 --a-max 4 (Sec. III-C)",
            )
        check_range(
            self,
            "max_delta_a",
            0.0,
            ACCELERATION.high - ACCELERATION.low,
            low_open=True,
            unit="m/s^2",
            fix="give m/s^2 per step > 0 (paper: 0.24)",
        )
        check_range(
            self,
            "residual_bound",
            0.0,
            ACCELERATION.high - ACCELERATION.low,
            low_open=True,
            unit="m/s^2",
            fix="give m/s^2 > 0 (default 4, a_max)",
        )
        self.check_style_residual_bounds()
        check_bound(self, "omega", HEADWAY, "give the safety headway in seconds (paper: 1)")
        check_range(self, "cost_margin", 0.0, HEADWAY.high, unit="s", fix="give s >= 0 (0)")
        check_range(self, "margin_cost", 0.0, 1.0, fix="give a cost from 0 to 1 (1)")
        check_range(self, "layer_cost", 0.0, 1.0, fix="give a cost from 0 to 1 (0)")
        if self.layer_cost > 0 and not self.safety_layer:
            _fail(
                self,
                "layer_cost",
                "charges the safety layer's interventions, and the safety layer is off",
                "give --safety-layer true with it, or --layer-cost 0",
            )
        check_range(self, "headway_cap", 0.0, low_open=True, unit="s", fix="give s > 0 (10)")
        for name in ("limit_start_episode", "limit_ramp_episodes", "episode_steps"):
            check_range(self, name, 0, fix="give a whole number >= 0")

    def check_style_residual_bounds(self) -> None:
        bounds = self.style_residual_bounds
        fix = (
            f"give none or {len(STYLES)} bounds > 0 m/s^2, for {', '.join(STYLES)}: e.g. 0.5,0.5,4"
        )
        if bounds and len(bounds) != len(STYLES):
            _fail(self, "style_residual_bounds", f"has {len(bounds)} bounds", fix)
        span = ACCELERATION.high - ACCELERATION.low
        if any(not 0.0 < bound <= span for bound in bounds):
            _fail(self, "style_residual_bounds", f"must be > 0 and <= {span:g} m/s^2", fix)

    def for_style(self, style: str) -> EnvConfig:
        """The config the agents of `style` train and drive with: with style_residual_bounds,
        the style's bound as residual_bound and no per-style bounds; else this config."""
        if not self.style_residual_bounds:
            return self
        bound = self.style_residual_bounds[STYLES.index(style)]
        return dataclasses.replace(self, residual_bound=bound, style_residual_bounds=())


ACTOR_INPUTS = 6
"""Entries of the agent's state (Eq. 7; aa_viz.control.env.OBS_NAMES); the critics see the
action too."""


@dataclass(frozen=True)
class SACConfig:
    """SAC-Lagrangian hyperparameters (paper Table III; the rest SAC-Lagrangian defaults, Ha
    et al. 2020)."""

    actor_hidden: tuple[int, ...] = (128, 256, 128)
    """actor hidden units, three layers (Table III)."""
    critic_hidden: tuple[int, ...] = (128, 128)
    """critic hidden units, two layers of 128 (Table III)."""
    lr: float = 3e-4
    """learning rate of actor, critics and temperature (Table III)."""
    buffer_size: int = 1_000_000
    """replay buffer capacity [transitions] (Table III)."""
    batch_size: int = 128
    """mini-batch size (Table III)."""
    gamma: float = 0.99
    """discount factor (Table III)."""
    random_episodes: int = 100
    """episodes of uniformly random actions before the policy acts (Table III)."""
    update_every: int = 5
    """environment transitions between gradient updates (Table III)."""
    cost_threshold: float = 0.1
    """constraint threshold b on the measured violation rate (Table III, Eq. 4), see
    violation_measure."""
    violation_measure: Literal["episode", "step"] = "episode"
    """what the multiplier's dual ascent measures per finished training episode, compared with b:
    "episode" is 1 when the episode had an avoidable violation (a step below omega after the headway
    had been at or above omega, or a collision), else 0, so lambda settles where at most a share b
    of episodes violate (a chance constraint, close to Eq. 4's bound on the expected cumulative
    cost); "step" is the share of the episode's steps with an avoidable violation (lets an agent
    violate up to b of the time). Steps before a too-close trace first recovers are excluded from
    both: they are not the agent's doing, and would hold lambda at 1 for aggressive traces. They
    still cost 1 in the cost critic, so the agent learns to recover fast. Our reading; the paper
    does not say."""
    stored_action: Literal["proposed", "executed"] = "proposed"
    """the action a transition stores in the replay buffer: "proposed" is the actor's output
    before the step's action-change and speed limits, "executed" the acceleration the step applied
    after them (then the critics learn the value of what was done, and never see actions outside
    the +-max_delta_a band around the previous one once the curriculum is over). The paper does not
    say; docs/sections/agents.md has the ablation."""
    tau: float = 0.005
    """[-] soft target-network update rate (SAC defaults, Haarnoja et al. 2018; Ha et al. 2020)."""
    initial_alpha: float = 1.0
    """[-] initial entropy temperature, tuned automatically from there (Haarnoja et al. 2018,
    CleanRL) unless tune_alpha is off."""
    tune_alpha: bool = True
    """tune the temperature towards target_entropy (Haarnoja et al. 2018); off: alpha stays at
    initial_alpha for the whole training (a fixed temperature, as in the first SAC paper)."""
    target_entropy: float = -1.0
    """[nats] entropy target of the temperature tuning: -dim(A) = -1 (Haarnoja et al. 2018)."""
    initial_lambda: float = 0.5
    """[-] initial normalised Lagrange multiplier lambda = sigmoid(logit) in (0, 1) (Roy et al. 2021
    start from an even weighting). Ego_DRL fixes lambda at 0 instead."""
    lambda_lr: float = 0.05
    """[-] dual-ascent step on the multiplier logit per finished episode, times (measured
    violation - b) (Roy et al. 2021 use gradient ascent on the logit; the step size is our
    choice)."""
    matmul_dtype: Literal["float32", "bfloat16"] = "float32"
    """precision of the networks' matmuls in an update (autocast; weights, losses and Adam stay
    float32). "bfloat16" pays off only on CPUs with bfloat16 matrix units (AMX); on CPUs without
    AMX it is slower than float32 (benchmarks/bench_sac.py times both), hence float32. Not in the
    paper; our choice."""

    def __post_init__(self) -> None:
        check_types(self)
        _check_network(self, "actor_hidden", ACTOR_INPUTS, 2)
        _check_network(self, "critic_hidden", ACTOR_INPUTS + 1, 1)
        check_range(self, "lr", 0.0, 1.0, fix="give a learning rate >= 0 (Table III: 3e-4)")
        check_range(self, "buffer_size", 1, MAX_BUFFER, fix="give transitions (Table III: 1e6)")
        check_range(self, "batch_size", 1, fix="give a whole number >= 1 (Table III: 128)")
        check_range(self, "gamma", 0.0, 1.0, low_open=True, high_open=True, fix="give 0.99")
        check_range(self, "random_episodes", 0, fix="give episodes >= 0 (Table III: 100)")
        check_range(self, "update_every", 1, fix="give transitions >= 1 (Table III: 5)")
        check_range(self, "cost_threshold", 0.0, 1.0, fix="give a share b from 0 to 1 (0.1)")
        check_range(self, "tau", 0.0, 1.0, low_open=True, fix="give a rate in (0, 1] (0.005)")
        check_range(self, "initial_alpha", 0.0, low_open=True, fix="give a temperature > 0 (1)")
        check_range(self, "target_entropy", fix="give a finite entropy in nats (-1)")
        check_range(
            self, "initial_lambda", 0.0, 1.0, low_open=True, high_open=True, fix="give 0 < x < 1"
        )
        check_range(self, "lambda_lr", 0.0, fix="give a step >= 0 (0.05)")


@dataclass(frozen=True)
class AgentTrainingConfig:
    """How long and how an agent trains (paper Sec. IV-D; lengths are ours: the paper trains "until
    satisfactory and stable rewards are achieved")."""

    episodes: int = 3000
    """[episodes] training episodes per agent, each on one random training trace (Sec. IV-D). Our
    choice."""
    n_envs: int = 16
    """[traces] traces stepped in parallel by the batched environment during collection. Our choice;
    Table III's "update every 5 transitions" is kept by doing n_envs / 5 updates per batched
    step."""
    eval_every: int = 100
    """[episodes] evaluation on the validation traces every this many training episodes
    (Sec. IV-D)."""
    checkpoint_every: int = 100
    """[episodes] a resumable checkpoint every this many training episodes. Our choice."""
    selection: Literal["return", "rmse"] = "return"
    """how the best model is chosen among the evaluations on the validation traces, safety first
    (Sec. IV-D: "after ensuring the safety constraint is met, the agent tries to maximize the
    reward"): among evaluations without avoidable violations, "return" takes the highest return,
    "rmse" the lowest after-recovery RMSE to the regressor (the headline metric; the return
    saturates once r_h is near its maximum). Our choice; docs/sections/agents.md has the
    ablation."""
    unsafe_ties: Literal["first", "key"] = "first"
    """which evaluation is the best model when none is safe, among those with the fewest
    avoidable violations: "first" the earliest, "key" the best by `selection`. It matters where a
    validation trace holds violations that no controller avoids (a leader record whose gap jumps
    by a frame's travel, as in one aggressive validation trace of the bundled sample): there no
    evaluation is safe, and "first" keeps whichever came first with the fewest. Our choice;
    docs/sections/agents.md has the ablation."""
    seed: int = 0
    """seed of torch's generator (environment traces, exploration, mini-batches)."""
    seeds: int = 1
    """[-] independent trainings per agent, with seeds seed, seed + 1, ..., seed + seeds - 1; agent
    metrics are reported as mean and 95 % interval over them. Our choice."""
    ego_drl_styles: tuple[str, ...] = STYLES
    """styles that also get the unconstrained Ego_DRL baseline (lambda = 0; Sec. IV-D)."""
    torch_threads: int = 1
    """torch intra-op threads while training. Our choice, not measured by a benchmark: at the
    paper's small network sizes there is little work to split, and on a shared 2-core machine two
    threads per agent contend for the cores with each other and with the other agents' workers;
    benchmarks/bench_sac.py runs one thread."""
    workers: int = 0
    """[processes] agents trained side by side, each in its own process with torch_threads threads;
    0 = one per CPU core (at most one per agent), 1 = one after the other in this process. Results
    do not depend on it (each agent seeds itself). Our choice."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """where the agent's tensors live while it trains and is evaluated: cpu, cuda, or auto (cuda
    when torch sees a GPU). Results on cuda differ from cpu in the last digits. Our choice."""

    def __post_init__(self) -> None:
        check_types(self)
        for name in ("episodes", "n_envs", "eval_every", "checkpoint_every", "torch_threads"):
            check_range(self, name, 1, fix="give a whole number >= 1")
        check_range(self, "seed", 0, fix="give a whole number >= 0")
        check_range(self, "workers", 0, fix="give processes >= 0 (0: one per core)")
        unknown = [s for s in self.ego_drl_styles if s not in STYLES]
        if unknown or len(set(self.ego_drl_styles)) != len(self.ego_drl_styles):
            _fail(
                self,
                "ego_drl_styles",
                "must name each style at most once",
                f"list some of {', '.join(STYLES)}, comma-separated",
            )


# `aa-viz train-agents --profile`: (SAC, environment, training) presets. `paper` is Table III as is;
# `quick` trains the three styles and Ego_DRL (aggressive) on the bundled sample in a few minutes,
# with the shielded residual actor (corrections within +-0.5 m/s^2, +-4 in conservative), the
# two-level cost, the safety layer and the best model by after-recovery RMSE, also among equally
# unsafe evaluations when none is safe (docs/sections/agents.md, the ablation).
AGENT_PROFILES: dict[str, tuple[SACConfig, EnvConfig, AgentTrainingConfig]] = {
    "paper": (SACConfig(), EnvConfig(), AgentTrainingConfig()),
    "quick": (
        SACConfig(buffer_size=200_000, random_episodes=40, lambda_lr=0.1),
        EnvConfig(
            limit_start_episode=40,
            limit_ramp_episodes=100,
            episode_steps=250,
            cost_margin=0.05,
            margin_cost=0.5,
            action_space="shielded_residual",
            residual_bound=0.5,
            style_residual_bounds=(0.5, 0.5, 4.0),
            safety_layer=True,
        ),
        AgentTrainingConfig(
            episodes=600,
            eval_every=100,
            checkpoint_every=100,
            ego_drl_styles=("aggressive",),
            selection="rmse",
            unsafe_ties="key",
        ),
    ),
}


def changed(cfg: Any, changes: dict[str, Any]) -> Any:
    """`dataclasses.replace(cfg, **changes)`, where an EnvConfig's new residual_bound without new
    style_residual_bounds holds for every style (the per-style bounds are cleared)."""
    if isinstance(cfg, EnvConfig) and "residual_bound" in changes:
        changes = {"style_residual_bounds": ()} | changes
    return dataclasses.replace(cfg, **changes)


def replace(cfg: Any, **changes: Any) -> Any:
    """`dataclasses.replace` that raises OptionError naming an unknown field."""
    names = {f.name for f in dataclasses.fields(cfg)}
    for key in changes:
        if key not in names:
            raise OptionError(
                f"option {key!r}",
                f"is not a field of {type(cfg).__name__}",
                f"use one of: {', '.join(sorted(names))}",
            )
    return dataclasses.replace(cfg, **changes)


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a config dataclass (for --help texts and the report)."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in zip(body, [*body[1:], None], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
                docs[node.target.id] = " ".join(str(nxt.value.value).split())
    return docs


__all__ = [
    "ACTOR_INPUTS",
    "AGENT_PROFILES",
    "MAX_BUFFER",
    "MAX_HIDDEN_LAYERS",
    "MAX_LAYER_WIDTH",
    "MAX_PARAMETERS",
    "MAX_POPULATION",
    "OPTION_PREFIXES",
    "QUICK_REGRESSOR",
    "REGRESSOR_INPUTS",
    "REGRESSOR_PRESETS",
    "STYLES",
    "AgentTrainingConfig",
    "CalibrationConfig",
    "ConfigValueError",
    "CutInConfig",
    "EnvConfig",
    "FollowingConfig",
    "IdentifierConfig",
    "Profile",
    "RegressorConfig",
    "SACConfig",
    "StylesConfig",
    "TraceLabelConfig",
    "changed",
    "field",
    "field_docs",
    "mlp_parameters",
    "option_name",
    "regressor_preset",
    "replace",
]
