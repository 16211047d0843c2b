"""The normalised Lagrange multiplier: dual ascent on its logit, bounds, Ego_DRL's fixed zero,
state."""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from aa_viz.control.lagrange import LagrangeMultiplier


def test_rises_under_violation_and_falls_without():
    lam = LagrangeMultiplier(initial=0.5, lr=0.1, threshold=0.1)
    values = [float(lam.value)]
    for _ in range(20):
        lam.update(torch.tensor([0.6]))  # violation rate above b
        values.append(float(lam.value))
    assert all(b > a for a, b in itertools.pairwise(values))
    assert values[-1] < 1.0
    for _ in range(80):
        lam.update(torch.tensor([0.0, 0.0]))  # no violation: below b
        values.append(float(lam.value))
    assert all(b < a for a, b in itertools.pairwise(values[21:]))
    assert 0.0 < values[-1] < values[0]


def test_hand_computed_step():
    lam = LagrangeMultiplier(initial=0.5, lr=0.1, threshold=0.1)
    lam.update(torch.tensor([0.6, 0.3]))  # logit 0 + 0.1 * (0.5 + 0.2) = 0.07
    assert float(lam.value) == pytest.approx(1 / (1 + math.exp(-0.07)))
    lam.update(torch.tensor([0.1]))  # exactly at the threshold: unchanged
    assert float(lam.logit) == pytest.approx(0.07)


def test_ego_drl_is_fixed_at_zero():
    lam = LagrangeMultiplier(fixed=True)
    lam.update(torch.tensor([1.0, 1.0]))
    assert float(lam.value) == 0.0


def test_state_round_trip():
    lam = LagrangeMultiplier(initial=0.2, lr=0.3)
    lam.update(torch.tensor([0.9]))
    other = LagrangeMultiplier()
    other.load_state_dict(lam.state_dict())
    assert float(other.value) == float(lam.value)
    assert not other.fixed


def test_initial_value_must_be_inside_the_unit_interval():
    with pytest.raises(ValueError, match="initial lambda"):
        LagrangeMultiplier(initial=1.0)
