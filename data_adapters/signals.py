"""Signal helpers shared by the pair readers: split samples into contiguous runs, bridge holes of a
few samples by interpolation, and derive acceleration from speed with a Savitzky–Golay filter."""

from __future__ import annotations

import numpy as np
import polars as pl
from scipy.signal import savgol_coeffs

from data_adapters.bounds import ACCEL_POLYORDER, ACCEL_WINDOW_S
from data_adapters.errors import OptionError

RUN = "_run"
"""Column numbering the contiguous runs of samples within each key (never crossing a long hole)."""


def window_samples(window_s: float, hz: float, order: int) -> int:
    """Savitzky–Golay window in samples: `window_s * hz` rounded to an odd count above `order`."""
    n = max(round(window_s * hz), order + 1)
    return n + 1 if n % 2 == 0 else n


def fill_short_holes(
    frame: pl.DataFrame, keys: list[str], columns: list[str], max_fill: int
) -> pl.DataFrame:
    """Rows of `frame` (integer column `frame`, one row per key and frame) on a regular grid.

    A hole of up to `max_fill` missing frames is filled with linearly interpolated `columns`; a
    longer hole starts a new run (numbered in `_run`), so nothing is interpolated across it."""
    step = pl.col("frame").diff().over(keys)
    runs = frame.sort([*keys, "frame"]).with_columns(
        (step > max_fill + 1).fill_null(False).cum_sum().over(keys).alias(RUN)
    )
    grid = (
        runs.group_by([*keys, RUN])
        .agg(pl.int_range(pl.col("frame").min(), pl.col("frame").max() + 1).alias("frame"))
        .explode("frame")
    )
    filled = grid.join(runs, on=[*keys, RUN, "frame"], how="left").sort([*keys, "frame"])
    return filled.with_columns(pl.col(columns).interpolate().over([*keys, RUN]))


def savgol_derivative(
    values: np.ndarray, runs: np.ndarray, window: int, order: int, dt: float
) -> np.ndarray:
    """First derivative of `values` [unit/s] by a Savitzky–Golay fit of `order` over `window`
    samples, applied separately to each run of equal `runs` labels (contiguous, sorted).

    Inside a run the centred filter is used; its first and last `window // 2` samples use the
    polynomial fitted to the run's first / last window (scipy's "interp" edge mode). Runs shorter
    than `window` get NaN. Vectorised with numpy: no loop over runs or samples."""
    values = np.asarray(values, dtype=np.float64)
    n, half = len(values), window // 2
    out = np.full(n, np.nan)
    if n < window:
        return out
    starts = np.flatnonzero(np.r_[True, runs[1:] != runs[:-1]])
    lengths = np.diff(np.r_[starts, n])
    centre = savgol_coeffs(window, order, deriv=1, delta=dt, use="dot")
    windows = np.lib.stride_tricks.sliding_window_view(values, window)
    inner = np.arange(half, n - half)
    same_run = runs[inner - half] == runs[inner + half]
    out[inner[same_run]] = windows[inner[same_run] - half] @ centre
    long = lengths >= window
    first, last = starts[long], starts[long] + lengths[long] - window
    for edge_starts, positions in ((first, range(half)), (last, range(window - half, window))):
        coeffs = np.stack(
            [savgol_coeffs(window, order, deriv=1, delta=dt, pos=p, use="dot") for p in positions]
        )
        out[edge_starts[:, None] + np.array(list(positions))] = windows[edge_starts] @ coeffs.T
    return out


def add_acceleration(
    frame: pl.DataFrame,
    keys: list[str],
    speed: str,
    out: str,
    window_s: float,
    order: int,
    hz: float,
) -> pl.DataFrame:
    """`frame` (from `fill_short_holes`, sorted by keys and frame) with `out` [m/s^2] = the
    smoothed derivative of `speed` [m/s] per run; rows of runs shorter than the window are
    dropped."""
    window = window_samples(window_s, hz, order)
    run_label = frame.select(pl.struct([*keys, RUN]).rle_id().alias("r"))["r"].to_numpy()
    accel = savgol_derivative(frame[speed].to_numpy(), run_label, window, order, 1.0 / hz)
    return frame.with_columns(pl.Series(out, accel)).filter(pl.col(out).is_not_nan())


def check_smoothing(window_s: float, order: object, prefix: str) -> None:
    """OptionError naming `--<prefix>-accel-window-s` or `--<prefix>-accel-polyorder` when the
    Savitzky-Golay settings are outside bounds.ACCEL_WINDOW_S or bounds.ACCEL_POLYORDER."""
    low, high = ACCEL_POLYORDER
    if isinstance(order, bool) or not isinstance(order, int) or not low <= order <= high:
        raise OptionError(
            f"option --{prefix}-accel-polyorder {order!r}",
            f"must be a whole number from {low} to {high} (a higher order follows the noise, and "
            "one near the window length interpolates it: accelerations of 1e-61)",
            f"give {low} to {high}; 2 (a local parabola) is the default",
        )
    if isinstance(window_s, bool) or not isinstance(window_s, int | float):
        raise OptionError(
            f"option --{prefix}-accel-window-s {window_s!r}", "is not a number", "give seconds"
        )
    if not ACCEL_WINDOW_S.holds(window_s):
        raise OptionError(
            f"option --{prefix}-accel-window-s {window_s!r}",
            f"is outside {ACCEL_WINDOW_S.describe()}",
            "give a window of about a second (1.1 s is the default)",
        )
