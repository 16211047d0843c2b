"""The car-following environment: Eq. 12 and the reward/cost by hand, the action-change limit and
its curriculum, collisions, unequal trace lengths, and the gymnasium env equal to the batched
one."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from agent_data import HeadwaySeeker, following

from aa_viz.config import EnvConfig
from aa_viz.control.env import (
    BatchedCarFollowingEnv,
    CarFollowingEnv,
    agent_cost,
    delta_a_limit,
    run_episodes,
)
from aa_viz.data.batches import batch_traces
from aa_viz.driving.rewards import comfort, human_similarity


@pytest.fixture(scope="module")
def traces():
    return batch_traces(following(n_traces=3, steps=30))  # lengths 30, 25, 20


def test_one_step_by_hand(traces):
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), 1)
    obs = env.reset(traces=torch.tensor([0]))
    x0, v0, lead_v0 = (
        float(traces["ego_x"][0, 0]),
        float(traces["ego_v"][0, 0]),
        float(traces["lead_v"][0, 0]),
    )
    gap0 = float(traces["lead_x"][0, 0]) - x0 - 4.5
    assert obs[0].tolist() == pytest.approx([0.0, gap0 / v0, v0, lead_v0 - v0, 0.0, 0.0])
    a_pred = 1.0 * (gap0 / v0 - 1.5) + 0.5 * (lead_v0 - v0)
    res = env.step(torch.tensor([0.2]))  # within the 0.24 m/s^2 limit from prev_a = 0
    x1, v1 = x0 + v0 * 0.08 + 0.5 * 0.2 * 0.08**2, v0 + 0.2 * 0.08  # Eq. 12
    gap1 = float(traces["lead_x"][0, 1]) - x1 - 4.5
    assert float(env.ego_x[0]) == pytest.approx(x1) and float(env.ego_v[0]) == pytest.approx(v1)
    assert float(res.info["a_pred"][0]) == pytest.approx(a_pred)
    expected = human_similarity(0.2 - a_pred) + comfort(0.2 / 0.08)
    assert float(res.reward[0]) == pytest.approx(expected)
    assert float(res.info["headway"][0]) == pytest.approx(gap1 / v1)
    assert float(res.cost[0]) == 0.0 and not bool(res.terminated[0] | res.truncated[0])


def test_action_change_is_limited_and_bounded(traces):
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), 3)
    env.reset(traces=torch.arange(3))
    res = env.step(torch.tensor([4.0, -9.0, 0.1]))
    assert res.info["accel"].tolist() == pytest.approx([0.24, -0.24, 0.1])
    res = env.step(torch.tensor([4.0, -9.0, 0.1]))
    assert res.info["accel"].tolist() == pytest.approx([0.48, -0.48, 0.1])
    env.limit = delta_a_limit(EnvConfig(), 0)  # curriculum start: any change within [-4, 4]
    res = env.step(torch.tensor([9.0, -9.0, 0.1]))
    assert res.info["accel"].tolist() == pytest.approx([4.0, -4.0, 0.1])
    assert res.info["jerk"].tolist() == pytest.approx(
        [(4.0 - 0.48) / 0.08, (-4.0 + 0.48) / 0.08, 0.0]
    )


def test_curriculum_schedule():
    cfg = EnvConfig(limit_start_episode=100, limit_ramp_episodes=200)
    assert delta_a_limit(cfg, 0) == 8.0 and delta_a_limit(cfg, 99) == 8.0
    assert delta_a_limit(cfg, 100) == pytest.approx(8.0)
    assert delta_a_limit(cfg, 200) == pytest.approx((8.0 + 0.24) / 2)
    assert delta_a_limit(cfg, 300) == pytest.approx(0.24) and delta_a_limit(
        cfg, 10_000
    ) == pytest.approx(0.24)
    switched = EnvConfig(limit_start_episode=5, limit_ramp_episodes=0)
    assert delta_a_limit(switched, 4) == 8.0 and delta_a_limit(switched, 5) == 0.24
    limits = [delta_a_limit(cfg, e) for e in range(0, 400, 7)]
    assert all(b <= a for a, b in itertools.pairwise(limits))


def test_collision_ends_the_episode_with_cost_one():
    close = batch_traces(following(n_traces=1, steps=30, headway0=0.3))  # 6 m behind at 20 m/s
    env = BatchedCarFollowingEnv(close, HeadwaySeeker(), 1, EnvConfig(max_delta_a=8.0))
    env.reset(traces=torch.tensor([0]))
    for _ in range(29):
        res = env.step(torch.tensor([4.0]))
        if bool(res.terminated[0]):
            break
    assert bool(res.terminated[0]) and not bool(res.truncated[0])
    assert float(res.cost[0]) == 1.0 and float(res.info["gap"][0]) <= 0.0
    assert (
        float(res.info["avoidable_cost"][0]) == 1.0
    )  # a collision always counts, recovered or not
    frozen = env.step(torch.tensor([4.0]))
    assert not bool(frozen.active[0]) and float(frozen.reward[0]) == 0.0


def test_violations_count_as_avoidable_only_after_the_headway_recovered():
    close = batch_traces(following(n_traces=1, steps=120, headway0=0.8))  # starts below omega = 1 s
    env = BatchedCarFollowingEnv(close, HeadwaySeeker(), 1, EnvConfig(max_delta_a=8.0))
    env.reset(traces=torch.tensor([0]))
    costs, avoidable = [], []
    for step in range(119):  # brake until the headway is back above omega, then close in again
        res = env.step(torch.tensor([-3.0 if step < 25 else 3.0]))
        costs.append(float(res.cost[0]))
        avoidable.append(float(res.info["avoidable_cost"][0]))
        assert float(res.info["violation"][0]) == costs[-1]  # no margin: the cost is the violation
        if bool(res.terminated[0] | res.truncated[0]):
            break
    first_ok = costs.index(0.0)
    assert first_ok > 0 and costs[first_ok:].count(1.0) > 0  # both kinds of violation happen
    assert (
        avoidable[:first_ok] == [0.0] * first_ok
    )  # not the agent's doing: inherited from the data
    assert avoidable[first_ok:] == costs[first_ok:]  # from recovery on, every violation counts


def test_cost_margin_tightens_the_cost_but_not_the_reported_violation():
    near = batch_traces(
        following(n_traces=1, steps=30, headway0=1.05)
    )  # between omega and omega + margin
    env = BatchedCarFollowingEnv(near, HeadwaySeeker(), 1, EnvConfig(cost_margin=0.1))
    obs = env.reset(traces=torch.tensor([0]))
    assert float(obs[0, 5]) == 1.0  # psi in the state is the agent's own (tightened) cost
    res = env.step(torch.tensor([0.0]))
    assert 1.0 < float(res.info["headway"][0]) < 1.1
    assert float(res.cost[0]) == 1.0 and float(res.info["violation"][0]) == 0.0
    assert float(res.info["avoidable_violation"][0]) == 0.0


def test_two_level_cost_by_hand():
    headway = torch.tensor([0.5, 0.999, 1.0, 1.02, 1.0499, 1.05, 3.0], dtype=torch.float64)
    one_level = agent_cost(headway, EnvConfig(cost_margin=0.05))
    assert one_level.tolist() == [1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0]  # Eq. 6 at 1.05 s
    two_level = agent_cost(headway, EnvConfig(cost_margin=0.05, margin_cost=0.5))
    assert two_level.tolist() == [1.0, 1.0, 0.5, 0.5, 0.5, 0.0, 0.0]
    paper = agent_cost(headway, EnvConfig(margin_cost=0.5))  # no margin: Eq. 6 whatever the level
    assert paper.tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def test_inside_the_margin_the_two_level_cost_is_the_cost_and_the_state():
    near = batch_traces(following(n_traces=1, steps=30, headway0=1.05))
    cfg = EnvConfig(cost_margin=0.1, margin_cost=0.5)
    env = BatchedCarFollowingEnv(near, HeadwaySeeker(), 1, cfg)
    obs = env.reset(traces=torch.tensor([0]))
    assert float(obs[0, 5]) == 0.5
    res = env.step(torch.tensor([0.0]))
    assert 1.0 < float(res.info["headway"][0]) < 1.1
    assert float(res.cost[0]) == 0.5 and float(res.obs[0, 5]) == 0.5
    assert float(res.info["violation"][0]) == 0.0


def test_unequal_lengths_end_at_each_trace_end(traces):
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), 3)
    out = run_episodes(env, lambda obs: torch.zeros(len(obs)), torch.arange(3))
    assert out["mask"].sum(dim=1).tolist() == [29, 24, 19]  # lengths - 1 transitions each
    assert bool((out["reward"][~out["mask"]] == 0).all())


def test_gym_env_gives_the_batched_trajectories(traces):
    rng = np.random.default_rng(1)
    actions = rng.uniform(-4, 4, size=(3, 30))
    batched = BatchedCarFollowingEnv(traces, HeadwaySeeker(), 3)
    b_obs = [batched.reset(traces=torch.arange(3)).numpy()]
    b_rew = []
    for k in range(30):
        res = batched.step(torch.from_numpy(actions[:, k]))
        b_obs.append(res.obs.numpy())
        b_rew.append(res.reward.numpy())
    gym_env = CarFollowingEnv(traces, HeadwaySeeker())
    for i in range(3):
        obs, info = gym_env.reset(seed=0, options={"trace": i})
        assert info["trace_id"] == traces.trace_ids[i]
        np.testing.assert_array_equal(obs, b_obs[0][i])
        for k in range(30):
            obs, reward, terminated, truncated, _ = gym_env.step(actions[i, k : k + 1])
            np.testing.assert_array_equal(obs, b_obs[k + 1][i])
            assert reward == b_rew[k][i]
            if terminated or truncated:
                break
        assert truncated and k + 1 == int(traces.lengths[i]) - 1


@pytest.mark.filterwarnings(
    "ignore:.*(infinity|symmetric and normalized).*"
)  # advice: physical units kept
def test_gym_env_passes_the_gymnasium_checker(traces):
    from gymnasium.utils.env_checker import check_env

    check_env(CarFollowingEnv(traces, HeadwaySeeker()), skip_render_check=True)


def test_random_reset_covers_the_traces(traces):
    env = CarFollowingEnv(traces, HeadwaySeeker())
    seen = {env.reset(seed=s)[1]["trace_id"] for s in range(20)}
    assert seen == set(traces.trace_ids)
    assert not math.isnan(float(env.batched.observe().sum()))


def test_windowed_episodes_start_from_the_human_state(traces):
    env = BatchedCarFollowingEnv(traces, HeadwaySeeker(), 64, EnvConfig(episode_steps=10))
    torch.manual_seed(5)
    env.reset()
    assert bool(((env.end - env.k) <= 10).all()) and bool(
        (env.end <= traces.lengths[env.trace] - 1).all()
    )
    assert int(env.k.max()) > 0  # random starts, not only step 0
    torch.testing.assert_close(env.ego_v, traces["ego_v"][env.trace, env.k])
    torch.testing.assert_close(env.ego_x, traces["ego_x"][env.trace, env.k])
    out = run_episodes(env, lambda obs: torch.zeros(len(obs)), torch.arange(3).repeat(22)[:64])
    assert out["mask"][:3].sum(dim=1).tolist() == [29, 24, 19]  # given traces: whole traces
