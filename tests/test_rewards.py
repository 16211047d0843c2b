"""The C-DRL reward terms and cost against hand-computed values and their documented invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from aa_viz.driving.rewards import RewardConfig, comfort, cost, human_similarity


def test_human_similarity_hand_values():
    # r_h = 2 tanh(-2 xi) + 1 (Eq. 9-11)
    assert human_similarity(0.0) == pytest.approx(1.0)
    assert human_similarity(0.5) == pytest.approx(2 * math.tanh(-1.0) + 1)  # -0.5232
    assert human_similarity(-0.5) == pytest.approx(-0.523188, abs=1e-6)
    assert float(human_similarity(torch.tensor(2.0))) == pytest.approx(2 * math.tanh(-4.0) + 1)


def test_comfort_4pl_hand_values():
    # r_c = -1 + 1 / (1 + (|j| / 1.5)^2)
    assert comfort(0.0) == pytest.approx(0.0)
    assert comfort(1.5) == pytest.approx(-0.5)
    assert comfort(3.0) == pytest.approx(-0.8)  # the 0.24 m/s^2-per-step limit, 3 m/s^3
    assert comfort(-1.0) == pytest.approx(-1 + 1 / (1 + (1 / 1.5) ** 2))  # -0.3077
    assert float(comfort(torch.tensor(30.0))) == pytest.approx(-1 + 1 / 401)


def test_cost_is_a_violation_below_omega():
    headways = np.array([0.0, 0.5, 0.999, 1.0, 1.5, 10.0])
    np.testing.assert_array_equal(cost(headways), [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(cost(torch.from_numpy(headways)).numpy(), [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(cost(headways, RewardConfig(omega=2.0)), [1, 1, 1, 1, 1, 0])


@given(st.floats(0, 50), st.floats(0, 50))
def test_rewards_are_bounded_and_fall_with_error(a, b):
    lo, hi = sorted((a, b))
    assert -1.0 <= human_similarity(hi) <= human_similarity(lo) <= 1.0
    assert -1.0 <= comfort(hi) <= comfort(lo) <= 0.0
    assert comfort(-hi) == pytest.approx(comfort(hi))


@given(st.lists(st.floats(-20, 20), min_size=1, max_size=20))
def test_numpy_and_torch_agree(values):
    x = np.array(values)
    np.testing.assert_allclose(human_similarity(torch.from_numpy(x)).numpy(), human_similarity(x))
    np.testing.assert_allclose(comfort(torch.from_numpy(x)).numpy(), comfort(x))
