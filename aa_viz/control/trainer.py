"""The single-agent trainer: one SAC-Lagrangian (or Ego_DRL) agent on a style's traces (paper
Sec. III-C, IV-D), into its folder.

Batched collection, updates every 5 transitions, evaluation every 100 episodes, the best model,
checkpoints and an exact resume. A run's agents side by side: aa_viz.control.pool."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import polars as pl
import torch
from torch import nn

from aa_viz.config import AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.control.buffer import ReplayBuffer
from aa_viz.control.checkpoint import load_state, save_state
from aa_viz.control.device import resolve_device
from aa_viz.control.env import (
    BatchedCarFollowingEnv,
    actor_action,
    commanded_acceleration,
    delta_a_limit,
    layered,
    obs_names,
    run_episodes,
)
from aa_viz.control.sac import SACLagrangian
from aa_viz.control.safety_layer import RULE as LAYER_RULE
from aa_viz.control.safety_layer import written_rule
from aa_viz.data.batches import TraceBatch
from aa_viz.errors import ModelFileError, OptionError
from aa_viz.predictors.shield import ShieldParams
from aa_viz.progress import Progress
from aa_viz.runs import first_line
from data_adapters.io import atomic_path

CHECKPOINT, BEST, METRICS = "checkpoint", "best", "training_metrics.parquet"
METRIC_SCHEMA = {
    "kind": pl.String,
    "episode": pl.Int64,
    "return": pl.Float64,
    "violation_rate": pl.Float64,
    "lambda": pl.Float64,
    "alpha": pl.Float64,
    "delta_a_limit": pl.Float64,
    "min_headway": pl.Float64,
    "rmse_to_regressor": pl.Float64,
    "rmse_to_regressor_after": pl.Float64,
    "avoidable_violations": pl.Int64,
}
"""training_metrics.parquet: one row per training episode (kind "train") or evaluation ("eval");
return = sum of r_h + r_c over an episode, violation_rate = share of its steps with psi = 1,
avoidable_violations = its steps below omega after the headway had been at or above omega (or a
collision), min_headway [s] and rmse_to_regressor [m/s^2] (agent vs regressor acceleration, over
the whole trace and, _after, from the first step that reaches omega on) for evaluations (an
evaluation's return and RMSEs are means over its traces, its counts the sums)."""


@dataclasses.dataclass
class Loop:
    """Counters of the training loop (saved in checkpoints)."""

    episodes: int = 0
    updates: int = 0
    update_credit: float = 0.0
    next_eval: int = 0
    next_checkpoint: int = 0
    best_score: tuple[float, float] = (-math.inf, -math.inf)  # the best model's selection_score

    @classmethod
    def from_state(cls, doc: dict) -> Loop:
        """The counters as a checkpoint holds them (best_score as a JSON list); one written before
        the score was a pair kept one number, -1e6 * (1 + violations) for an unsafe best model,
        else its key."""
        doc = dict(doc)
        score = doc.get("best_score", cls.best_score)
        if isinstance(score, int | float):
            score = (score / 1e6 + 1.0, -math.inf) if score <= -1e6 else (0.0, score)
        doc["best_score"] = (float(score[0]), float(score[1]))
        return cls(**doc)


def evaluate_policy(agent: SACLagrangian, env: BatchedCarFollowingEnv) -> dict[str, float]:
    """Greedy episodes on every trace of `env` (one slot each) with the paper's action-change
    limit."""
    env.limit = env.cfg.max_delta_a

    def policy(obs: torch.Tensor) -> torch.Tensor:
        action = agent.act(obs, deterministic=True)
        return commanded_acceleration(action, env.action_origin(), env.controller_state(), env.cfg)

    out = run_episodes(env, policy, torch.arange(env.n))
    mask = out["mask"]
    error = (out["accel"] - out["a_pred"]).pow(2)
    reached = recovered_steps(mask, out["headway"], env.cfg.omega)
    return {
        "return": float(out["reward"].sum(dim=1).mean()),
        "violation_rate": float(out["violation"].sum() / mask.sum()),
        "min_headway": float(out["headway"].where(mask, math.inf).min()),
        "rmse_to_regressor": mean_rmse(error, mask),
        "rmse_to_regressor_after": mean_rmse(error, reached),
        "avoidable_violations": int(out["avoidable_violation"].sum()),
    }


def recovered_steps(mask: torch.Tensor, headway: torch.Tensor, omega: float) -> torch.Tensor:
    """The valid steps (`mask`, traces as rows) from the first one whose headway reaches `omega`
    on: the steps the after-recovery metrics count."""
    return (mask & (headway >= omega)).cummax(dim=1).values & mask


def mean_rmse(squared_error: torch.Tensor, where: torch.Tensor) -> float:
    """The mean over traces (rows) with a step in `where` of the RMSE over those steps; NaN when
    no trace has one."""
    steps = where.sum(dim=1)
    per_trace = (squared_error.where(where, 0.0).sum(dim=1) / steps.clamp(min=1)).sqrt()
    return float(per_trace[steps > 0].mean()) if bool((steps > 0).any()) else math.nan


def selection_score(
    metrics: dict[str, float], selection: str = "return", unsafe_ties: str = "first"
) -> tuple[float, float]:
    """Best-model key, a pair compared in order (higher is better), safety first (Sec. IV-D:
    "after ensuring the safety constraint is met, the agent tries to maximize the reward"): minus
    the avoidable violations on the validation traces, then the evaluation return ("return") or
    minus the after-recovery RMSE to the regressor ("rmse", AgentTrainingConfig.selection). So a
    model with some ranks below every safe one, by how many; among equally unsafe ones the key
    decides when `unsafe_ties` is "key", and none outranks the first when it is "first" (their
    key is -inf; AgentTrainingConfig.unsafe_ties)."""
    if selection == "return":
        key = metrics["return"]
    elif selection == "rmse":
        rmse = metrics["rmse_to_regressor_after"]
        key = -1e5 if math.isnan(rmse) else -rmse
    else:
        raise OptionError(f"--selection {selection}", "is not a selection", "use return or rmse")
    if unsafe_ties not in ("first", "key"):
        raise OptionError(f"--unsafe-ties {unsafe_ties}", "is not a tie rule", "use first or key")
    count = float(metrics["avoidable_violations"])
    return (-count, -math.inf if count and unsafe_ties == "first" else key)


def measured_violations(avoidable: torch.Tensor, steps: torch.Tensor, measure: str) -> torch.Tensor:
    """What the multiplier compares with b per finished episode (SACConfig.violation_measure), from
    its avoidable violation steps and its length: 1/0 for "episode", their share for "step"."""
    if measure == "episode":
        return (avoidable > 0).to(torch.float64)
    if measure == "step":
        return avoidable / steps.clamp(min=1)
    raise OptionError(
        f"--violation-measure {measure}", "is not a violation measure", "use episode or step"
    )


class Trainer:
    """State and steps of one agent's training; `run()` trains to `train_cfg.episodes`,
    resumable. Its tensors live on train_cfg.device (the caller's regressor is copied there)."""

    def __init__(
        self,
        train: TraceBatch,
        val: TraceBatch,
        regressor: nn.Module,
        folder: Path,
        sac_cfg: SACConfig,
        env_cfg: EnvConfig,
        train_cfg: AgentTrainingConfig,
        constrained: bool = True,
        shield: ShieldParams | None = None,
    ) -> None:
        torch.manual_seed(train_cfg.seed)
        self.folder, self.sac_cfg, self.env_cfg, self.train_cfg = (
            folder,
            sac_cfg,
            env_cfg,
            train_cfg,
        )
        self.device = device = resolve_device(train_cfg.device)
        if device.type != "cpu":
            regressor = copy.deepcopy(regressor).to(device)
        self.agent = SACLagrangian(sac_cfg, env_cfg, constrained, device)
        self.env = BatchedCarFollowingEnv(
            train.to(device), regressor, train_cfg.n_envs, env_cfg, shield=shield
        )
        self.val_env = BatchedCarFollowingEnv(
            val.to(device), regressor, val.n, env_cfg, shield=shield
        )
        self.buffer = ReplayBuffer(sac_cfg.buffer_size, len(obs_names(env_cfg)), device)
        self.loop = Loop(next_eval=train_cfg.eval_every, next_checkpoint=train_cfg.checkpoint_every)
        self.obs = self.env.reset()
        zeros = torch.zeros(train_cfg.n_envs, dtype=torch.float64, device=device)
        self.ep_return, self.ep_cost, self.ep_len = zeros.clone(), zeros.clone(), zeros.clone()
        self.ep_avoidable, self.ep_avoidable_cost = zeros.clone(), zeros.clone()
        self.rows: list[dict] = []

    # --- one batched environment step -------------------------------------------------------
    def collect_and_update(self) -> None:
        """One batched step of all slots, its transitions stored, then n_envs / update_every
        updates."""
        loop, cfg, env = self.loop, self.sac_cfg, self.env
        env.limit = delta_a_limit(self.env_cfg, loop.episodes)
        learning = loop.episodes >= cfg.random_episodes
        if learning:
            action = self.agent.act(self.obs)
        else:
            bound = self.agent.a_bound
            action = -bound + 2 * bound * torch.rand(env.n, dtype=torch.float64, device=self.device)
        origin = env.action_origin()
        proposed = origin + action
        res = env.step(layered(proposed, env.controller_state(), env.cfg), proposed=proposed)
        executed = actor_action(res.info["accel"], origin)
        self.buffer.add(
            obs=self.obs,
            action=executed if cfg.stored_action == "executed" else action,
            reward=res.reward,
            cost=res.cost,
            next_obs=res.obs,
            terminated=res.terminated.to(torch.float32),
        )
        self.ep_return += res.reward
        self.ep_cost += res.info["violation"]  # below omega itself (what is reported)
        self.ep_avoidable += res.info["avoidable_violation"]
        # below omega + margin (what lambda sees)
        self.ep_avoidable_cost += res.info["avoidable_cost"] > 0  # steps, whatever their cost
        self.ep_len += 1
        if learning:
            loop.update_credit += env.n / cfg.update_every
            for _ in range(int(loop.update_credit)):
                self.agent.update(self.buffer.sample(cfg.batch_size))
                loop.updates += 1
            loop.update_credit -= int(loop.update_credit)
        done = res.terminated | res.truncated
        self.obs = res.obs
        if bool(done.any()):
            self.finish_episodes(done, learning)

    def finish_episodes(self, done: torch.Tensor, learning: bool) -> None:
        """Log the finished slots' episodes, step the multiplier on their violation rates, restart
        them."""
        rates, avoidable = self.ep_cost[done] / self.ep_len[done], self.ep_avoidable[done]
        if learning:
            measured = measured_violations(
                self.ep_avoidable_cost[done], self.ep_len[done], self.sac_cfg.violation_measure
            )
            self.agent.lagrange.update(measured)
        lam, alpha = float(self.agent.lagrange.value), float(self.agent.log_alpha.detach().exp())
        for ret, rate, count in zip(
            self.ep_return[done].tolist(), rates.tolist(), avoidable.tolist(), strict=True
        ):
            self.loop.episodes += 1
            self.rows.append(
                {
                    "kind": "train",
                    "episode": self.loop.episodes,
                    "return": ret,
                    "violation_rate": rate,
                    "lambda": lam,
                    "alpha": alpha,
                    "delta_a_limit": self.env.limit,
                    "min_headway": None,
                    "rmse_to_regressor": None,
                    "rmse_to_regressor_after": None,
                    "avoidable_violations": int(count),
                }
            )
        for acc in (
            self.ep_return,
            self.ep_cost,
            self.ep_len,
            self.ep_avoidable,
            self.ep_avoidable_cost,
        ):
            acc[done] = 0.0
        self.obs = self.env.reset(done)

    # --- evaluation, best model, checkpoints ------------------------------------------------
    def evaluate(self) -> dict[str, float]:
        metrics = evaluate_policy(self.agent, self.val_env)
        lam = float(self.agent.lagrange.value)
        self.rows.append(
            {
                "kind": "eval",
                "episode": self.loop.episodes,
                **metrics,
                "lambda": lam,
                "alpha": float(self.agent.log_alpha.detach().exp()),
                "delta_a_limit": self.env_cfg.max_delta_a,
            }
        )
        score = selection_score(metrics, self.train_cfg.selection, self.train_cfg.unsafe_ties)
        if score > self.loop.best_score:
            self.loop.best_score = score
            save_state(
                self.folder / BEST,
                {
                    "actor": self.agent.actor.state_dict(),
                    "lambda": lam,
                    "episode": self.loop.episodes,
                    "eval": metrics,
                    "constrained": self.agent.constrained,
                    "sac": dataclasses.asdict(self.sac_cfg),
                    "env": dataclasses.asdict(self.env_cfg),
                },
            )
        return metrics

    def settings(self) -> dict:
        """The options a checkpoint can only be resumed with: the SAC and environment configs, the
        parallel slots (they fix every tensor's shape and meaning) and the safety layer's rule
        (None without the layer), as JSON values."""
        doc = {
            "sac": dataclasses.asdict(self.sac_cfg),
            "env": dataclasses.asdict(self.env_cfg),
            "n_envs": self.train_cfg.n_envs,
            "safety_layer_rule": LAYER_RULE if self.env_cfg.safety_layer else None,
        }
        return json.loads(json.dumps(doc))

    def state(self) -> dict:
        return {
            "settings": self.settings(),
            "agent": self.agent.state_dict(),
            "buffer": self.buffer.state_dict(),
            "env": self.env.state_dict(),
            "loop": dataclasses.asdict(self.loop),
            "rng": torch.get_rng_state(),
            **({"cuda_rng": torch.cuda.get_rng_state(self.device)} if self.cuda else {}),
            "obs": self.obs,
            "ep_return": self.ep_return,
            "ep_cost": self.ep_cost,
            "ep_len": self.ep_len,
            "ep_avoidable": self.ep_avoidable,
            "ep_avoidable_cost": self.ep_avoidable_cost,
            "rows": self.rows,
        }

    @property
    def cuda(self) -> bool:
        return self.device.type == "cuda"

    def save_checkpoint(self) -> None:
        self.write_metrics()
        save_state(self.folder / CHECKPOINT, self.state())

    def restore(self) -> None:
        """Continue from the folder's checkpoint (exactly: RNG, buffer, optimisers, slots,
        counters)."""
        state = load_state(self.folder / CHECKPOINT)
        self.check_settings(state.get("settings"))
        try:
            self.agent.load_state_dict(state["agent"])
            self.buffer.load_state_dict(state["buffer"])
            self.env.load_state_dict(state["env"])
        except (RuntimeError, KeyError, ValueError) as err:
            raise ModelFileError(
                f"checkpoint {self.folder / CHECKPOINT}",
                f"does not fit these options ({first_line(err)})",
                "resume with the options it was trained with, or train afresh without --resume",
            ) from err
        self.loop = Loop.from_state(state["loop"])
        torch.set_rng_state(state["rng"])
        if self.cuda and "cuda_rng" in state:
            torch.cuda.set_rng_state(state["cuda_rng"], self.device)
        self.obs, self.rows = state["obs"].to(self.device), state["rows"]
        self.ep_return, self.ep_cost, self.ep_len = (
            state[name].to(self.device) for name in ("ep_return", "ep_cost", "ep_len")
        )
        self.ep_avoidable, self.ep_avoidable_cost = (
            state[name].to(self.device) for name in ("ep_avoidable", "ep_avoidable_cost")
        )

    def check_settings(self, saved: dict | None) -> None:
        """OptionError naming the first option whose value differs from the checkpoint's."""
        where = self.folder / f"{CHECKPOINT}.json"
        if saved is None:  # written before checkpoints recorded their settings
            return
        now = self.settings()
        for group, cls in (("sac", SACConfig), ("env", EnvConfig)):
            defaults = json.loads(json.dumps(dataclasses.asdict(cls())))
            for name, value in now[group].items():
                before = saved[group].get(name, defaults[name])  # a field added since: its default
                if before != value:
                    flag = "--" + name.replace("_", "-")
                    raise OptionError(
                        f"option {flag} {value!r}",
                        f"differs from the checkpoint's {before!r} ({where})",
                        f"resume with {flag} as it was, or train afresh without --resume",
                    )
        if saved["n_envs"] != now["n_envs"]:
            raise OptionError(
                f"option --n-envs {now['n_envs']}",
                f"differs from the checkpoint's {saved['n_envs']} ({where})",
                "resume with --n-envs as it was, or train afresh without --resume",
            )
        rule = written_rule(saved["env"].get("safety_layer", False), saved.get("safety_layer_rule"))
        if rule != now["safety_layer_rule"]:
            raise OptionError(
                f"checkpoint {where}",
                f"was trained with the safety layer's rule {rule}, this code has rule {LAYER_RULE}",
                "train afresh without --resume (the agent learnt under another layer)",
            )

    def metrics(self) -> pl.DataFrame:
        return pl.DataFrame(self.rows, schema=METRIC_SCHEMA)

    def write_metrics(self) -> None:
        with atomic_path(self.folder / METRICS) as tmp:
            self.metrics().write_parquet(tmp)

    # --- the loop ------------------------------------------------------------------------------
    def run(
        self,
        progress: bool = True,
        recorder=None,
        label: str = "",
        position: int = 0,
        segment: bool = False,
    ) -> pl.DataFrame:
        """Train until train_cfg.episodes episodes have finished; returns the metrics table.
        `position` is the progress bar's line (agents trained side by side each get their own).
        With `segment`, stop after the next checkpoint (a training that a later call resumes)."""
        total, cfg = self.train_cfg.episodes, self.train_cfg
        bar = Progress(
            total=total,
            initial=min(self.loop.episodes, total),
            desc=label,
            enabled=progress,
            unit="episodes",
            leave=False,
            position=position,
        )
        while self.loop.episodes < total:
            before = len(self.rows)
            self.collect_and_update()
            for row in self.rows[before:]:
                if recorder is not None:
                    recorder.log_episode(
                        row["episode"], {k: row[k] for k in ("return", "violation_rate", "lambda")}
                    )
                bar.set_postfix(
                    {
                        "return": f"{row['return']:.1f}",
                        "violation rate": f"{row['violation_rate']:.3f}",
                        "λ": f"{row['lambda']:.3f}",
                    }
                )
            bar.update(min(self.loop.episodes, total) - bar.n)
            episodes = self.loop.episodes
            if episodes >= self.loop.next_eval or episodes >= total:
                self.loop.next_eval = (episodes // cfg.eval_every + 1) * cfg.eval_every
                metrics = self.evaluate()
                bar.note(
                    f"evaluation at episode {episodes}: return {metrics['return']:.1f}, "
                    f"violation rate {metrics['violation_rate']:.3f}, "
                    f"min headway {metrics['min_headway']:.2f} s, "
                    f"λ {float(self.agent.lagrange.value):.3f}"
                )
                if recorder is not None:
                    recorder.log_eval(
                        episodes, metrics | {"lambda": float(self.agent.lagrange.value)}
                    )
            if episodes >= self.loop.next_checkpoint or episodes >= total:
                self.loop.next_checkpoint = (
                    episodes // cfg.checkpoint_every + 1
                ) * cfg.checkpoint_every
                self.save_checkpoint()
                if segment:
                    break
        bar.close()
        return self.metrics()


def train_agent(
    train: TraceBatch,
    val: TraceBatch,
    regressor: nn.Module,
    folder: Path,
    sac_cfg: SACConfig = SACConfig(),
    env_cfg: EnvConfig = EnvConfig(),
    train_cfg: AgentTrainingConfig = AgentTrainingConfig(),
    constrained: bool = True,
    resume: bool = False,
    progress: bool = True,
    recorder=None,
    label: str = "",
    position: int = 0,
    segment: bool = False,
    shield: ShieldParams | None = None,
) -> pl.DataFrame:
    """Train one agent into `folder` (checkpoint.*, best.*, training_metrics.parquet); returns its
    metrics.

    `resume` continues from folder's checkpoint when there is one (else starts afresh); `segment`
    stops after the next checkpoint (Trainer.run); `shield` is the style's shield parameters, needed
    by EnvConfig.action_space "shielded_residual"."""
    folder.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(train_cfg.torch_threads)
    trainer = Trainer(
        train, val, regressor, folder, sac_cfg, env_cfg, train_cfg, constrained, shield
    )
    if resume and (folder / f"{CHECKPOINT}.json").is_file():
        trainer.restore()
    return trainer.run(progress, recorder, label, position, segment)
