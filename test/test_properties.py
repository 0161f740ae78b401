"""Property-based tests of the core (hypothesis): bounded, finite, all-or-nothing validation."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import graph

from piezo_ros.core import BoucWen, PiezoStage, StageParams, hysteresis_update, simulate
from piezo_ros.core.model.params import ParameterError, check_finite_model
from piezo_ros.core.model.runner import StageRunner
from piezo_ros.nodes.stage import PiezoStageNode

finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def valid_params(draw) -> StageParams:
    beta = draw(st.floats(0.0, 1.0))
    return StageParams(m=draw(st.floats(1e-3, 1e3)), b=draw(st.floats(0.0, 1e5)),
                       k=draw(st.floats(1.0, 1e8)), d=draw(st.floats(1e-9, 1e-4)),
                       alpha=draw(st.floats(0.0, 2.0)), beta=beta,
                       gamma=draw(st.floats(-beta, beta)), f_ext=draw(st.floats(-10, 10)))


@settings(max_examples=150, deadline=None)
@example(StageParams(m=1.0, b=0.0, k=1.0, d=2.3345530155306175e-05, alpha=1.0, beta=5e-324,
                     gamma=0.0), [1.5], 5e-05)  # a denormal beta once broke the bound
@example(StageParams(m=1.0, b=0.0, k=1.0, d=1e-09, alpha=1.0, beta=2.225073858507e-311,
                     gamma=0.0), [2e-05], 5e-05)  # beta times du deep in the denormals
@given(valid_params(), st.lists(st.floats(-200.0, 200.0), min_size=1, max_size=300),
       st.sampled_from([5e-5, 1e-3, 1e-2, 0.5]))
def test_bounded_and_finite_for_any_valid_parameters_and_path(p, path, dt):
    res = simulate(path, dt, p)
    # |z| <= alpha d / (beta + gamma), and never more than alpha d times the voltage travelled
    travel = float(np.sum(np.abs(np.diff(np.concatenate([[0.0], path])))))
    bound = min(p.hysteresis_bound, p.alpha * p.d * travel)
    assert np.all(np.abs(res.hysteresis) <= bound * (1 + 1e-9) + 1e-30)
    for array in (res.displacement, res.velocity, res.hysteresis):
        assert np.all(np.isfinite(array))


@settings(max_examples=150, deadline=None)
@example(StageParams(m=1.0, b=0.0, k=1.0, d=5.055578474028388e-06, alpha=1.0,
                     beta=2.2250738585e-313, gamma=2.2250738585e-313), [15.0], 0.0)  # c q = 0 inf
@example(StageParams(m=1.0, b=0.0, k=1.0, d=9.17686588718921e-05, alpha=1e-09,
                     beta=0.5024023409752528, gamma=-0.5024023409752527), [0.0], -14.0)
@example(StageParams(m=1.0, b=0.0, k=1.0, d=1e-09, alpha=1.0, beta=5e-324, gamma=0.0),
         [-40.0, -42.0], -41.5)  # a crossing at a denormal rate: log1p(c q) / c is 2, not 1.5
@given(valid_params(), st.lists(st.sampled_from([-40.0, 0.0, 15.0, 15.0, 80.0, 150.0]) | st.floats(
    -200.0, 200.0), min_size=1, max_size=200), st.floats(-200.0, 200.0))
def test_the_trace_s_hysteresis_is_the_scalar_update_step_by_step(p, path, u0):
    """Segments, zero crossings inside them and holds (repeated values), from any start: the
    whole-trace path against the per-increment closed form."""
    z0 = -0.5 * p.hysteresis_bound if np.isfinite(p.hysteresis_bound) else 0.0
    got = BoucWen([p.alpha * p.d], [p.beta], [p.gamma]).path(
        np.array(path).reshape(-1, 1), u0, z0)[:, 0]
    z, before, want = z0, u0, []
    for value in path:
        z = hysteresis_update(z, value - before, p.alpha * p.d, p.beta, p.gamma)
        before = value
        want.append(z)
    # to round-off of the largest z on the way, the start included: a segment relaxing from
    # z0 far beyond its asymptote (alpha = 1e-9 with beta + gamma = 1e-16: z0 = -413 m, z
    # -3.2e-4 m 14 V on) keeps about 1e-16 of z0
    peak = max(np.max(np.abs(want)), abs(z0), 1e-30)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * peak)


PHYSICAL = ['m', 'b', 'k', 'd', 'alpha', 'beta', 'gamma', 'f_ext']
wild = st.one_of(st.floats(), st.floats(-1e308, 1e308), st.floats(-1e-300, 1e-300),
                 st.floats(1e-3, 1e4),
                 st.integers(-5, 5), st.text(max_size=3),
                 st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=3))


@pytest.fixture(scope='module')
def stage_service():
    """One sim-time stage node and a parameter client, over DDS, for many examples."""
    with graph() as g:
        stage = g.add(PiezoStageNode(context=g.context, parameter_overrides=[
            Parameter('use_sim_time', value=True)]))
        probe = g.add(Node('param_probe', context=g.context))
        client = AsyncParameterClient(probe, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=10.0)
        yield g, stage, client


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(st.sampled_from(PHYSICAL + ['voltage_min', 'voltage_max', 'rate_hz']),
                       wild, min_size=1, max_size=4))
def test_parameter_requests_are_applied_whole_or_not_at_all_and_keep_the_model_finite(
        stage_service, changes):
    """Through the node's parameter service: a request either changes every parameter it
    names or none, and whatever is accepted keeps the model finite for any voltage."""
    g, stage, client = stage_service
    before = {n: stage.get_parameter(n).value for n in changes}
    params_before = stage.runner.stage.params
    try:
        request = [Parameter(n, value=v) for n, v in changes.items()]
    except (TypeError, ValueError):
        event('rclpy refuses to build it')
        return  # rclpy itself refuses to build such a value
    results = g.wait_future(client.set_parameters(request)).results
    outcomes = {r.successful for r in results}
    event(f'accepted: {outcomes}')
    assert len(outcomes) == 1  # all or nothing
    if outcomes == {False}:
        assert {n: stage.get_parameter(n).value for n in changes} == before
        assert stage.runner.stage.params == params_before
        return
    assert _stays_finite(stage.runner.stage.params, stage.commands.voltage_min.item(),
                         stage.commands.voltage_max.item())


def _stays_finite(params: StageParams, voltage_min: float, voltage_max: float) -> bool:
    """The limits' extremes one after another, with an hour's catch-up between: finite?"""
    runner = StageRunner(PiezoStage(params), 1_000_000)
    runner.start(0)
    for k, u in enumerate((voltage_max, voltage_min, voltage_max)):
        runner.command(k * 7_000_000, np.array([u]))
        runner.advance_to((k + 1) * 7_000_000)
        runner.advance_to((k + 1) * 7_000_000 + 3600 * 10**9 * (k == 1))
    s = runner.stage
    return bool(np.all(np.isfinite(np.concatenate([s.x, s.v, s.z]))))


# a set the coefficients' checks alone let through: m at the smallest normal, b denormal, so
# a pole of 3e151 rad/s moved a travel of 1e297 m at a speed beyond the doubles
OSCILLATOR_BEYOND_DOUBLES = dict(m=1.1125369292536007e-308, b=5e-324, k=1e-05, d=1.9,
                                 alpha=1.1631807942573133e-224, beta=3.584043283242982e+298,
                                 gamma=0.0, f_ext=5.101513824139033e+292)
positive = st.one_of(st.floats(1e-310, 1e-290), st.floats(1e-6, 1e6), st.floats(1e290, 1e308),
                     st.sampled_from([5e-324, 1.1125369292536007e-308]))


@settings(max_examples=400, deadline=None)
@given(m=positive, b=st.one_of(st.just(0.0), positive), k=positive, d=positive,
       alpha=st.one_of(st.just(0.0), positive), beta=positive, f_ext=st.floats(-1e308, 1e308),
       limits=st.tuples(st.floats(-1e19, 0.0), st.floats(1e-3, 1e19)))
@example(**{n: v for n, v in OSCILLATOR_BEYOND_DOUBLES.items() if n != 'gamma'},
         limits=(774.3925330990089, 1.2549657429984141e+19))
def test_what_the_finiteness_check_accepts_stays_finite(m, b, k, d, alpha, beta, f_ext,
                                                        limits):
    """Every parameter set check_finite_model lets through keeps the state finite at the
    voltage limits' extremes and over an hour's catch-up."""
    try:
        params = StageParams(m=m, b=b, k=k, d=d, alpha=alpha, beta=beta, gamma=0.0,
                             f_ext=f_ext)
        check_finite_model((params,), ['piezo'], [limits[0]], [limits[1]], 1e-3)
    except ParameterError:
        event('refused')
        return
    event('accepted')
    assert _stays_finite(params, *limits)


def test_an_oscillator_beyond_the_doubles_is_refused():
    params = StageParams(**OSCILLATOR_BEYOND_DOUBLES)
    assert not _stays_finite(params, 774.3925330990089, 1.2549657429984141e+19)
    with pytest.raises(ParameterError, match='the largest speed'):
        check_finite_model((params,), ['piezo'], [774.3925330990089],
                           [1.2549657429984141e+19], 1e-3)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 50_000_000), st.floats(-30.0, 150.0)), max_size=40),
       st.lists(st.integers(0, 50_000_000), max_size=60),
       st.sampled_from([100_000, 1_000_000, 3_333_333]))
def test_the_tick_schedule_never_changes_the_result(commands, ticks, period_ns):
    """However late or irregular the ticks, the state at a grid point is the one of a single
    catch-up, to round-off (z and u exactly): commands act at their own instants, never at
    the ticks'."""
    commands.sort()
    ticks.sort()
    end = 50_000_000 - 50_000_000 % period_ns
    ticked, once = (StageRunner(PiezoStage(dt=period_ns * 1e-9), period_ns) for _ in range(2))
    ticked.start(0)
    once.start(0)
    pending = list(commands)
    for tick in ticks + [end]:
        while pending and pending[0][0] <= tick:  # received before the tick that passes them
            ticked.command(*pending.pop(0))
        ticked.advance_to(tick)
    for t_ns, u in commands:
        once.command(t_ns, u)
    once.advance_to(end)
    assert ticked.t_ns == once.t_ns == end
    a, b = ticked.stage.state, once.stage.state
    assert (a.u, a.z) == (b.u, b.z)
    stroke = StageParams().d * 150.0  # round-off against the full stroke [m], its rate [m/s]
    assert abs(a.x - b.x) <= 1e-12 * stroke and abs(a.v - b.v) <= 1e-12 * stroke * 2000.0
