"""The car-following environment of the C-DRL agents (paper Sec. III-C, Eq. 5-12): the leader
replays a trace, the ego follows Eq. 12.

One batched torch step serves N traces at once and the gymnasium env."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from aa_viz.config import EnvConfig
from aa_viz.control.safety_layer import safety_layer_bound
from aa_viz.data.batches import TraceBatch
from aa_viz.driving.drive import leader_features, predict
from aa_viz.driving.physics import gap, headway
from aa_viz.driving.rewards import RewardConfig, comfort, cost, human_similarity
from aa_viz.driving.step import advance, limit_action
from aa_viz.errors import OptionError
from aa_viz.predictors.shield import ShieldParams, shield_filter

OBS_NAMES = ("lead_a", "headway", "ego_v", "rel_v", "prev_a", "psi")
"""State s(t) of Eq. 7: lead acceleration [m/s^2], headway theta [s], ego speed [m/s], relative
speed nu = lead_v - ego_v [m/s], previous action a(t - dt) [m/s^2], cost indicator psi(t) [-]."""

OBS_SCALE = (2.0, 2.0, 20.0, 3.0, 2.0, 1.0)
"""Typical magnitude of each state entry (same order as OBS_NAMES); the networks divide by it."""

LEAD_LAGS = ("lead_a_lag1", "lead_a_lag2", "lead_v_lag1", "lead_v_lag2")
"""The leader's acceleration [m/s^2] and speed [m/s] at t - dt and t - 2 dt: the extra entries of
EnvConfig.agent_state "eq7_lead_lags" (the regressor's lag inputs, missing ones at a trace's start
taking the current value)."""

LEAD_LAG_SCALE = (2.0, 2.0, 20.0, 20.0)
"""Typical magnitude of each LEAD_LAGS entry (as OBS_SCALE's lead_a and ego_v)."""


def obs_names(cfg: EnvConfig) -> tuple[str, ...]:
    """The entries of the agent's state under cfg.agent_state, in order."""
    return OBS_NAMES + (LEAD_LAGS if cfg.agent_state == "eq7_lead_lags" else ())


def obs_scale(cfg: EnvConfig) -> tuple[float, ...]:
    """The typical magnitude of each entry of obs_names(cfg)."""
    return OBS_SCALE + (LEAD_LAG_SCALE if cfg.agent_state == "eq7_lead_lags" else ())


def agent_state(s: dict[str, torch.Tensor], psi: torch.Tensor, cfg: EnvConfig) -> torch.Tensor:
    """The agent's state [N, S] (obs_names(cfg)) from a controller's state `s`
    (aa_viz.driving.drive's STATE_KEYS and the leader's lags) and the cost indicator psi [N]:
    what the environment observes in training and what the agent sees in a closed-loop rollout."""
    entries = [
        s["lead_a"],
        s["headway"].clamp(max=cfg.headway_cap),
        s["ego_v"],
        s["rel_v"],
        s["prev_action"],
        psi,
    ]
    if cfg.agent_state == "eq7_lead_lags":
        entries += [s[name] for name in LEAD_LAGS]
    return torch.stack(entries, dim=-1)


def action_bound(cfg: EnvConfig) -> float:
    """The actor's outputs lie in [-bound, bound]: max_delta_a [m/s^2 per step] for
    EnvConfig.action_space "delta", residual_bound [m/s^2] for "residual" and
    "shielded_residual", a_max [m/s^2] for "acceleration" (a_min = -a_max). A config with
    per-style bounds is a study's or a run's, not one agent's: resolve it with
    EnvConfig.for_style first (ValueError otherwise, rather than the shared bound)."""
    if cfg.action_space == "delta":
        return cfg.max_delta_a
    if cfg.action_space in ("residual", "shielded_residual"):
        if cfg.style_residual_bounds:
            raise ValueError(
                f"EnvConfig has a residual bound per style {cfg.style_residual_bounds}: "
                "give an agent the config of its style, EnvConfig.for_style(style)"
            )
        return cfg.residual_bound
    return cfg.a_max


def needs_shield(cfg: EnvConfig) -> bool:
    """Whether an agent under `cfg` acts on its style's shielded regressor (and so needs the
    style's ShieldParams)."""
    return cfg.action_space == "shielded_residual"


def action_origin(
    s: dict[str, torch.Tensor],
    cfg: EnvConfig,
    a_pred: Callable[[], torch.Tensor],
    shield: ShieldParams | None = None,
) -> torch.Tensor:
    """[m/s^2] what the actor's action is added to in the controller state `s`
    (aa_viz.driving.drive's STATE_KEYS, headway capped), by EnvConfig.action_space: 0 for
    "acceleration", the previous acceleration for "delta", the style's regressor's a_pred at `s`
    (`a_pred()`, asked for only here) for "residual", and that a_pred through the style's `shield`
    (the shielded_dnn controller's acceleration) for "shielded_residual"."""
    if cfg.action_space == "acceleration":
        return torch.zeros_like(s["prev_action"])
    if cfg.action_space == "delta":
        return s["prev_action"]
    pred = a_pred().to(torch.float64)
    if cfg.action_space == "residual":
        return pred
    if shield is None:
        raise OptionError(
            "--action-space",
            "shielded_residual needs the style's shield parameters",
            "run `aa-viz train-regressors RUN`, which fits models/shield_<style>.json",
        )
    return shield_filter(pred, s, shield.omega, shield.decay, cfg.dt)


def commanded_acceleration(
    action: torch.Tensor, origin: torch.Tensor, s: dict[str, torch.Tensor], cfg: EnvConfig
) -> torch.Tensor:
    """The acceleration [m/s^2] an actor's `action` asks for in the controller state `s`: added
    to its `origin` (action_origin), then through the safety layer (layered)."""
    return layered(origin + action, s, cfg)


def layered(proposed: torch.Tensor, s: dict[str, torch.Tensor], cfg: EnvConfig) -> torch.Tensor:
    """The `proposed` acceleration [m/s^2] in the controller state `s` lowered to
    safety_layer_bound when cfg.safety_layer, else itself."""
    return torch.minimum(proposed, safety_layer_bound(s, cfg)) if cfg.safety_layer else proposed


def actor_action(accel: torch.Tensor, origin: torch.Tensor) -> torch.Tensor:
    """The actor's action that asks for the acceleration `accel` [m/s^2] from `origin` (without
    a safety layer: the inverse of commanded_acceleration; what the buffer stores of an executed
    action)."""
    return accel - origin


def agent_reward_config(cfg: EnvConfig) -> RewardConfig:
    """The reward parameters an agent trains and acts with, its cost threshold omega +
    cost_margin."""
    return RewardConfig(omega=cfg.omega + cfg.cost_margin)


def agent_cost(headway: torch.Tensor, cfg: EnvConfig) -> torch.Tensor:
    """The agent's cost psi [-] of headways [s]: 1 below omega, cfg.margin_cost from omega up to
    omega + cost_margin, 0 from there (Eq. 6 with the margin; margin_cost 1 is Eq. 6 at omega +
    cost_margin)."""
    below = cost(headway, RewardConfig(omega=cfg.omega))
    in_margin = cost(headway, agent_reward_config(cfg)) - below
    return below + cfg.margin_cost * in_margin


def delta_a_limit(cfg: EnvConfig, episodes_done: int) -> float:
    """[m/s^2 per step] the curriculum's action-change limit after `episodes_done` episodes.

    No limit (a_max - a_min) before cfg.limit_start_episode, then a linear tightening to
    cfg.max_delta_a over cfg.limit_ramp_episodes (Sec. III-C, "limits introduced once the agent
    learns")."""
    free = cfg.a_max - cfg.a_min
    if episodes_done < cfg.limit_start_episode:
        return free
    if cfg.limit_ramp_episodes <= 0:
        return cfg.max_delta_a
    done = min(1.0, (episodes_done - cfg.limit_start_episode) / cfg.limit_ramp_episodes)
    return free + done * (cfg.max_delta_a - free)


@dataclass
class StepResult:
    """One batched step. Tensors are float64 [N] (obs [N, 6]); `active` marks slots that stepped."""

    obs: torch.Tensor
    reward: torch.Tensor
    cost: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    active: torch.Tensor
    info: dict[str, torch.Tensor]


class BatchedCarFollowingEnv:
    """N car-following episodes stepped together as float64 tensors [N].

    Each slot replays one trace of `traces`: the leader as recorded, the ego by Eq. 12 from the
    human's initial position and speed. A slot is done at its trace's last sample or the end of its
    window (EnvConfig.episode_steps; truncated) or at a collision, gap <= 0 (terminated, cost 1);
    done slots stay frozen (`active` False) until `reset`.
    Reward r = r_h + r_c (Eq. 9-11) with a_pred from `regressor` at the ego's simulated state; the
    cost of a step is psi of the state it leads to (agent_cost: Eq. 6 at omega + cost_margin, with
    EnvConfig.margin_cost inside the margin; the margin is 0 in the paper), info["violation"]
    whether that state is below omega itself (or a collision). A cost or violation is *avoidable*
    (info["avoidable_cost"], info["avoidable_violation"]) once the episode has been at or above its
    threshold (omega + cost_margin for a cost, omega for a violation): a trace that starts too close
    must first recover, and the steps until then are costs the agent can shorten but not avoid. A
    collision always counts. `shield` (the style's ShieldParams) is needed for
    EnvConfig.action_space "shielded_residual" (action_origin).
    The controller state and a_pred of the slots' current state are worked out once and kept
    until the state changes (reset, step, load_state_dict).
    Every tensor lives on the device of `traces` (TraceBatch.to), and so must the regressor."""

    def __init__(
        self,
        traces: TraceBatch,
        regressor: nn.Module,
        n_envs: int,
        cfg: EnvConfig = EnvConfig(),
        reward_cfg: RewardConfig | None = None,
        shield: ShieldParams | None = None,
    ) -> None:
        self.traces, self.regressor, self.n, self.cfg = traces, regressor.eval(), n_envs, cfg
        self.shield = shield
        self._state: dict[str, torch.Tensor] | None = None  # controller_state of the current state
        self._a_pred: torch.Tensor | None = None  # a_pred at it
        self.leader = leader_features(traces, slice(None))  # lags missing at a trace's start filled
        self.reward_cfg = reward_cfg or agent_reward_config(cfg)
        self.violation_cfg = RewardConfig(omega=cfg.omega)  # what is reported: below omega itself
        self.limit = cfg.max_delta_a
        self.device = device = traces.mask.device
        zeros = torch.zeros(n_envs, dtype=torch.float64, device=device)
        self.trace = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.k = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.end = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.ego_x, self.ego_v, self.prev_a, self.psi = (
            zeros.clone(),
            zeros.clone(),
            zeros.clone(),
            zeros.clone(),
        )
        self.done = torch.ones(n_envs, dtype=torch.bool, device=device)
        self.recovered = torch.zeros_like(self.done)  # headway >= omega + margin reached
        self.reached_omega = torch.zeros_like(self.done)  # headway >= omega reached

    # --- state ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, torch.Tensor]:
        """The slots' state (for exact resume of training)."""
        names = (
            "trace",
            "k",
            "end",
            "ego_x",
            "ego_v",
            "prev_a",
            "psi",
            "done",
            "recovered",
            "reached_omega",
        )
        return {name: getattr(self, name).clone() for name in names} | {
            "limit": torch.tensor(self.limit)
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self._state_changed()
        for name, value in state.items():
            if name == "limit":
                self.limit = float(value)
            else:
                setattr(self, name, value.to(self.device, copy=True))

    def _state_changed(self) -> None:
        self._state, self._a_pred = None, None

    def _at(self, column: str, k: torch.Tensor | None = None) -> torch.Tensor:
        source = self.leader if column in self.leader else self.traces.data
        return source[column][self.trace, self.k if k is None else k]

    def _headway(self, k: torch.Tensor, ego_x: torch.Tensor, ego_v: torch.Tensor) -> torch.Tensor:
        g = gap(self._at("lead_x", k), ego_x, self._at("lead_length", k), self._at("ego_length", k))
        return g, headway(g, ego_v)

    def observe(self) -> torch.Tensor:
        """The state s(t) of every slot, float64 [N, S] in obs_names(cfg) order."""
        return agent_state(self.controller_state(), self.psi, self.cfg)

    def controller_state(self) -> dict[str, torch.Tensor]:
        """The slots' state as aa_viz.driving.drive gives it to a controller (STATE_KEYS, headway
        capped), so that any controller can drive the environment. Not to be changed in place."""
        if self._state is not None:
            return self._state
        g, theta = self._headway(self.k, self.ego_x, self.ego_v)
        lead = {name: self._at(name) for name in self.leader}
        self._state = lead | {
            "ego_v": self.ego_v,
            "gap": g,
            "rel_v": lead["lead_v"] - self.ego_v,
            "headway": theta.clamp(max=self.cfg.headway_cap),
            "prev_action": self.prev_a,
            "step": self.k.to(torch.float64),
        }
        return self._state

    def action_origin(self) -> torch.Tensor:
        """What the actor's action is added to in every slot (action_origin at
        controller_state)."""
        return action_origin(
            self.controller_state(), self.cfg, self.predicted_acceleration, self.shield
        )

    def reset(
        self, which: torch.Tensor | None = None, traces: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Start new episodes in the slots `which` (bool [N], default all) on `traces` (indices
        into the trace batch, one per started slot), each over its whole trace. Without `traces`:
        uniformly random traces, over a random window of cfg.episode_steps steps when that is > 0.
        Returns observe()."""
        device = self.device
        self._state_changed()
        which = torch.ones(self.n, dtype=torch.bool, device=device) if which is None else which
        count = int(which.sum())
        start = torch.zeros(count, dtype=torch.long, device=device)
        traces = None if traces is None else traces.to(device)
        last = None if traces is None else self.traces.lengths[traces] - 1
        if traces is None:
            traces = torch.randint(self.traces.n, (count,), device=device)
            last = self.traces.lengths[traces] - 1
            if self.cfg.episode_steps > 0:
                room = (last - self.cfg.episode_steps).clamp(min=0) + 1
                start = (torch.rand(count, dtype=torch.float64, device=device) * room).long()
                last = torch.minimum(start + self.cfg.episode_steps, last)
        self.trace[which], self.k[which], self.end[which] = traces, start, last
        self.ego_x[which] = self.traces["ego_x"][traces, start]
        self.ego_v[which] = self.traces["ego_v"][traces, start]
        self.prev_a[which] = self.traces["ego_a"][traces, start]
        _, theta = self._headway(self.k, self.ego_x, self.ego_v)
        self.psi[which] = agent_cost(theta, self.cfg)[which]
        self.recovered[which] = self.psi[which] == 0.0
        self.reached_omega[which] = cost(theta, self.violation_cfg)[which] == 0.0
        self.done[which] = False
        self._state_changed()
        return self.observe()

    # --- dynamics ------------------------------------------------------------------------
    def predicted_acceleration(self) -> torch.Tensor:
        """a_pred [m/s^2] of the style's regressor at the ego's simulated state (lead features from
        data), float64 [N]."""
        if self._a_pred is None:
            a_pred = predict(self.regressor, self.controller_state())
            self._a_pred = a_pred.to(torch.float64).reshape(-1)
        return self._a_pred

    def limited(self, accel: torch.Tensor) -> torch.Tensor:
        """The acceleration [m/s^2] the next step executes for the command `accel` [N]: within
        [a_min, a_max] and the previous one +- the current action-change limit."""
        return limit_action(
            accel.reshape(-1), self.prev_a, self.ego_v, self.cfg, self.cfg.dt, self.limit
        )

    def step(self, action: torch.Tensor, proposed: torch.Tensor | None = None) -> StepResult:
        """Apply accelerations `action` [N] through the one step of aa_viz.driving.step (limits
        with the current action-change limit, Eq. 12, gap, headway, collision). `proposed` [N]:
        what the actor asked for before the safety layer lowered it to `action`
        (commanded_acceleration); where the step would have executed more, info["layer_lowered"]
        is 1 and the step costs at least EnvConfig.layer_cost. Without the safety layer nothing is
        lowered, and `proposed` is not looked at."""
        cfg, active = self.cfg, ~self.done
        a = self.limited(action)
        if proposed is None or not cfg.safety_layer:
            lowered = torch.zeros_like(a)
        else:
            lowered = (self.limited(proposed) > a).double()
        a_pred = self.predicted_acceleration()
        jerk = (a - self.prev_a) / cfg.dt
        r_h, r_c = human_similarity(a - a_pred, self.reward_cfg), comfort(jerk, self.reward_cfg)
        last = self.end
        k = torch.minimum(self.k + 1, last)
        lead_next = tuple(self._at(name, k) for name in ("lead_x", "lead_length", "ego_length"))
        moved = advance(self.ego_x, self.ego_v, a, lead_next, cfg.dt)
        x, v, g, theta, collided = moved.x, moved.v, moved.gap, moved.headway, moved.collided
        c = torch.where(collided, 1.0, agent_cost(theta, self.cfg)).maximum(
            lowered * cfg.layer_cost
        )

        def keep(new: torch.Tensor, old: torch.Tensor) -> torch.Tensor:
            return torch.where(active, new, old)

        self.ego_x, self.ego_v, self.prev_a = (
            keep(x, self.ego_x),
            keep(v, self.ego_v),
            keep(a, self.prev_a),
        )
        self.k, self.psi = keep(k, self.k), keep(c, self.psi)
        self._state_changed()
        violation = torch.where(collided, 1.0, cost(theta, self.violation_cfg))
        avoidable = torch.where(self.recovered | collided, c, 0.0)
        avoidable_violation = torch.where(self.reached_omega | collided, violation, 0.0)
        self.recovered = self.recovered | (active & (c == 0.0))
        self.reached_omega = self.reached_omega | (active & (violation == 0.0))
        terminated = collided & active
        truncated = (k >= last) & active & ~collided
        self.done = self.done | terminated | truncated
        zero = torch.zeros_like(a)
        info = {
            "accel": a,
            "a_pred": a_pred,
            "reward_human": r_h,
            "reward_comfort": r_c,
            "jerk": jerk,
            "gap": g,
            "headway": theta,
            "avoidable_cost": avoidable,
            "violation": violation,
            "avoidable_violation": avoidable_violation,
            "layer_lowered": lowered,
        }
        return StepResult(
            obs=self.observe(),
            reward=torch.where(active, r_h + r_c, zero),
            cost=torch.where(active, c, zero),
            terminated=terminated,
            truncated=truncated,
            active=active,
            info={name: torch.where(active, value, zero) for name, value in info.items()},
        )


def run_episodes(
    env: BatchedCarFollowingEnv, policy, traces: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Play one episode per slot on `traces` (len == env.n) with `policy(obs [N, 6]) -> action [N]`.

    Returns float64 [N, T] tensors (step k: the action at k and the state it leads to; reward, cost,
    a_pred, ...) and a bool `mask` [N, T] of the steps each slot really took."""
    obs = env.reset(traces=traces)
    rows: dict[str, list[torch.Tensor]] = {}
    while not bool(env.done.all()):
        res = env.step(policy(obs))
        obs = res.obs
        for name, value in {
            "reward": res.reward,
            "cost": res.cost,
            "mask": res.active,
            **res.info,
        }.items():
            rows.setdefault(name, []).append(value)
    return {name: torch.stack(values, dim=1) for name, values in rows.items()}


class CarFollowingEnv(gym.Env):
    """A `gymnasium.Env` over one trace at a time: BatchedCarFollowingEnv with N = 1 (same step
    code).

    `reset(options={"trace": i})` picks trace i of the batch; otherwise a random one (np_random)."""

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        traces: TraceBatch,
        regressor: nn.Module,
        cfg: EnvConfig = EnvConfig(),
        reward_cfg: RewardConfig | None = None,
        shield: ShieldParams | None = None,
    ) -> None:
        self.batched = BatchedCarFollowingEnv(traces, regressor, 1, cfg, reward_cfg, shield)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(len(OBS_NAMES),), dtype=np.float64
        )
        self.action_space = gym.spaces.Box(cfg.a_min, cfg.a_max, shape=(1,), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        trace = (options or {}).get("trace", int(self.np_random.integers(self.batched.traces.n)))
        obs = self.batched.reset(traces=torch.tensor([trace]))
        return obs[0].numpy(), {"trace_id": self.batched.traces.trace_ids[trace]}

    def step(self, action):
        res = self.batched.step(torch.as_tensor(np.asarray(action, dtype=np.float64)).reshape(1))
        info = {name: float(value[0]) for name, value in res.info.items()} | {
            "cost": float(res.cost[0])
        }
        return (
            res.obs[0].numpy(),
            float(res.reward[0]),
            bool(res.terminated[0]),
            bool(res.truncated[0]),
            info,
        )
