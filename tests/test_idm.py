"""IDM against hand-computed values, its limits, numpy/torch parity and monotonicity
(hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from aa_viz.predictors.idm import GAP_FLOOR, IDM_PRESETS, IDMParams, idm_accel


def test_hand_computed_value():
    # v = 20, gap = 30, approaching at 2 m/s, normal preset:
    # s* = 2 + 20 * 1.5 + 20 * 2 / (2 sqrt(1.0 * 1.5)) = 48.3299 m
    # a = 1.0 * (1 - (20 / 33.333)^4 - (48.3299 / 30)^2) = 1 - 0.1296 - 2.59531 = -1.72491
    assert idm_accel(20.0, 30.0, -2.0, IDM_PRESETS["normal"]) == pytest.approx(-1.72491, abs=1e-4)


def test_presets_differ_only_in_time_gap():
    assert [IDM_PRESETS[s].T for s in ("aggressive", "normal", "conservative")] == [1.0, 1.5, 1.8]
    assert {(p.v0, p.s0, p.a, p.b, p.delta) for p in IDM_PRESETS.values()} == {
        (120 / 3.6, 2.0, 1.0, 1.5, 4.0)
    }


@pytest.mark.parametrize("p", list(IDM_PRESETS.values()))
def test_standing_on_free_road_accelerates_at_a(p):
    assert idm_accel(0.0, 1e6, 0.0, p) == pytest.approx(p.a, abs=1e-9)


@pytest.mark.parametrize("p", list(IDM_PRESETS.values()))
def test_equilibrium_gap_gives_near_zero_acceleration(p):
    v = 5.0  # << v0
    a = idm_accel(v, p.s0 + v * p.T, 0.0, p)
    assert abs(a) == pytest.approx(p.a * (v / p.v0) ** 4)  # only the free-road term is left
    assert abs(a) < 1e-3


def test_at_desired_speed_on_free_road_it_stops_accelerating():
    p = IDMParams()
    assert idm_accel(p.v0, 1e9, 0.0, p) == pytest.approx(0.0, abs=1e-9)


def test_gap_at_or_below_zero_is_finite_strong_braking():
    p = IDMParams()
    at_floor = idm_accel(20.0, GAP_FLOOR, 0.0, p)
    values = idm_accel(np.full(3, 20.0), np.array([0.0, -5.0, GAP_FLOOR]), np.zeros(3), p)
    assert np.all(np.isfinite(values)) and np.allclose(values, at_floor)
    assert at_floor < -100 * p.b and at_floor < idm_accel(20.0, 1.0, 0.0, p)


def test_numpy_and_torch_agree():
    rng = np.random.default_rng(0)
    v, g, dv = rng.uniform(0, 40, 50), rng.uniform(-2, 150, 50), rng.uniform(-10, 10, 50)
    p = IDM_PRESETS["aggressive"]
    out = idm_accel(torch.from_numpy(v), torch.from_numpy(g), torch.from_numpy(dv), p)
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.numpy(), idm_accel(v, g, dv, p), rtol=1e-12)


speeds = st.floats(0.0, 45.0)
gaps = st.floats(0.5, 300.0)
rel = st.floats(-15.0, 15.0)


@settings(max_examples=200, deadline=None)
@given(speeds, gaps, gaps, rel)
def test_more_gap_never_means_less_acceleration(v, g1, g2, dv):
    lo, hi = sorted((g1, g2))
    assert idm_accel(v, hi, dv) >= idm_accel(v, lo, dv) - 1e-12


@settings(max_examples=200, deadline=None)
@given(speeds, gaps, rel, rel)
def test_faster_approach_never_means_more_acceleration(v, g, r1, r2):
    lo, hi = sorted((r1, r2))  # larger rel_v = leader pulling away
    assert idm_accel(v, g, lo) <= idm_accel(v, g, hi) + 1e-12
    assert idm_accel(v, g, hi) <= IDMParams().a + 1e-12
