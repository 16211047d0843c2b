"""Gipps against hand-computed values, its limits and numpy/torch parity."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from aa_viz.predictors.gipps import GippsParams, gipps_accel


def test_free_road_from_standstill():
    # v = 0: v_free = 2.5 a tau sqrt(0.025) after tau, so a = 2.5 * 1.7 * 0.158114 = 0.671985
    assert gipps_accel(0.0, 1e6, 0.0) == pytest.approx(0.671985, abs=1e-6)


def test_safe_speed_branch_hand_computed():
    # v = lead_v = 20, gap = 10, defaults:
    # radicand = (3.4 * 2/3)^2 + 3.4 (2 (10 - 2) - 20 * 2/3 + 400 / 3.2) = 439.2044;
    # v_safe = -2.26667 + 20.95720 = 18.69054 < v_free = 20.89598;
    # a = (18.69054 - 20) / (2/3)
    assert gipps_accel(20.0, 10.0, 0.0) == pytest.approx(-1.964192, abs=1e-5)


def test_at_desired_speed_on_free_road_it_holds_speed():
    p = GippsParams()
    assert gipps_accel(p.v0, 1e6, 0.0, p) == pytest.approx(0.0, abs=1e-12)


def test_gap_at_or_below_zero_brakes_harder_than_b():
    p = GippsParams()
    out = gipps_accel(np.array([20.0, 20.0]), np.array([0.0, -3.0]), np.zeros(2), p)
    expected = (-p.b * p.tau - 20.0) / p.tau  # radicand < 0 is taken as 0
    np.testing.assert_allclose(out, expected)
    assert math.isfinite(expected) and expected < -p.b


def test_numpy_and_torch_agree():
    rng = np.random.default_rng(1)
    v, g, dv = rng.uniform(0, 40, 40), rng.uniform(-2, 150, 40), rng.uniform(-10, 10, 40)
    out = gipps_accel(torch.from_numpy(v), torch.from_numpy(g), torch.from_numpy(dv))
    np.testing.assert_allclose(out.numpy(), gipps_accel(v, g, dv), rtol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 45.0), st.floats(0.0, 300.0), st.floats(0.0, 300.0), st.floats(-15.0, 15.0))
def test_more_gap_never_means_less_acceleration(v, g1, g2, dv):
    lo, hi = sorted((g1, g2))
    assert gipps_accel(v, hi, dv) >= gipps_accel(v, lo, dv) - 1e-9
