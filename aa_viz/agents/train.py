"""Training of one SAC-Lagrangian (or Ego_DRL) agent on a style's traces (paper Sec. III-C, IV-D):
batched collection, updates every 5 transitions, evaluation every 100 episodes, best model, resume."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import polars as pl
import torch
from torch import nn
from tqdm import tqdm

from aa_viz.agents.buffer import ReplayBuffer
from aa_viz.agents.checkpoint import load_state, save_state
from aa_viz.agents.sac import SACLagrangian
from aa_viz.agents.style_data import load_regressor, style_batches
from aa_viz.config import STYLES, AgentTrainingConfig, EnvConfig, SACConfig
from aa_viz.env import OBS_NAMES, BatchedCarFollowingEnv, delta_a_limit, run_episodes
from aa_viz.errors import OptionError
from aa_viz.runs import Run
from aa_viz.traces import TraceBatch
from data_adapters.io import atomic_path

CHECKPOINT, BEST, METRICS = "checkpoint", "best", "training_metrics.parquet"
METRIC_SCHEMA = {
    "kind": pl.String, "episode": pl.Int64, "return": pl.Float64, "violation_rate": pl.Float64,
    "lambda": pl.Float64, "alpha": pl.Float64, "delta_a_limit": pl.Float64, "min_headway": pl.Float64,
    "rmse_to_regressor": pl.Float64,
}
"""training_metrics.parquet: one row per training episode (kind "train") or evaluation ("eval");
return = sum of r_h + r_c over an episode, violation_rate = share of its steps with psi = 1,
min_headway [s] and rmse_to_regressor [m/s^2] (agent vs regressor acceleration) for evaluations."""


@dataclasses.dataclass
class Loop:
    """Counters of the training loop (saved in checkpoints)."""

    episodes: int = 0
    updates: int = 0
    update_credit: float = 0.0
    next_eval: int = 0
    next_checkpoint: int = 0
    best_score: float = -math.inf


def evaluate_policy(agent: SACLagrangian, env: BatchedCarFollowingEnv) -> dict[str, float]:
    """Greedy episodes on every trace of `env` (one slot each) with the paper's action-change limit."""
    env.limit = env.cfg.max_delta_a
    out = run_episodes(env, lambda obs: agent.act(obs, deterministic=True), torch.arange(env.n))
    mask = out["mask"]
    steps = mask.sum(dim=1).clamp(min=1)
    error = (out["accel"] - out["a_pred"]).pow(2).where(mask, 0.0)
    return {
        "return": float(out["reward"].sum(dim=1).mean()),
        "violation_rate": float(out["cost"].sum() / mask.sum()),
        "min_headway": float(out["headway"].where(mask, math.inf).min()),
        "rmse_to_regressor": float((error.sum(dim=1) / steps).sqrt().mean()),
    }


def selection_score(metrics: dict[str, float], threshold: float) -> float:
    """Best-model key: the evaluation return among models within the constraint (violation rate <= b);
    a model beyond it ranks below all of those, by how far it is beyond."""
    excess = max(0.0, metrics["violation_rate"] - threshold)
    return metrics["return"] if excess == 0.0 else -1e6 * (1.0 + excess)


class Trainer:
    """State and steps of one agent's training; `run()` trains to `train_cfg.episodes`, resumable."""

    def __init__(
        self, train: TraceBatch, val: TraceBatch, regressor: nn.Module, folder: Path,
        sac_cfg: SACConfig, env_cfg: EnvConfig, train_cfg: AgentTrainingConfig, constrained: bool = True,
    ) -> None:
        torch.manual_seed(train_cfg.seed)
        self.folder, self.sac_cfg, self.env_cfg, self.train_cfg = folder, sac_cfg, env_cfg, train_cfg
        self.agent = SACLagrangian(sac_cfg, env_cfg, constrained)
        self.env = BatchedCarFollowingEnv(train, regressor, train_cfg.n_envs, env_cfg)
        self.val_env = BatchedCarFollowingEnv(val, regressor, val.n, env_cfg)
        self.buffer = ReplayBuffer(sac_cfg.buffer_size, len(OBS_NAMES))
        self.loop = Loop(next_eval=train_cfg.eval_every, next_checkpoint=train_cfg.checkpoint_every)
        self.obs = self.env.reset()
        zeros = torch.zeros(train_cfg.n_envs, dtype=torch.float64)
        self.ep_return, self.ep_cost, self.ep_len = zeros.clone(), zeros.clone(), zeros.clone()
        self.rows: list[dict] = []

    # --- one batched environment step -------------------------------------------------------
    def collect_and_update(self) -> None:
        """One batched step of all slots, its transitions stored, then n_envs / update_every updates."""
        loop, cfg, env = self.loop, self.sac_cfg, self.env
        env.limit = delta_a_limit(self.env_cfg, loop.episodes)
        learning = loop.episodes >= cfg.random_episodes
        if learning:
            action = self.agent.act(self.obs)
        else:
            action = self.env_cfg.a_min + (self.env_cfg.a_max - self.env_cfg.a_min) * torch.rand(env.n, dtype=torch.float64)
        res = env.step(action)
        self.buffer.add(obs=self.obs, action=action, reward=res.reward, cost=res.cost,
                        next_obs=res.obs, terminated=res.terminated.to(torch.float32))
        self.ep_return += res.reward
        self.ep_cost += res.cost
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
        """Log the finished slots' episodes, step the multiplier on their violation rates, restart them."""
        rates = self.ep_cost[done] / self.ep_len[done]
        if learning:
            self.agent.lagrange.update(rates)
        lam, alpha = float(self.agent.lagrange.value), float(self.agent.log_alpha.detach().exp())
        for ret, rate in zip(self.ep_return[done].tolist(), rates.tolist(), strict=True):
            self.loop.episodes += 1
            self.rows.append({"kind": "train", "episode": self.loop.episodes, "return": ret,
                              "violation_rate": rate, "lambda": lam, "alpha": alpha,
                              "delta_a_limit": self.env.limit, "min_headway": None, "rmse_to_regressor": None})
        for acc in (self.ep_return, self.ep_cost, self.ep_len):
            acc[done] = 0.0
        self.obs = self.env.reset(done)

    # --- evaluation, best model, checkpoints ------------------------------------------------
    def evaluate(self) -> dict[str, float]:
        metrics = evaluate_policy(self.agent, self.val_env)
        lam = float(self.agent.lagrange.value)
        self.rows.append({"kind": "eval", "episode": self.loop.episodes, **metrics, "lambda": lam,
                          "alpha": float(self.agent.log_alpha.detach().exp()), "delta_a_limit": self.env_cfg.max_delta_a})
        score = selection_score(metrics, self.sac_cfg.cost_threshold)
        if score > self.loop.best_score:
            self.loop.best_score = score
            save_state(self.folder / BEST, {
                "actor": self.agent.actor.state_dict(), "lambda": lam, "episode": self.loop.episodes,
                "eval": metrics, "constrained": self.agent.constrained,
                "sac": dataclasses.asdict(self.sac_cfg), "env": dataclasses.asdict(self.env_cfg),
            })
        return metrics

    def state(self) -> dict:
        return {
            "agent": self.agent.state_dict(), "buffer": self.buffer.state_dict(), "env": self.env.state_dict(),
            "loop": dataclasses.asdict(self.loop), "rng": torch.get_rng_state(), "obs": self.obs,
            "ep_return": self.ep_return, "ep_cost": self.ep_cost, "ep_len": self.ep_len, "rows": self.rows,
        }

    def save_checkpoint(self) -> None:
        self.write_metrics()
        save_state(self.folder / CHECKPOINT, self.state())

    def restore(self) -> None:
        """Continue from the folder's checkpoint (exactly: RNG, buffer, optimisers, slots, counters)."""
        state = load_state(self.folder / CHECKPOINT)
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict(state["buffer"])
        self.env.load_state_dict(state["env"])
        self.loop = Loop(**state["loop"])
        torch.set_rng_state(state["rng"])
        self.obs, self.rows = state["obs"], state["rows"]
        self.ep_return, self.ep_cost, self.ep_len = state["ep_return"], state["ep_cost"], state["ep_len"]

    def metrics(self) -> pl.DataFrame:
        return pl.DataFrame(self.rows, schema=METRIC_SCHEMA)

    def write_metrics(self) -> None:
        with atomic_path(self.folder / METRICS) as tmp:
            self.metrics().write_parquet(tmp)

    # --- the loop ------------------------------------------------------------------------------
    def run(self, progress: bool = True, recorder=None, label: str = "") -> pl.DataFrame:
        """Train until train_cfg.episodes episodes have finished; returns the metrics table."""
        total, cfg = self.train_cfg.episodes, self.train_cfg
        bar = tqdm(total=total, initial=min(self.loop.episodes, total), desc=label, disable=not progress,
                   unit="ep", leave=False)
        while self.loop.episodes < total:
            before = len(self.rows)
            self.collect_and_update()
            for row in self.rows[before:]:
                if recorder is not None:
                    recorder.log_episode(row["episode"], {k: row[k] for k in ("return", "violation_rate", "lambda")})
                bar.set_postfix(ret=f"{row['return']:.1f}", viol=f"{row['violation_rate']:.3f}",
                                lam=f"{row['lambda']:.3f}")
            bar.update(min(self.loop.episodes, total) - bar.n)
            episodes = self.loop.episodes
            if episodes >= self.loop.next_eval or episodes >= total:
                self.loop.next_eval = (episodes // cfg.eval_every + 1) * cfg.eval_every
                metrics = self.evaluate()
                if recorder is not None:
                    recorder.log_eval(episodes, metrics | {"lambda": float(self.agent.lagrange.value)})
            if episodes >= self.loop.next_checkpoint or episodes >= total:
                self.loop.next_checkpoint = (episodes // cfg.checkpoint_every + 1) * cfg.checkpoint_every
                self.save_checkpoint()
        bar.close()
        return self.metrics()


def train_agent(
    train: TraceBatch, val: TraceBatch, regressor: nn.Module, folder: Path,
    sac_cfg: SACConfig = SACConfig(), env_cfg: EnvConfig = EnvConfig(),
    train_cfg: AgentTrainingConfig = AgentTrainingConfig(), constrained: bool = True, resume: bool = False,
    progress: bool = True, recorder=None, label: str = "",
) -> pl.DataFrame:
    """Train one agent into `folder` (checkpoint.*, best.*, training_metrics.parquet); returns its metrics.

    `resume` continues from folder's checkpoint when there is one (else starts afresh)."""
    folder.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(train_cfg.torch_threads)
    trainer = Trainer(train, val, regressor, folder, sac_cfg, env_cfg, train_cfg, constrained)
    if resume and (folder / f"{CHECKPOINT}.json").is_file():
        trainer.restore()
    return trainer.run(progress, recorder, label)


CONTROLLERS = {"cdrl": True, "ego_drl": False}
"""Agent kinds and whether they are constrained: C-DRL (SAC-Lagrangian) and Ego_DRL (lambda = 0)."""


def agent_folder(run: Run, style: str, controller: str) -> Path:
    """`<run>/agents/<style>/<controller>/`: checkpoint.*, best.*, training_metrics.parquet."""
    return run.path / "agents" / style / controller


def train_style(
    run: Run, style: str, controller: str = "cdrl", sac_cfg: SACConfig = SACConfig(),
    env_cfg: EnvConfig = EnvConfig(), train_cfg: AgentTrainingConfig = AgentTrainingConfig(),
    resume: bool = False, progress: bool = True, recorder=None,
) -> pl.DataFrame:
    """Train the `controller` agent of `style` on the style's train traces of `run` (validation on its
    val traces) with the style's regressor; returns its metrics with style and controller columns."""
    batches = style_batches(run, style)
    metrics = train_agent(
        batches["train"], batches["val"], load_regressor(run, style), agent_folder(run, style, controller),
        sac_cfg, env_cfg, train_cfg, constrained=CONTROLLERS[controller], resume=resume,
        progress=progress, recorder=recorder, label=f"{controller} {style}",
    )
    return metrics.with_columns(style=pl.lit(style), controller=pl.lit(controller))


def all_metrics(run: Run) -> pl.DataFrame:
    """Every trained agent's training_metrics.parquet, with style and controller columns."""
    frames = [
        pl.read_parquet(path).with_columns(style=pl.lit(style), controller=pl.lit(controller))
        for style in STYLES for controller in CONTROLLERS
        if (path := agent_folder(run, style, controller) / METRICS).is_file()
    ]
    return pl.concat(frames) if frames else pl.DataFrame()


def agents_to_train(styles: list[str], ego_drl_styles: tuple[str, ...]) -> list[tuple[str, str]]:
    """(style, controller) pairs: a C-DRL agent per style, Ego_DRL for the styles in ego_drl_styles."""
    unknown = [s for s in ego_drl_styles if s not in STYLES]
    if unknown:
        raise OptionError(f"--ego-drl-styles {','.join(ego_drl_styles)}", f"names unknown styles {unknown}",
                          f"use a comma-separated subset of {','.join(STYLES)} (or '' for none)")
    return [(s, "cdrl") for s in styles] + [(s, "ego_drl") for s in styles if s in ego_drl_styles]


def train_agents(
    run: Run, styles: list[str], sac_cfg: SACConfig, env_cfg: EnvConfig, train_cfg: AgentTrainingConfig,
    profile: str = "", resume: bool = False, progress: bool = True, recorder_for=None, on_done=None,
) -> pl.DataFrame:
    """Train every agent of `agents_to_train`, one after the other; after each, rewrite the run's
    training_metrics.parquet (all agents so far); finally record the manifest step.

    `recorder_for(style, controller)` may give a training recorder (closed after the agent);
    `on_done(style, controller, metrics)` is called after each agent (e.g. to print a line)."""
    agents = agents_to_train(styles, train_cfg.ego_drl_styles)
    for style, controller in agents:
        recorder = recorder_for(style, controller) if recorder_for is not None else None
        try:
            metrics = train_style(run, style, controller, sac_cfg, env_cfg, train_cfg, resume=resume,
                                  progress=progress, recorder=recorder)
        finally:
            if recorder is not None:
                recorder.close()
        run.write_table("training_metrics", all_metrics(run))
        if on_done is not None:
            on_done(style, controller, metrics)
    run.record_step("train-agents", config={"profile": profile, "sac": sac_cfg, "env": env_cfg, "training": train_cfg},
                    counts={"agents": len(agents)}, outputs=["training_metrics.parquet", "agents/"])
    return all_metrics(run)
