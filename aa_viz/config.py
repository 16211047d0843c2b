"""Frozen configuration dataclasses with the paper's values as defaults. Every field documents its
unit and its source (equation, table or section of Selvaraj et al. 2024, or the cited work)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from aa_viz.errors import OptionError
from data_adapters.schema import STYLES

Profile = Literal["quick", "paper"]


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
class TraceLabelConfig:
    """How a trace's label follows from the shares of its action tags (paper Sec. III-A)."""

    min_share: float = 0.0
    """[-] the largest share must reach this for a label; otherwise the label is null. Our
    choice."""
    tie_break: tuple[str, ...] = ("normal", "conservative", "aggressive")
    """order that breaks ties between equal largest shares. Our choice."""

    def __post_init__(self) -> None:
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
    tau: float = 0.005
    """[-] soft target-network update rate (SAC defaults, Haarnoja et al. 2018; Ha et al. 2020)."""
    initial_alpha: float = 1.0
    """[-] initial entropy temperature, tuned automatically from there (Haarnoja et al. 2018,
    CleanRL)."""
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
    float32). "bfloat16" uses the CPU's AMX/AVX-512 BF16 units; at Table III's batch of 128 it
    measured slower than float32 (oneDNN's fixed cost per small bf16 matmul and the casts outweigh
    the AMX saving; benchmarks/bench_sac.py), hence float32. Not in the paper; our choice."""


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
    seed: int = 0
    """seed of torch's generator (environment traces, exploration, mini-batches)."""
    ego_drl_styles: tuple[str, ...] = STYLES
    """styles that also get the unconstrained Ego_DRL baseline (lambda = 0; Sec. IV-D)."""
    torch_threads: int = 1
    """torch intra-op threads while training. Our choice: at the paper's small network sizes one
    thread per agent is fastest (a second thread waits more than it helps,
    benchmarks/bench_sac.py)."""
    workers: int = 0
    """[processes] agents trained side by side, each in its own process with torch_threads threads;
    0 = one per CPU core (at most one per agent), 1 = one after the other in this process. Results
    do not depend on it (each agent seeds itself). Our choice."""


# `aa-viz train-agents --profile`: (SAC, environment, training) presets. `paper` is Table III as is;
# `quick` trains the three styles and Ego_DRL (aggressive) on the bundled sample in a few minutes.
AGENT_PROFILES: dict[str, tuple[SACConfig, EnvConfig, AgentTrainingConfig]] = {
    "paper": (SACConfig(), EnvConfig(), AgentTrainingConfig()),
    "quick": (
        SACConfig(buffer_size=200_000, random_episodes=40, lambda_lr=0.1),
        EnvConfig(
            limit_start_episode=40, limit_ramp_episodes=100, episode_steps=250, cost_margin=0.05
        ),
        AgentTrainingConfig(
            episodes=600, eval_every=100, checkpoint_every=100, ego_drl_styles=("aggressive",)
        ),
    ),
}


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
    "AGENT_PROFILES",
    "QUICK_REGRESSOR",
    "REGRESSOR_PRESETS",
    "STYLES",
    "AgentTrainingConfig",
    "CalibrationConfig",
    "EnvConfig",
    "FollowingConfig",
    "Profile",
    "RegressorConfig",
    "SACConfig",
    "StylesConfig",
    "TraceLabelConfig",
    "field",
    "field_docs",
    "regressor_preset",
    "replace",
]
