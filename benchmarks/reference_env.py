"""The baseline of benchmarks/bench_env.py: the car-following environment as a gymnasium user would
write it, one trace per `gymnasium.Env`, in numpy and Python floats (float64), to be vectorised
with `gymnasium.vector.SyncVectorEnv` or `AsyncVectorEnv`. Nothing here computes with torch
(aa_viz.driving.physics and rewards import it for their tensor path; here they get floats).

It reproduces aa_viz.control.env.BatchedCarFollowingEnv's step, reward, cost and info exactly
(the bench and tests/test_bench_env.py check this value by value): Eq. 12 motion, gap and headway
and the reward terms come from aa_viz.driving.physics and aa_viz.driving.rewards, which take numpy
arrays and floats; the action limits of aa_viz.driving.step (torch only) are written here with
min/max. The style's regressor runs as `NumpyRegressor`, its forward pass in numpy from its
weights, in float32 like Regressor.forward."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from aa_viz.config import EnvConfig
from aa_viz.control.env import OBS_NAMES, agent_reward_config
from aa_viz.driving.drive import FEATURES
from aa_viz.driving.physics import gap, headway, motion_step
from aa_viz.driving.rewards import RewardConfig, comfort, cost, human_similarity

LEADER = FEATURES[:6]
"""The regressor's inputs read from the trace; the last two (ego_v, headway) are simulated."""


class NumpyRegressor:
    """Regressor.forward in numpy: standardise, then Linear + ReLU per hidden layer and a linear
    output, in float32 (dropout is off at inference)."""

    def __init__(self, state: dict[str, np.ndarray]) -> None:
        """`state`: the regressor's state_dict as numpy arrays (net.<i>.weight [out, in],
        net.<i>.bias [out], mean [8], std [8])."""
        indices = sorted(int(key.split(".")[1]) for key in state if key.endswith(".weight"))
        self.layers = [(state[f"net.{i}.weight"], state[f"net.{i}.bias"]) for i in indices]
        self.mean, self.std = state["mean"], state["std"]

    def __call__(self, x: np.ndarray) -> float:
        """a_pred [m/s^2] for one row of raw FEATURES [8]."""
        z = (x.astype(np.float32) - self.mean) / self.std
        for weight, bias in self.layers[:-1]:
            z = np.maximum(weight @ z + bias, 0.0)
        weight, bias = self.layers[-1]
        return float((weight @ z + bias)[0])


@dataclass(frozen=True)
class Traces:
    """The replayed traces as numpy arrays: `columns[name]` float64 [n traces, T steps] (the
    columns of aa_viz.data.batches.TraceBatch, padded), `lengths` [n] real steps per trace."""

    columns: dict[str, np.ndarray]
    lengths: np.ndarray

    @property
    def n(self) -> int:
        return len(self.lengths)


def traces_from_columns(columns: dict[str, np.ndarray], lengths: np.ndarray) -> Traces:
    """Traces whose leader lags missing at a trace's start (NaN) take the current value, as
    aa_viz.driving.drive.leader_features fills them."""
    filled = dict(columns)
    for name in LEADER:
        if "_lag" in name:
            current = columns[name.split("_lag")[0]]
            filled[name] = np.where(np.isnan(columns[name]), current, columns[name])
    return Traces(filled, np.asarray(lengths))


class NumpyCarFollowingEnv(gym.Env):
    """One car-following episode: the leader replays a trace, the ego follows Eq. 12.

    The state (observation, float64 [6]) is aa_viz.control.env.OBS_NAMES: lead_a, headway
    (capped), ego_v, lead_v - ego_v, prev_a, psi; the action is the acceleration [m/s^2].
    `reset(options={"trace": i})` replays trace i whole; otherwise a random trace (np_random),
    over a random window of cfg.episode_steps steps when that is > 0. reset's info holds the
    trace index; step's info the cost and the terms of BatchedCarFollowingEnv.step's info."""

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        traces: Traces,
        regressor: NumpyRegressor,
        cfg: EnvConfig = EnvConfig(),
        reward_cfg: RewardConfig | None = None,
    ) -> None:
        self.traces, self.regressor, self.cfg = traces, regressor, cfg
        self.reward_cfg = reward_cfg or agent_reward_config(cfg)
        self.violation_cfg = RewardConfig(omega=cfg.omega)
        self.delta_limit = cfg.max_delta_a
        self.row: dict[str, np.ndarray] = {}  # the columns of the trace being replayed [T]
        self.k = self.end = 0
        self.x = self.v = self.prev_a = self.psi = 0.0
        self.theta = 0.0  # [s] headway at step k (uncapped)
        self.recovered = self.reached_omega = False
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(len(OBS_NAMES),), dtype=np.float64
        )
        self.action_space = gym.spaces.Box(cfg.a_min, cfg.a_max, shape=(1,), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        trace = int(options.get("trace", self.np_random.integers(self.traces.n)))
        start, last = 0, int(self.traces.lengths[trace]) - 1
        if "trace" not in options and self.cfg.episode_steps > 0:
            start = int(self.np_random.integers(max(last - self.cfg.episode_steps, 0) + 1))
            last = min(start + self.cfg.episode_steps, last)
        self.row = {name: values[trace] for name, values in self.traces.columns.items()}
        self.k, self.end = start, last
        self.x, self.v = float(self.row["ego_x"][start]), float(self.row["ego_v"][start])
        self.prev_a = float(self.row["ego_a"][start])
        _, theta = self._gap_headway(start, self.x, self.v)
        self.theta = theta
        self.psi = float(cost(theta, self.reward_cfg))
        self.recovered = self.psi == 0.0
        self.reached_omega = float(cost(theta, self.violation_cfg)) == 0.0
        return self._observe(), {"trace": trace}

    def _gap_headway(self, k: int, x: float, v: float) -> tuple[float, float]:
        row = self.row
        g = float(gap(row["lead_x"][k], x, row["lead_length"][k], row["ego_length"][k]))
        return g, float(headway(g, v))

    def _observe(self) -> np.ndarray:
        k, row = self.k, self.row
        return np.array(
            [
                row["lead_a"][k],
                min(self.theta, self.cfg.headway_cap),
                self.v,
                row["lead_v"][k] - self.v,
                self.prev_a,
                self.psi,
            ]
        )

    def _limit(self, action: float) -> float:
        """The applied acceleration: within [a_min, a_max], prev_a +- delta_limit, and >= -v / dt
        (aa_viz.driving.step.limit_action)."""
        cfg = self.cfg
        a = min(max(action, cfg.a_min), cfg.a_max)
        a = min(max(a, self.prev_a - self.delta_limit), self.prev_a + self.delta_limit)
        return max(a, -self.v / cfg.dt)

    def _predict(self) -> float:
        """a_pred [m/s^2] at the ego's simulated state, the leader's features from the trace."""
        leader = [self.row[name][self.k] for name in LEADER]
        return self.regressor(np.array([*leader, self.v, min(self.theta, self.cfg.headway_cap)]))

    def step(self, action):
        cfg, rcfg = self.cfg, self.reward_cfg
        a = self._limit(float(np.asarray(action).reshape(-1)[0]))
        a_pred = self._predict()
        jerk = (a - self.prev_a) / cfg.dt
        r_h, r_c = float(human_similarity(a - a_pred, rcfg)), float(comfort(jerk, rcfg))
        k = min(self.k + 1, self.end)
        x, v = motion_step(self.x, self.v, a, cfg.dt)
        v = max(v, 0.0)  # rounding only: a >= -v / dt
        g, theta = self._gap_headway(k, x, v)
        collided = g <= 0.0
        c = 1.0 if collided else float(cost(theta, rcfg))
        violation = 1.0 if collided else float(cost(theta, self.violation_cfg))
        info = {
            "accel": a,
            "a_pred": a_pred,
            "reward_human": r_h,
            "reward_comfort": r_c,
            "jerk": jerk,
            "gap": g,
            "headway": theta,
            "avoidable_cost": c if self.recovered or collided else 0.0,
            "violation": violation,
            "avoidable_violation": violation if self.reached_omega or collided else 0.0,
            "layer_lowered": 0.0,  # no safety layer here (EnvConfig.safety_layer off)
            "cost": c,
        }
        self.recovered = self.recovered or c == 0.0
        self.reached_omega = self.reached_omega or violation == 0.0
        self.k, self.x, self.v, self.theta, self.prev_a, self.psi = k, x, v, theta, a, c
        truncated = k >= self.end and not collided
        return self._observe(), r_h + r_c, collided, truncated, info
