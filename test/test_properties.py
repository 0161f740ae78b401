"""Property-based tests of the core (hypothesis): bounded, finite, all-or-nothing validation."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from piezo_ros.core import ParameterError, PiezoStage, StageParams, simulate
from piezo_ros.core.model.runner import StageRunner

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


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(['m', 'b', 'k', 'd', 'alpha', 'beta', 'gamma', 'f_ext']),
                       st.one_of(st.floats(), st.integers(-5, 5), st.text(max_size=3),
                                 st.none()), min_size=1))
def test_invalid_parameters_are_rejected_whole(changes):
    stage = PiezoStage()
    before = (stage.params, stage.state)
    try:
        params = stage.params[0].with_values(**changes)
    except ParameterError:
        assert (stage.params, stage.state) == before  # nothing half-applied
        return
    for name, value in params.as_dict().items():
        assert math.isfinite(value), name
    assert params.m > 0 and params.k > 0 and params.d > 0 and params.b >= 0
    assert params.alpha >= 0 and params.beta >= abs(params.gamma)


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
