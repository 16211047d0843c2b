"""The figures that Selvaraj et al. (2024) report, in one place, so that the CLI, the report and
the benchmarks print the paper's value beside ours without copying numbers around."""

from __future__ import annotations

TAG_COUNTS = {"aggressive": 924_000, "normal": 1_400_000, "conservative": 863_000}
"""action tags per style on ~2.6 M highD rows (Sec. IV-B)."""
ROWS = 2_600_000
"""car-following rows after filtering, 32 highD recordings (Sec. IV-A)."""
ACCEL_MODE = {"aggressive": 0.2, "normal": 0.0, "conservative": -0.2}
"""[m/s^2] mode of the acceleration PDF per style (Sec. IV-B, Fig. catAnalysis)."""
SHARE_BRAKING = {"conservative": 0.85}
"""share of actions with a < 0 (Sec. IV-B)."""
SHARE_ACCELERATING = {"aggressive": 0.73}
"""share of actions with a > 0 (Sec. IV-B)."""
HEADWAY_MODE_TEXT = {
    "aggressive": "just below 1 s",
    "normal": "between 1 and 1.5 s",
    "conservative": "just before 2 s",
}
"""mode of the headway PDF per style, as the paper words it (Sec. IV-B)."""
MAE = {
    "aggressive": {"dnn": 0.1356, "idm": 2.0357, "idm_mae": 0.3936},
    "normal": {"dnn": 0.1413, "idm": 2.4309, "idm_mae": 0.4584},
    "conservative": {"dnn": 0.1415, "idm": 4.3752, "idm_mae": 0.6151},
}
"""[m/s^2] open-loop mean absolute prediction error (Table II)."""
SHARE_UNDER_0_21 = 0.80
"""share of rows whose DNN absolute error is under 0.21 m/s^2, every style (Sec. IV-C)."""
AGENT_RMSE = {"aggressive": 0.282, "normal": 0.043, "conservative": 0.013}
"""[m/s^2] RMSE between C-DRL and regressor accelerations on held-out traces (Sec. IV-D)."""


def paper_value(table: dict, style: str, key: str | None = None) -> float | None:
    """The paper's value for `style` (and `key` within it), or None where the paper gives none."""
    entry = table.get(style)
    if key is None or entry is None:
        return entry
    return entry.get(key)
