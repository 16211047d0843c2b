"""The agent options the ablation varies: what the replay buffer stores, how the best model is
chosen, a fixed temperature, the state with the leader's lags, the actor acting in Delta a and the
residual actor.
Each against hand-computed values or the invariant it promises."""

from __future__ import annotations

import dataclasses
import json
import math

import polars as pl
import pytest
import torch
from agent_data import HeadwaySeeker, following

from aa_viz.config import AgentTrainingConfig, ConfigValueError, EnvConfig, SACConfig
from aa_viz.control.agent_evaluation import agent_controller
from aa_viz.control.agent_files import check_best
from aa_viz.control.checkpoint import load_state
from aa_viz.control.env import (
    LEAD_LAGS,
    OBS_NAMES,
    BatchedCarFollowingEnv,
    action_bound,
    action_origin,
    actor_action,
    commanded_acceleration,
    obs_names,
    run_episodes,
)
from aa_viz.control.sac import SACLagrangian
from aa_viz.control.safety_layer import safety_layer_bound
from aa_viz.control.trainer import (
    Loop,
    Trainer,
    evaluate_policy,
    mean_rmse,
    recovered_steps,
    selection_score,
    train_agent,
)
from aa_viz.data.batches import batch_traces
from aa_viz.driving.drive import drive, predict
from aa_viz.errors import OptionError
from aa_viz.predictors.shield import ShieldParams, shield_controller

SMALL_SAC = SACConfig(actor_hidden=(16, 16, 16), critic_hidden=(16, 16), random_episodes=0)
# The action-change limit is on from the first step, so a random action is mostly cut by it.
LIMITED = EnvConfig(limit_start_episode=0, limit_ramp_episodes=0)


def trainer(tmp_path, sac: SACConfig, env: EnvConfig = LIMITED, **train) -> Trainer:
    traces = batch_traces(following(n_traces=3, steps=40))
    cfg = AgentTrainingConfig(n_envs=4, **train)
    return Trainer(traces, traces, HeadwaySeeker(), tmp_path, sac, env, cfg)


@pytest.mark.parametrize("stored", ["proposed", "executed"])
def test_the_buffer_stores_the_proposed_or_the_executed_action(tmp_path, stored):
    t = trainer(tmp_path, SACConfig(random_episodes=100, stored_action=stored))
    prev = t.env.prev_a.clone()
    t.collect_and_update()
    action = t.buffer.data["action"][:4].double()
    executed = t.env.prev_a  # the step applied it
    assert bool(((executed - prev).abs() <= LIMITED.max_delta_a + 1e-9).all())
    if stored == "executed":
        torch.testing.assert_close(action, executed.float().double())
    else:  # uniform draws on [-4, 4]: outside the +-0.24 band around 0 almost surely
        assert bool(((action - prev).abs() > LIMITED.max_delta_a).any())
        assert not torch.allclose(action, executed.float().double())


def test_mean_rmse_over_the_traces_that_have_steps_in_the_mask():
    err = torch.tensor([[1.0, 4.0, 9.0], [4.0, 4.0, 0.0], [1.0, 1.0, 1.0]])
    where = torch.tensor([[False, True, True], [True, True, False], [False, False, False]])
    # trace 0: sqrt((4 + 9) / 2); trace 1: sqrt(4); trace 2 has no step and is left out
    assert mean_rmse(err, where) == pytest.approx((math.sqrt(6.5) + 2.0) / 2)
    assert math.isnan(mean_rmse(err, torch.zeros_like(where)))


def test_the_recovered_steps_start_at_omega_and_end_with_the_trace():
    mask = torch.tensor([[True, True, True, False, False], [True, True, True, True, True]])
    headway = torch.tensor([[0.8, 1.2, 0.9, 0.0, 0.0], [1.0, 0.5, 2.0, 0.7, 1.1]])
    expected = torch.tensor([[False, True, True, False, False], [True] * 5])
    assert torch.equal(recovered_steps(mask, headway, 1.0), expected)


def test_selection_by_rmse_prefers_the_closest_safe_model():
    close = {"return": 10.0, "rmse_to_regressor_after": 0.05, "avoidable_violations": 0}
    rewarding = {"return": 90.0, "rmse_to_regressor_after": 0.30, "avoidable_violations": 0}
    unsafe = {"return": 99.0, "rmse_to_regressor_after": 0.01, "avoidable_violations": 1}
    by_rmse = sorted([unsafe, rewarding, close], key=lambda m: selection_score(m, "rmse"))
    by_return = sorted([unsafe, rewarding, close], key=lambda m: selection_score(m, "return"))
    assert by_rmse == [unsafe, rewarding, close]
    assert by_return == [unsafe, close, rewarding]


def test_with_no_safe_evaluation_the_tie_rule_picks_among_the_fewest_violations():
    first_nine = {"return": 5.0, "rmse_to_regressor_after": 0.30, "avoidable_violations": 9}
    closer_nine = {"return": 1.0, "rmse_to_regressor_after": 0.25, "avoidable_violations": 9}
    closest_ten = {"return": 9.0, "rmse_to_regressor_after": 0.20, "avoidable_violations": 10}
    evals = [closest_ten, first_nine, closer_nine]  # in training order

    def best(selection, ties, among):
        return max(among, key=lambda m: selection_score(m, selection, ties))  # first of equals

    assert best("rmse", "first", evals) is first_nine
    assert best("rmse", "key", evals) is closer_nine
    assert best("return", "key", evals) is first_nine
    safe = {"return": -50.0, "rmse_to_regressor_after": 0.9, "avoidable_violations": 0}
    assert best("rmse", "key", [*evals, safe]) is safe
    assert selection_score(closer_nine, "rmse", "key") == (-9.0, -0.25)
    with pytest.raises(OptionError, match="--unsafe-ties"):
        selection_score(safe, "rmse", "last")


def test_a_checkpoint_with_the_older_one_number_score_resumes_its_best_model():
    unsafe = Loop.from_state({"episodes": 300, "best_score": -1e6 * (1.0 + 9)})
    safe = Loop.from_state({"episodes": 300, "best_score": -0.25})
    assert unsafe.best_score == (-9.0, -math.inf)
    assert safe.best_score == (0.0, -0.25)
    saved = json.loads(json.dumps(dataclasses.asdict(Loop(best_score=(-2.0, 1.5)))))
    assert Loop.from_state(saved) == Loop(best_score=(-2.0, 1.5))  # the JSON list back as a pair


SELECTION_TRAIN = AgentTrainingConfig(episodes=30, n_envs=4, eval_every=5, checkpoint_every=1000)
SELECTION_SAC = SACConfig(
    actor_hidden=(16, 16, 16), critic_hidden=(16, 16), random_episodes=5, update_every=2
)
"""A run of six evaluations, long enough for the selection rules to pick different ones."""


def test_the_best_model_is_the_one_the_selection_names(tmp_path):
    traces = batch_traces(following(n_traces=3, steps=40, headway0=1.4))
    for selection, ties in (("return", "first"), ("rmse", "key")):
        folder = tmp_path / selection
        metrics = train_agent(
            traces,
            traces,
            HeadwaySeeker(),
            folder,
            SELECTION_SAC,
            LIMITED,
            dataclasses.replace(SELECTION_TRAIN, selection=selection, unsafe_ties=ties),
            progress=False,
        )
        evals = metrics.filter(pl.col("kind") == "eval").to_dicts()
        best = max(evals, key=lambda m: selection_score(m, selection, ties))
        assert load_state(folder / "best")["episode"] == best["episode"]
        assert all(not math.isnan(m["rmse_to_regressor_after"]) for m in evals)


def test_when_no_evaluation_is_safe_the_trainer_keeps_the_tie_rules_pick(tmp_path):
    traces = batch_traces(following(n_traces=3, steps=40, headway0=1.4))
    # validation egos start just above 1 s behind a slower leader: every policy dips below omega
    val = batch_traces(following(n_traces=2, steps=40, headway0=1.02, lead_speed=19.0))
    picked = {}
    for ties in ("first", "key"):
        train = dataclasses.replace(SELECTION_TRAIN, selection="rmse", unsafe_ties=ties)
        metrics = train_agent(
            traces,
            val,
            HeadwaySeeker(),
            tmp_path / ties,
            SELECTION_SAC,
            LIMITED,
            train,
            progress=False,
        )
        evals = metrics.filter(pl.col("kind") == "eval").to_dicts()
        assert all(m["avoidable_violations"] > 0 for m in evals)
        best = max(evals, key=lambda m: selection_score(m, "rmse", ties))
        picked[ties] = load_state(tmp_path / ties / "best")["episode"]
        assert picked[ties] == best["episode"]
    assert picked["first"] != picked["key"]  # equally unsafe evaluations, the rules differ


@pytest.mark.parametrize("tune", [True, False])
def test_a_fixed_temperature_stays_at_its_initial_value(tune):
    torch.manual_seed(0)
    agent = SACLagrangian(dataclasses.replace(SMALL_SAC, tune_alpha=tune, initial_alpha=0.05))
    batch = {
        "obs": torch.randn(32, 6),
        "action": torch.rand(32) * 8 - 4,
        "reward": torch.randn(32),
        "cost": torch.zeros(32),
        "next_obs": torch.randn(32, 6),
        "terminated": torch.zeros(32),
    }
    before = float(agent.log_alpha.detach())
    assert math.exp(before) == pytest.approx(0.05, rel=1e-6)
    for _ in range(3):
        agent.update(batch)
    assert (float(agent.log_alpha.detach()) == before) is not tune


def test_the_lag_state_observes_the_leaders_recorded_lags():
    frame = following(n_traces=2, steps=30)
    traces = batch_traces(frame)
    cfg = EnvConfig(agent_state="eq7_lead_lags")
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), 2, cfg)
    obs = env.reset(traces=torch.arange(2))
    for _ in range(5):
        obs = env.step(torch.zeros(2)).obs
    assert obs.shape == (2, len(OBS_NAMES) + len(LEAD_LAGS)) and obs_names(cfg)[6:] == LEAD_LAGS
    plain = BatchedCarFollowingEnv(traces, HeadwaySeeker(), 2, EnvConfig())
    plain.load_state_dict(env.state_dict())
    torch.testing.assert_close(obs[:, :6], plain.observe(), rtol=0, atol=0)
    # at step 5 the lags are the leader's recorded a and v at steps 4 and 3
    for i, trace_id in enumerate(traces.trace_ids):
        rows = frame.filter(frame["trace_id"] == trace_id).sort("step")
        lead_a, lead_v = rows["lead_a"].to_list(), rows["lead_v"].to_list()
        expected = [lead_a[4], lead_a[3], lead_v[4], lead_v[3]]
        assert obs[i, 6:].tolist() == pytest.approx(expected, abs=1e-9)


def test_a_lag_state_agent_trains_saves_and_loads_with_ten_inputs(tmp_path):
    from aa_viz.control.agent_evaluation import load_best

    traces = batch_traces(following(n_traces=3, steps=40))
    env = EnvConfig(agent_state="eq7_lead_lags", limit_start_episode=2, limit_ramp_episodes=2)
    sac = SACConfig(actor_hidden=(16, 16, 16), critic_hidden=(16, 16), random_episodes=2)
    train_agent(
        traces,
        traces,
        HeadwaySeeker(),
        tmp_path,
        sac,
        env,
        AgentTrainingConfig(episodes=8, n_envs=4, eval_every=4, checkpoint_every=1000),
        progress=False,
    )
    tree = check_best(tmp_path / "best")
    assert tree["env"]["agent_state"] == "eq7_lead_lags"
    agent, _ = load_best(tmp_path / "best", "cpu")
    assert agent.actor.trunk[0].in_features == 10


def no_a_pred() -> torch.Tensor:
    raise AssertionError("this action space must not ask the regressor")


def test_a_delta_action_is_added_to_the_previous_acceleration():
    prev, delta = torch.tensor([0.5, -1.0, 3.9]), torch.tensor([0.2, -0.24, 0.1])
    cfg = EnvConfig(action_space="delta")
    state = {"prev_action": prev}
    origin = action_origin(state, cfg, no_a_pred)
    assert torch.equal(origin, prev)
    assert commanded_acceleration(delta, origin, state, cfg).tolist() == pytest.approx(
        [0.7, -1.24, 4.0]
    )
    assert actor_action(torch.tensor([0.7, -1.24, 4.0]), origin).tolist() == pytest.approx(
        delta.tolist()
    )
    zero = action_origin(state, EnvConfig(), no_a_pred)
    assert torch.equal(commanded_acceleration(delta, zero, state, EnvConfig()), delta)
    assert action_bound(cfg) == 0.24 and action_bound(EnvConfig()) == 4.0


def residual_state(headway: list[float], lead_v: list[float], ego_v: list[float]) -> dict:
    n = len(headway)
    state = {name: torch.zeros(n, dtype=torch.float64) for name in (*LEAD_LAGS, "lead_a")}
    state["lead_v_lag1"] = state["lead_v_lag2"] = torch.tensor(lead_v, dtype=torch.float64)
    return state | {
        "headway": torch.tensor(headway, dtype=torch.float64),
        "gap": torch.tensor(headway, dtype=torch.float64)
        * torch.tensor(ego_v, dtype=torch.float64),
        "rel_v": torch.tensor(lead_v, dtype=torch.float64)
        - torch.tensor(ego_v, dtype=torch.float64),
        "lead_v": torch.tensor(lead_v, dtype=torch.float64),
        "ego_v": torch.tensor(ego_v, dtype=torch.float64),
        "prev_action": torch.tensor([0.3, -0.2], dtype=torch.float64),
    }


def test_a_residual_action_is_added_to_the_regressors_acceleration():
    # HeadwaySeeker: a = (headway - 1.5) + 0.5 (lead_v - ego_v): 0.5 + 0.5 * 2 = 1.5 and
    # -1.0 + 0.5 * -4 = -3.0
    state = residual_state([2.0, 0.5], [22.0, 16.0], [20.0, 20.0])
    cfg = EnvConfig(action_space="residual")
    origin = action_origin(state, cfg, lambda: predict(HeadwaySeeker(), state))
    assert origin.tolist() == pytest.approx([1.5, -3.0])
    commanded = commanded_acceleration(torch.tensor([-0.5, 1.0]), origin, state, cfg)
    assert commanded.tolist() == pytest.approx([1.0, -2.0])
    assert actor_action(torch.tensor([1.5, -3.0]), origin).tolist() == pytest.approx([0.0, 0.0])
    assert action_bound(cfg) == 4.0
    assert action_bound(EnvConfig(action_space="residual", residual_bound=1.0)) == 1.0
    assert action_bound(EnvConfig(action_space="shielded_residual", residual_bound=0.5)) == 0.5
    assert action_bound(EnvConfig(residual_bound=0.5)) == 4.0  # the acceleration actor: a_max


def test_a_shielded_residual_action_is_added_to_the_shielded_regressors_acceleration():
    # gaps 40 m and 10 m at 20 m/s, the leader 2 m/s faster / 4 m/s slower, lead_a 0, dt 0.08,
    # omega 1 s, decay 0.02: bound = (0.02 (gap - 20) + rel_v 0.08) / (0.08 + 0.0032)
    # = (0.4 + 0.16) / 0.0832 = 6.73 above a_pred 1.5, and (-0.2 - 0.32) / 0.0832 = -6.25
    state = residual_state([2.0, 0.5], [22.0, 16.0], [20.0, 20.0])
    cfg = EnvConfig(action_space="shielded_residual")
    shield = ShieldParams(omega=1.0, decay=0.02)
    origin = action_origin(state, cfg, lambda: predict(HeadwaySeeker(), state), shield)
    assert origin.tolist() == pytest.approx([1.5, -6.25])
    commanded = commanded_acceleration(torch.tensor([0.5, 1.0]), origin, state, cfg)
    assert commanded.tolist() == pytest.approx([2.0, -5.25])
    with pytest.raises(OptionError, match="action-space"):
        action_origin(state, cfg, lambda: predict(HeadwaySeeker(), state))


def test_a_step_the_safety_layer_lowered_costs_the_layer_cost_once_recovered():
    # three slots at 1.1 s (recovered from the start), one at 0.8 s (still recovering), no
    # change limit: slot 0 asks for 1 m/s^2 more than the layer's bound and is lowered to it;
    # slot 1 asks for the bound itself; slot 2 is lowered too, but with the limit of 0.24 m/s^2
    # per step both commands are cut to the same acceleration, so the layer changed nothing.
    # A step at 1.1 s costs nothing of its own, so a lowered one costs layer_cost 0.5
    high = following(n_traces=3, steps=40, headway0=1.1).filter(pl.col("trace_id") != "toy:2")
    traces = batch_traces(
        pl.concat(
            [
                high,
                following(n_traces=1, steps=40, headway0=0.8).with_columns(
                    trace_id=pl.lit("toy:low")
                ),
            ]
        )
    )
    cfg = EnvConfig(action_space="shielded_residual", safety_layer=True, layer_cost=0.5)
    env = BatchedCarFollowingEnv(
        traces, HeadwaySeeker(), 4, cfg, shield=ShieldParams(omega=1.0, decay=1.0)
    )
    env.reset(traces=torch.tensor([0, 1, 0, 2]))
    env.limit = cfg.a_max - cfg.a_min
    bound = safety_layer_bound(env.controller_state(), cfg)
    assert bool((bound < cfg.a_max - 1.0).all())  # the layer binds below a_max
    proposed = bound + torch.tensor([1.0, 0.0, 1.0, 1.0], dtype=torch.float64)
    commanded = commanded_acceleration(proposed, torch.zeros(4), env.controller_state(), cfg)
    torch.testing.assert_close(commanded, bound)
    res = env.step(commanded, proposed=proposed)
    assert res.info["layer_lowered"].tolist() == [1.0, 0.0, 1.0, 1.0]
    assert res.cost.tolist()[:3] == [0.5, 0.0, 0.5]
    assert res.info["avoidable_cost"].tolist() == [0.5, 0.0, 0.5, 0.0]  # slot 3 still recovering
    assert float(res.cost[3]) == 1.0  # below omega: the larger cost

    env.reset(traces=torch.tensor([0, 1, 0, 2]))
    env.limit = cfg.max_delta_a
    cut = env.prev_a + 0.5  # both above the band: the step executes prev_a + 0.24 for both
    res = env.step(cut, proposed=cut + 1.0)
    assert res.info["layer_lowered"].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert res.cost.tolist()[:3] == [0.0, 0.0, 0.0]
    free = BatchedCarFollowingEnv(
        traces,
        HeadwaySeeker(),
        4,
        EnvConfig(action_space="shielded_residual", safety_layer=True),
        shield=ShieldParams(omega=1.0, decay=1.0),
    )
    free.reset(traces=torch.tensor([0, 1, 0, 2]))
    free.limit = cfg.a_max - cfg.a_min
    assert free.step(commanded, proposed=proposed).cost.tolist()[:3] == [0.0, 0.0, 0.0]


def test_a_layer_cost_without_the_safety_layer_is_refused():
    with pytest.raises(ConfigValueError, match=r"layer_cost.*--safety-layer true"):
        EnvConfig(layer_cost=0.5)


def test_an_agent_pushing_at_the_safety_layer_never_drops_below_omega():
    traces = batch_traces(following(n_traces=3, steps=120, headway0=1.5))
    pushy = SACLagrangian(SACConfig(), EnvConfig(action_space="shielded_residual"), True)
    with torch.no_grad():
        pushy.actor.head.weight.zero_()
        pushy.actor.head.bias.fill_(5.0)  # greedy action about +a_bound: always faster
    shield = ShieldParams(omega=1.0, decay=1.0)

    def headways(safety_layer: bool) -> torch.Tensor:
        cfg = EnvConfig(action_space="shielded_residual", safety_layer=safety_layer)
        controller = agent_controller(pushy, cfg, HeadwaySeeker(), shield)
        track = drive(traces, controller, cfg.dt, cfg, delta_limit=cfg.max_delta_a)
        return track["headway"][traces.mask & track["alive"]]

    assert float(headways(False).min()) < 1.0  # the agent undoes the shield
    assert float(headways(True).min()) >= 1.0
    # validation steps the environment: the same layer, the same closest approach
    cfg = EnvConfig(action_space="shielded_residual", safety_layer=True)
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), traces.n, cfg, shield=shield)
    validated = evaluate_policy(pushy, env)["min_headway"]
    assert validated == pytest.approx(float(headways(True).min()), abs=1e-9)


@pytest.mark.parametrize("stored", ["proposed", "executed"])
def test_a_delta_agent_changes_its_acceleration_within_the_limit_from_the_first_episode(
    tmp_path, stored
):
    # the curriculum leaves the change free for 100 episodes; a delta actor cannot ask for more
    env = EnvConfig(action_space="delta")
    t = trainer(tmp_path, SACConfig(random_episodes=100, stored_action=stored), env)
    for _ in range(5):
        prev = t.env.prev_a.clone()
        size = t.buffer.size
        t.collect_and_update()
        change = t.env.prev_a - prev
        assert bool((change.abs() <= env.max_delta_a + 1e-9).all())
        stored_action = t.buffer.data["action"][size : size + 4].double()
        assert bool((stored_action.abs() <= env.max_delta_a + 1e-6).all())
        if stored == "executed":
            torch.testing.assert_close(stored_action, change.float().double())


def test_a_delta_agent_trains_saves_and_drives_within_the_limit(tmp_path):
    from aa_viz.control.agent_evaluation import agent_controller, load_best

    traces = batch_traces(following(n_traces=3, steps=40))
    env = EnvConfig(action_space="delta")
    train_agent(
        traces,
        traces,
        HeadwaySeeker(),
        tmp_path,
        dataclasses.replace(SMALL_SAC, random_episodes=2),
        env,
        AgentTrainingConfig(episodes=8, n_envs=4, eval_every=4, checkpoint_every=1000),
        progress=False,
    )
    agent, _ = load_best(tmp_path / "best", "cpu")
    assert agent.a_bound == env.max_delta_a
    prev = torch.tensor([-2.0, 0.0, 1.5], dtype=torch.float64)
    state = {
        "lead_a": torch.zeros(3, dtype=torch.float64),
        "headway": torch.tensor([0.6, 1.5, 4.0], dtype=torch.float64),
        "ego_v": torch.tensor([10.0, 20.0, 30.0], dtype=torch.float64),
        "rel_v": torch.tensor([-2.0, 0.0, 1.0], dtype=torch.float64),
        "prev_action": prev,
    }
    accel = agent_controller(agent, env, HeadwaySeeker())(state)
    assert bool(((accel - prev).abs() <= env.max_delta_a + 1e-6).all())


def test_a_residual_agent_acting_zero_scores_zero_error_to_its_regressor():
    # a change limit wider than the range never binds, so the ego drives exactly a_pred
    env_cfg = EnvConfig(action_space="residual", max_delta_a=8.0)
    traces = batch_traces(following(n_traces=3, steps=40, headway0=1.2))
    agent = SACLagrangian(SMALL_SAC, env_cfg)
    with torch.no_grad():
        agent.actor.head.weight.zero_()
        agent.actor.head.bias.zero_()
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), traces.n, env_cfg)
    metrics = evaluate_policy(agent, env)
    assert metrics["rmse_to_regressor"] == 0.0
    assert evaluate_policy(SACLagrangian(SMALL_SAC, env_cfg), env)["rmse_to_regressor"] > 0.0


def test_the_environments_shielded_origin_drives_as_the_shielded_regressor():
    # training and validation step the environment from env.action_origin: a zero action there
    # must drive exactly as the shielded_dnn controller in drive()
    env_cfg = EnvConfig(action_space="shielded_residual", max_delta_a=8.0)
    shield = ShieldParams(omega=1.3, decay=0.1)
    traces = batch_traces(following(n_traces=3, steps=40, headway0=1.2))
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), traces.n, env_cfg, shield=shield)
    out = run_episodes(env, lambda obs: env.action_origin(), torch.arange(traces.n))
    shielded = drive(
        traces, shield_controller(HeadwaySeeker(), shield, env_cfg.dt), env_cfg.dt, env_cfg
    )
    for i in range(traces.n):
        n = int(out["mask"][i].sum())
        torch.testing.assert_close(out["accel"][i, :n], shielded["ego_a"][i, :n], rtol=0, atol=0)
    assert bool((out["accel"] < out["a_pred"] - 1e-9).any())  # the shield braked somewhere
