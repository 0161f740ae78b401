"""The stage model against an independent scipy reference and closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from reference import reference_held, reference_hysteresis
from waves import paper_triangle

from piezo_ros.core import ParameterError, PiezoStage, StageParams, StageState, simulate
from piezo_ros.core.model.discretize import zoh


@pytest.mark.parametrize('amplitude', [80.0, 90.0, 100.0])
@pytest.mark.parametrize('dt', [1e-2, 1e-3, 1e-4])
def test_paper_triangle_matches_reference(amplitude, dt):
    u = paper_triangle(amplitude, dt)
    ref = reference_held(u, dt)
    got = simulate(u, dt).displacement
    peak = np.max(np.abs(ref))
    assert 50e-6 < peak < 100e-6  # tens of micrometres, as in the paper's figures
    assert np.max(np.abs(got - ref)) <= 1e-6 * peak


def test_held_step_is_exact():
    """A step to 50 V held for 0.3 s against the closed-form overdamped step response."""
    p, dt, n = StageParams(), 1e-3, 300
    res = simulate(np.full(n, 50.0), dt)
    z = reference_hysteresis(np.array([50.0]), p)[0]
    assert res.hysteresis[0] == pytest.approx(z, rel=1e-10)
    # x(t) = x_ss (1 - (l2 e^{l1 t} - l1 e^{l2 t}) / (l2 - l1)) with the poles l1, l2
    l1, l2 = np.roots([p.m, p.b, p.k])
    x_ss = p.d * 50.0 - z
    t = res.time
    expected = x_ss * (1.0 - (l2 * np.exp(l1 * t) - l1 * np.exp(l2 * t)) / (l2 - l1))
    np.testing.assert_allclose(res.displacement, expected, rtol=0, atol=1e-12 * x_ss)
    # one step of 0.3 s lands where 300 steps of 1 ms do
    big = PiezoStage(dt=n * dt)
    big.step(50.0)
    final = PiezoStage(dt=dt)
    for _ in range(n):
        final.step(50.0)
    assert big.x == pytest.approx(final.x, rel=1e-12)


def test_rates_agree_at_shared_instants():
    rng = np.random.default_rng(1)
    coarse = rng.uniform(-20.0, 120.0, size=60)  # changes only every 10 ms
    results = {}
    for factor in (1, 10, 100):
        dt = 1e-2 / factor
        results[factor] = simulate(np.repeat(coarse, factor), dt).displacement[::factor]
    scale = np.max(np.abs(results[1]))
    for factor in (10, 100):
        assert np.max(np.abs(results[factor] - results[1])) <= 1e-12 * scale


def test_per_step_api_equals_offline_to_round_off():
    u = paper_triangle(100.0, 1e-3)
    offline = simulate(u, 1e-3)
    stage = PiezoStage(dt=1e-3)
    xs, zs = [], []
    for value in u:
        stage.apply(value)
        xs.append(stage.x[0])
        zs.append(stage.z[0])
        stage.advance()
    peak_x, peak_z = np.max(np.abs(xs)), np.max(np.abs(zs))
    np.testing.assert_allclose(offline.displacement, xs, rtol=0, atol=1e-12 * peak_x)
    np.testing.assert_allclose(offline.hysteresis, zs, rtol=0, atol=1e-12 * peak_z)


def test_trace_of_a_fast_changing_input_equals_per_step():
    """Noise reverses at almost every sample: the trace takes its per-sample path."""
    u = np.random.default_rng(3).uniform(-20.0, 120.0, 500)
    offline = simulate(u, 1e-3)
    stage = PiezoStage(dt=1e-3)
    xs = []
    for value in u:
        stage.apply(value)
        xs.append(stage.x[0])
        stage.advance()
    np.testing.assert_allclose(offline.displacement, xs, rtol=0,
                               atol=1e-12 * np.max(np.abs(xs)))


def test_loop_does_not_return_to_origin_and_lags():
    """The paper's observations: an offset at 0 V after a cycle, the peak lagging the input's."""
    dt = 1e-4
    u = paper_triangle(80.0, dt, cycles=2)
    res = simulate(u, dt)
    one_cycle = int(round(1.0 / dt))
    assert res.displacement[one_cycle] > 0.05 * res.displacement.max()
    lag = (np.argmax(res.displacement[:one_cycle]) - np.argmax(u[:one_cycle])) * dt
    assert 0.0 < lag < 0.1


def test_initial_state_and_negative_voltages():
    u = -paper_triangle(30.0, 1e-3)
    p = StageParams()
    start = StageState(x=1e-6, v=0.0, z=2e-7, u=0.0)
    res = simulate(u, 1e-3, p, start)
    z_ref = reference_hysteresis(u, p, z0=2e-7)
    np.testing.assert_allclose(res.hysteresis, z_ref, rtol=0, atol=1e-9 * np.max(np.abs(z_ref)))
    assert res.displacement[0] == 1e-6
    assert res.displacement.min() < 0.0


def test_parameter_changes_keep_state():
    stage = PiezoStage(dt=1e-3)
    for _ in range(50):
        stage.step(60.0)
    before = stage.state
    stage.configure(params=stage.params[0].with_values(k=6e5), dt=5e-4)
    assert stage.state == before
    assert stage.dt == 5e-4 and stage.params[0].k == 6e5


@pytest.mark.parametrize('bad', [
    {'m': 0.0}, {'k': -1.0}, {'d': 0.0}, {'b': -1e-3}, {'alpha': -0.1},
    {'beta': 0.01, 'gamma': 0.02}, {'m': math.nan}, {'gamma': math.inf}, {'m': 'heavy'},
])
def test_invalid_parameters_rejected(bad):
    with pytest.raises(ParameterError):
        StageParams().with_values(**bad)


def test_simulate_rejects_bad_input():
    with pytest.raises(ParameterError, match='non-finite'):
        simulate([0.0, math.nan], 1e-3)
    with pytest.raises(ParameterError, match='dt'):
        simulate([0.0], 0.0)


@pytest.mark.parametrize('joints', [1, 3])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, 'one'])
@pytest.mark.filterwarnings('error')
def test_a_non_finite_voltage_is_refused_and_the_state_kept(joints, bad):
    """One NaN applied would make x NaN for good; finite but absurd voltages stay the
    model's (linear in u), without an overflow on the way."""
    stage = PiezoStage([StageParams(alpha=0.3 + 0.05 * j) for j in range(joints)], 1e-3)
    for u in (40.0, 80.0, 60.0):
        stage.step(u)
    kept = stage.state
    u = np.linspace(50.0, 70.0, joints)
    if bad == 'one':  # a single bad joint among finite ones
        u[-1] = math.nan
    else:
        u[:] = bad
    for call in (stage.apply, stage.step):
        for value in ([u[0]] if joints == 1 else []) + [u, u.tolist()]:
            with pytest.raises(ParameterError, match='voltages must be finite'):
                call(value)
            assert stage.state == kept
    stage.apply(np.full(joints, 1.7e308))  # several at once: no overflow in the check
    assert np.all(np.isfinite(stage.z))


def test_a_step_count_or_duration_that_is_no_time_is_refused_and_the_state_kept():
    """NaN and negative durations, negative or fractional step counts did nothing without a
    word; an infinite duration is no time to advance by either."""
    stage = PiezoStage(StageParams(), 1e-3)
    stage.step(80.0)
    kept = stage.state
    for bad in (math.nan, -1e-3, math.inf, -math.inf):
        with pytest.raises(ParameterError, match='duration_s must be a finite number'):
            stage.advance_by(bad)
    for bad in (-1, 2.5, 2.0):
        with pytest.raises(ParameterError, match='steps must be a whole number'):
            stage.advance(bad)
    stage.advance(0)
    stage.advance_by(0.0)
    assert stage.state == kept
    stage.advance(np.int64(3))
    twin = PiezoStage(StageParams(), 1e-3)
    twin.step(80.0)
    twin.advance_by(3e-3)
    assert np.allclose(stage.x, twin.x, rtol=1e-12, atol=0.0)


@pytest.mark.parametrize('b', [4378.67, 2 * (3e5 * 2.17) ** 0.5, 300.0, 0.0])  # over .. undamped
@pytest.mark.parametrize('dt', [5e-5, 1e-3, 1e-2, 3.0])
def test_closed_form_discretisation_equals_matrix_exponential(b, dt):
    from scipy.linalg import expm

    from piezo_ros.core.model.discretize import zoh
    m, k = 2.17, 3e5
    e = expm(np.array([[0.0, 1.0, 0.0], [-k / m, -b / m, 1.0 / m], [0.0, 0.0, 0.0]]) * dt)
    want = [e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2]]
    typical = [zoh(m, b, k, h) for h in (1e-4, 1e-3, 1e-2)]
    for i, value in enumerate(zoh(m, b, k, dt)):
        scale = max(abs(z[i]) for z in typical)
        assert value == pytest.approx(want[i], rel=1e-9, abs=1e-11 * scale)


@pytest.mark.parametrize('joints', [1, 3])
def test_the_offline_linear_stage_is_the_exact_recurrence_to_round_off(joints):
    """x and v over 2 s at 10 kHz against the same recurrence in long double, driven by the
    trace's own z. x within 1e-14 of its peak: as close as stepping in double (2e-15; a
    2nd-order filter per sample drifted to 3-5e-14). v's terms cancel to a peak 50x smaller
    than theirs: stepping in double is 5e-14 off, so v is held to 2e-13."""
    dt = 1e-4
    params = [StageParams(k=3.0e5 - 4e4 * j, b=4378.67 + 800.0 * j) for j in range(joints)]
    u = np.stack([paper_triangle(100.0 - 10.0 * j, dt, cycles=2) for j in range(joints)], 1)
    res = simulate(u, dt, params)
    for j, p in enumerate(params):
        c = [np.longdouble(a) for a in zoh(p.m, p.b, p.k, dt)]
        force = np.longdouble(p.k) * (np.longdouble(p.d) * u[:, j].astype(np.longdouble)
                                      - res.hysteresis[:, j].astype(np.longdouble))
        x = v = np.longdouble(0.0)
        xs, vs = [], []
        for f in force:
            xs.append(x)
            vs.append(v)
            x, v = c[0] * x + c[1] * v + c[4] * f, c[2] * x + c[3] * v + c[5] * f
        xs, vs = np.array(xs), np.array(vs)
        assert np.max(np.abs(res.displacement[:, j] - xs)) <= 1e-14 * np.max(np.abs(xs))
        assert np.max(np.abs(res.velocity[:, j] - vs)) <= 2e-13 * np.max(np.abs(vs))
