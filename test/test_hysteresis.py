"""The closed-form hysteresis update against direct integration of eq 12 along u."""
from __future__ import annotations

import numpy as np
import pytest
from reference import reference_hysteresis

from piezo_ros.core import StageParams, hysteresis_update

CASES = {
    'table1': StageParams(),
    'beta_eq_gamma': StageParams(beta=0.03, gamma=0.03),     # c = beta - gamma = 0
    'beta_eq_minus_gamma': StageParams(beta=0.02, gamma=-0.02),  # c = beta + gamma = 0
    'no_shape': StageParams(beta=0.0, gamma=0.0),
    'no_hysteresis': StageParams(alpha=0.0),
}


@pytest.mark.parametrize('name', sorted(CASES))
def test_random_path_matches_integration(name):
    p = CASES[name]
    rng = np.random.default_rng(7)
    u = np.cumsum(rng.normal(0.0, 15.0, size=200))  # wanders through both signs
    z = np.empty(u.size)
    zi, prev = 0.0, 0.0
    for i, ui in enumerate(u):
        zi = hysteresis_update(zi, ui - prev, p.alpha * p.d, p.beta, p.gamma)
        z[i], prev = zi, ui
    ref = reference_hysteresis(u, p)
    scale = max(np.max(np.abs(ref)), 1e-30)
    assert np.max(np.abs(z - ref)) <= 1e-8 * scale


def test_zero_crossing_inside_one_increment():
    p = StageParams()
    ad = p.alpha * p.d
    z0 = -5e-6  # negative, then a large rise crosses zero within the increment
    got = hysteresis_update(z0, 120.0, ad, p.beta, p.gamma)
    ref = reference_hysteresis(np.array([120.0]), p, z0=z0)[0]
    assert got > 0.0
    assert got == pytest.approx(ref, rel=1e-9)


def test_monotone_increments_compose():
    p = StageParams()
    ad = p.alpha * p.d
    for z0 in (-4e-6, 0.0, 3e-6):
        whole = hysteresis_update(z0, 90.0, ad, p.beta, p.gamma)
        parts = z0
        for _ in range(9):
            parts = hysteresis_update(parts, 10.0, ad, p.beta, p.gamma)
        assert parts == pytest.approx(whole, rel=1e-13, abs=1e-22)


def test_bound_from_rest():
    p = StageParams()
    z = hysteresis_update(0.0, 1e5, p.alpha * p.d, p.beta, p.gamma)
    assert z == pytest.approx(p.hysteresis_bound, rel=1e-12)
