"""Plausibility bounds: the physical range of every quantity a reader hands on or a config sets,
each with its unit and the reason for its limits, and the vectorised check that names the file,
column, line and value outside one (with a unit hint where the values look like another unit).

Finite but absurd values (x = 1e300, a negative width, km/h read as m/s) otherwise pass every type
check and turn into NaN metrics downstream. The limits are deliberately wide: each lies well beyond
what measured traffic shows, so that only unit mix-ups, sign errors and broken files trip them."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import polars as pl

from data_adapters.errors import InvalidValueError, raise_first


@dataclass(frozen=True)
class Bound:
    """The closed range [low, high] of one quantity in SI units (`low_open`: low excluded)."""

    quantity: str
    """what the values are, e.g. "speed" (used in messages)."""
    unit: str
    """SI unit of low and high, e.g. "m/s"."""
    low: float
    high: float
    reason: str
    """why these limits: the physical fact or source they come from."""
    low_open: bool = False
    """True when `low` itself is excluded (lengths and time steps must be > 0)."""

    def bad(self, column: str) -> pl.Expr:
        """True where `column` is non-finite or outside the bound (nulls count as fine)."""
        x = pl.col(column)
        below = x <= self.low if self.low_open else x < self.low
        return (~x.is_finite() | below | (x > self.high)).fill_null(False)

    def holds(self, value: float) -> bool:
        """Whether the number `value` lies within the bound (NaN and inf do not)."""
        if not math.isfinite(value) or value > self.high:
            return False
        return value > self.low if self.low_open else value >= self.low

    def describe(self) -> str:
        """The range in words, e.g. "from 0 (excluded) to 60 m"."""
        low = f"{self.low:g} (excluded)" if self.low_open else f"{self.low:g}"
        return f"from {low} to {self.high:g} {self.unit}"


SPEED = Bound(
    "speed",
    "m/s",
    -1.0,
    90.0,
    "90 m/s = 324 km/h is above the top speed of all but a handful of hypercars and above any "
    "speed in highD, NGSIM or OpenACC (highD's fastest are near 60 m/s); -1 m/s allows sensor "
    "noise at standstill. 100 to 130 km/h highway traffic read as m/s lies above it",
)
ACCELERATION = Bound(
    "acceleration",
    "m/s^2",
    -20.0,
    20.0,
    "2 g: tyre-road friction (coefficient at most about 1.2 on dry asphalt) limits a road car's "
    "braking and acceleration to about 12 m/s^2, so beyond 20 m/s^2 is a unit or data error",
)
GAP = Bound(
    "gap",
    "m",
    -3.0,
    1000.0,
    "a bumper-to-bumper gap is >= 0, but GNSS-derived gaps carry errors of a few metres (the "
    "bundled OpenACC sample reaches -2.5 m in 449 of 70,283 rows), so only below -3 m (cars "
    "overlapping by most of a car length) is an error; car-following ends well within 1 km "
    "(highD's whole recorded road is 420 m)",
)
POSITION = Bound(
    "position",
    "m",
    -1e7,
    1e7,
    "10,000 km: a quarter of the earth's circumference; every map projection (UTM northings "
    "included) and every recorded drive stays within it",
)
LENGTH = Bound(
    "vehicle length",
    "m",
    0.0,
    60.0,
    "a vehicle has a positive length; the longest road trains are about 53.5 m (Australia)",
    low_open=True,
)
WIDTH = Bound(
    "vehicle width",
    "m",
    0.0,
    6.0,
    "a vehicle has a positive width; road vehicles are at most 2.6 m wide (EU 2.55 m, US 2.6 m) "
    "and escorted oversize loads rarely exceed 5 m",
    low_open=True,
)
FRAME_RATE = Bound(
    "frame rate",
    "Hz",
    0.5,
    1000.0,
    "trajectory data are sampled at 1 Hz (GNSS loggers) to 100 Hz (CAN, IMU): NGSIM and OpenACC "
    "10 Hz, highD 25 Hz. Milliseconds read as seconds give 0.001 to 0.1 Hz, seconds read as "
    "milliseconds 1 kHz and more",
)
TIME_STEP = Bound(
    "time step",
    "s",
    1.0 / FRAME_RATE.high,
    1.0 / FRAME_RATE.low,
    "the reciprocal of FRAME_RATE: 1 ms to 2 s (the paper's Delta t is 80 ms)",
)
HEADWAY = Bound(
    "time headway",
    "s",
    0.0,
    60.0,
    "car-following headways are about 0.5 to 3 s (Kesting et al. 2008); beyond a minute no driver "
    "is following",
    low_open=True,
)

TIME = Bound(
    "time",
    "s",
    -1e13,
    1e13,
    "300,000 years either side of zero: timestamps since 1970 fit even in milliseconds "
    "(1.7e12), and time differences times any frame rate stay exact integers",
)

ACCEL_POLYORDER = (1, 5)
"""Allowed polynomial orders of the Savitzky-Golay fit that derives acceleration from speed: 1 at
least (order 0 has a zero derivative), at most 5 (Savitzky and Golay 1964 and Schafer 2011, "What
is a Savitzky-Golay filter?": orders 2 to 4 smooth; a high order follows the noise, and one close
to the window length interpolates it, which gave accelerations of 1e-61)."""
ACCEL_WINDOW_S = Bound(
    "smoothing window",
    "s",
    0.0,
    10.0,
    "a window of a few tenths of a second to a second smooths sensor noise (1.1 s here); over "
    "10 s it averages away the braking and accelerating that car-following is about",
    low_open=True,
)


PAIRS_BOUNDS: dict[str, Bound] = {
    "t": TIME,
    "ego_x": POSITION,
    "ego_v": SPEED,
    "ego_a": ACCELERATION,
    "ego_length": LENGTH,
    "lead_x": POSITION,
    "lead_v": SPEED,
    "lead_a": ACCELERATION,
    "lead_length": LENGTH,
    "gap": GAP,
}
"""The bound of each numeric PAIRS column (data_adapters.schema.PAIRS)."""


@dataclass(frozen=True)
class Units:
    """Alternative units of a column for unit hints: SI per unit, the unit the values were read
    in, and the option that chooses it."""

    si_per: Mapping[str, float]
    """SI value of one of each unit, e.g. {"m/s": 1.0, "km/h": 1 / 3.6}."""
    current: str
    option: str
    """the option that sets the unit, e.g. "--pairs-speed-unit"."""

    def hint(self, bound: Bound, low: float, high: float) -> str | None:
        """`option UNIT` for the first other unit (in `si_per` order) under which the SI range
        [low, high] read in `current` would fit `bound`, or None. Only a scale in the direction
        that repairs the violation is offered (smaller units for values too large, larger for
        positive values too small), never a unit for a sign error."""
        now = self.si_per[self.current]
        for unit, si in self.si_per.items():
            if unit == self.current:
                continue
            scale = si / now
            repairs = (high > bound.high and scale < 1) or (
                bound.low > 0 and not bound.holds(low) and low > 0 and scale > 1
            )
            if repairs and bound.holds(low * scale) and bound.holds(high * scale):
                return f"{self.option} {unit}"
        return None


def out_of_bounds(value: float, bound: Bound) -> str:
    """The problem text for `value` outside `bound`, e.g. "speed 100 m/s is outside ..."."""
    return (
        f"{bound.quantity} {value:g} {bound.unit} is outside the plausible range {bound.describe()}"
    )


def check_columns(
    frame: pl.DataFrame,
    bounds: Mapping[str, Bound],
    where: Callable[[dict[str, Any], str], str],
    fix: Callable[[str, Bound, float, float], str],
) -> None:
    """Raise InvalidValueError for the first row of `frame` where a column of `bounds` (present in
    `frame`) is non-finite or outside its bound; return when every value is plausible.

    One aggregate pass finds the failing columns (column-wise, in parallel); only a failing column
    is searched for its first bad row. `where(row, column)` names the file, line and column;
    `fix(column, bound, low, high)` says what to do, given the column's SI range [low, high]."""
    columns = [c for c in bounds if c in frame.columns]
    if not columns or frame.height == 0:
        return
    flags = frame.select(bounds[c].bad(c).any().alias(c) for c in columns).row(0, named=True)
    for column in (c for c in columns if flags[c]):
        bound = bounds[column]
        stats = frame.select(
            pl.col(column).filter(pl.col(column).is_finite()).min().alias("low"),
            pl.col(column).filter(pl.col(column).is_finite()).max().alias("high"),
            bound.bad(column).sum().alias("n"),
        ).row(0, named=True)
        low = stats["low"] if stats["low"] is not None else math.nan
        high = stats["high"] if stats["high"] is not None else math.nan
        raise_first(
            frame,
            bound.bad(column),
            lambda row, column=column, bound=bound, low=low, high=high, n=stats["n"]: (
                InvalidValueError(
                    where(row, column),
                    f"{out_of_bounds(row[column], bound)} ({n} such rows; values range from "
                    f"{low:g} to {high:g} {bound.unit})",
                    fix(column, bound, low, high),
                )
            ),
        )


def check_value(value: float, bound: Bound, where: str, fix: str) -> None:
    """InvalidValueError naming `where` when the single number `value` is outside `bound`."""
    if not bound.holds(value):
        raise InvalidValueError(where, out_of_bounds(value, bound), fix)
