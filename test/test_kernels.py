"""The compiled offline kernels against the float path and independent references.

The traces they make are held to Radau and to the long-double recurrence in test_model
and test_joints; here, their pieces: each law's compiled and float forms agree within a
few ulp (two code paths are never held to the bit), and the kernels work where numba has
nowhere to cache them."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.core import StageParams, hysteresis_update, simulate
from piezo_ros.core.model import kernels

REPO = Path(__file__).resolve().parents[1]
EPS = np.finfo(float).eps


def test_compiled_expm1_is_libm_s_within_two_ulp_on_every_branch():
    """The Taylor polynomials (below 2^-7 and 2^-3) and libm's expm1 beyond."""
    rng = np.random.default_rng(3)
    x = np.concatenate([np.geomspace(1e-310, 3.0, 20_000), rng.uniform(-0.2, 0.2, 20_000),
                        [2.0 ** -7, 2.0 ** -3, 0.0, -0.0]])
    x = np.concatenate([x, -x])
    for value in x.tolist():
        got, want = kernels.expm1(value), math.expm1(value)
        assert abs(got - want) <= 2.0 * np.spacing(abs(want)) if want else got == 0.0, value


def _random_increments(seed: int, n: int):
    """(z, du, alpha d, beta, gamma): z anywhere within the bounds, increments from tiny to
    past a zero crossing, decay rates from 0 (beta = |gamma|) to large."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        beta = float(rng.choice([0.0, 1e-9, 0.0335, 0.5])) * float(rng.uniform(0.5, 2.0))
        gamma = float(rng.choice([-1.0, 1.0, 0.3, -0.6])) * beta
        alpha_d = float(rng.uniform(1e-8, 1e-6))
        bound = alpha_d / (beta + gamma) if beta + gamma > 0.0 else 100.0 * alpha_d
        z = float(rng.uniform(-1.0, 1.0)) * min(bound, 100.0 * alpha_d)
        du = float(rng.choice([-1.0, 1.0])) * 10.0 ** float(rng.uniform(-8.0, 2.5))
        yield z, du, alpha_d, beta, gamma


def _step(z, du, alpha_d, beta, gamma):
    c_towards, c_away = beta - gamma, beta + gamma
    with np.errstate(divide='ignore'):
        return kernels.bouc_wen_step(z, du, alpha_d, c_towards, c_away,
                                     np.float64(alpha_d) / c_towards,
                                     np.float64(alpha_d) / c_away)


def test_the_compiled_bouc_wen_step_is_the_float_path_within_a_few_ulp():
    """Crossings of zero inside the increment, decay rates of 0 and tiny ones included."""
    crossed = 0
    for z, du, alpha_d, beta, gamma in _random_increments(5, 20_000):
        want = hysteresis_update(z, du, alpha_d, beta, gamma)
        got = _step(z, du, alpha_d, beta, gamma)
        crossed += z * want < 0.0
        # the terms of the closed form are of the size of z, of alpha d |du| and the result
        scale = max(abs(z), abs(want), alpha_d * min(abs(du), 1.0 / max(beta, 1e-300)))
        assert abs(got - want) <= 8.0 * EPS * scale, (z, du, alpha_d, beta, gamma)
    assert crossed > 1000


def test_half_and_whole_increments_from_one_exponential_are_the_two_steps():
    for z, du, alpha_d, beta, gamma in _random_increments(7, 20_000):
        c_towards, c_away = beta - gamma, beta + gamma
        with np.errstate(divide='ignore'):
            yt, ya = np.float64(alpha_d) / c_towards, np.float64(alpha_d) / c_away
        half, whole = kernels.bouc_wen_half_and_whole(z, du, alpha_d, c_towards, c_away,
                                                      yt, ya)
        for got, want in ((half, _step(z, du / 2, alpha_d, beta, gamma)),
                          (whole, _step(z, du, alpha_d, beta, gamma))):
            scale = max(abs(z), abs(want), alpha_d * min(abs(du), 1.0 / max(beta, 1e-300)))
            assert abs(got - want) <= 8.0 * EPS * scale


@pytest.mark.parametrize('b', [4378.67, 2 * np.sqrt(3e5 * 2.17), 200.0])
def test_the_compiled_zoh_is_the_float_one_within_a_few_ulp(b):
    """Overdamped, critical and underdamped, over steps from 0.1 us to 50 ms. At critical
    damping q^2 = s^2 - k/m is a difference of equal numbers, whose last bits (a fused
    multiply-add or not) choose the branch: there the two agree to 1e-12."""
    from piezo_ros.core.model.discretize import zoh
    ulps = 1e-12 / EPS if b == 2 * np.sqrt(3e5 * 2.17) else 4.0
    for h in (1e-7, 3.3e-4, 1e-3, 0.05):
        for got, want in zip(kernels.zoh(2.17, b, 3e5, h), zoh(2.17, b, 3e5, h)):
            assert abs(got - want) <= ulps * EPS * abs(want) + 1e-300


@pytest.mark.parametrize('scale', [1e-3, 0.3, 3.0, 30.0])
def test_the_compiled_matrix_exponential_is_scipy_s(scale):
    from scipy.linalg import expm

    a = np.random.default_rng(int(scale * 10)).standard_normal((5, 5)) * scale
    want = expm(a)
    assert np.max(np.abs(kernels.expm(a) - want)) <= 1e-12 * np.max(np.abs(want))


def test_a_non_finite_matrix_is_refused():
    with pytest.raises(ValueError, match='not finite'):
        kernels.expm(np.array([[np.nan, 0.0], [0.0, 1.0]]))


def test_without_a_place_for_the_cache_the_kernels_compile_in_the_process():
    """An installed space that nobody may write to: numba finds no cache locator (as with
    NUMBA_CACHE_LOCATOR_CLASSES naming only the zip locator, for a package not in a zip);
    the trace is the same numbers, compiled there."""
    u = np.linspace(0.0, 100.0, 2001)
    params = StageParams(alpha=0.33, beta=0.04)
    want = simulate(u, 1e-4, params).displacement
    code = ('import sys, numpy as np; from piezo_ros.core import StageParams, simulate; '
            'u = np.linspace(0.0, 100.0, 2001); '
            'x = simulate(u, 1e-4, StageParams(alpha=0.33, beta=0.04)).displacement; '
            'sys.stdout.write(x.tobytes().hex())')
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES='ZipCacheLocator')
    proc = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert np.array_equal(np.frombuffer(bytes.fromhex(proc.stdout)), want)
