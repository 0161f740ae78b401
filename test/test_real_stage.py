"""The models a real stage needs (creep, a quadratic input term, Prandtl-Ishlinskii stops,
a sensor offset): each against an independent reference, exact across step lengths, the
Prandtl-Ishlinskii inverse, and their identification on synthetic and real recordings."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from piezo_ros.core import PiezoStage, StageParams, replay
from piezo_ros.core.identify.data import read_csv
from piezo_ros.core.identify.fit import Record
from piezo_ros.core.identify.models import (BETA_V, STOPS, fit_candidate, held_back_rms,
                                            identify)
from piezo_ros.core.identify.simulate import Sampled, displacement
from piezo_ros.core.model.hysteresis import PrandtlIshlinskii, pi_inverse
from piezo_ros.core.model.params import ParameterError, joint_params
from piezo_ros.core.model.runner import Applied
from piezo_ros.core.model.stage import StageState, simulate
from reference import reference_held_model, reference_model

REPO = Path(__file__).resolve().parents[1]
TABLE = StageParams()
FAST = TABLE.b / TABLE.m  # b/m, which the real-stage fits hold at Table 1's
# parameters none of which is a default, so that a path ignoring one fails
CREEPING = StageParams(b=4000.0, k=3.1e5, d=1.05e-6, alpha=0.33, beta=0.03, gamma=0.012,
                       f_ext=0.4, d_quadratic=2.0e-10, sensor_offset=-1.3e-6,
                       creep_gains=(3.0e-8, 6.0e-8), creep_time_constants_s=(0.04, 0.9))
PLAYS = StageParams(b=4000.0, k=3.1e5, d=1.0e-6, d_quadratic=-1.5e-10, sensor_offset=2.0e-7,
                    creep_gains=(5.0e-8,), creep_time_constants_s=(0.3,),
                    hysteresis='prandtl_ishlinskii', pi_thresholds=(4.0, 15.0, 33.0, 60.0),
                    pi_weights=(1.0e-7, 2.0e-7, 5.0e-8, 1.2e-7))
MODELS = {'creeping Bouc-Wen': CREEPING, 'Prandtl-Ishlinskii': PLAYS}


def knots(seed: int = 3):
    """A continuous drive, linear between knots: reversals big and small, both signs."""
    rng = np.random.default_rng(seed)  # knots on the samples' grid, as a recorder sees them
    t = np.concatenate([[0.0], np.cumsum(rng.integers(50, 250, 14))]) * 1e-3
    u = np.concatenate([[0.0], rng.uniform(-40.0, 110.0, 14)])
    return t, u


@pytest.mark.parametrize('name', MODELS)
@pytest.mark.parametrize('rate_hz', [1000.0, 5000.0])
def test_each_model_equals_its_ode_by_radau(name, rate_hz):
    """The linear-hold simulator that identification runs against one ODE of the whole
    model (stops by their definition), Radau. Within a step the simulator takes z as the
    parabola through its ends and middle: exact to (c du)^3 for Bouc-Wen, while a stop that
    saturates inside a step bends z there (an error shrinking as dt^1.5)."""
    p = MODELS[name]
    tk, uk = knots()
    t = np.arange(0.0, tk[-1], 1.0 / rate_hz)
    u = np.interp(t, tk, uk)
    want = reference_model(tk, uk, t, p)
    got = displacement(p, Sampled(u, 1.0 / rate_hz, 'linear'))
    limit = 3e-8 * (1000.0 / rate_hz) ** 2 if p.hysteresis == 'bouc_wen' else \
        4e-6 * (1000.0 / rate_hz) ** 1.5
    assert np.max(np.abs(got - want)) <= limit * np.ptp(want)


@pytest.mark.parametrize('name', MODELS)
def test_the_stage_steps_each_model_as_its_held_ode(name):
    """The stage's tick (apply, advance) against the same ODE with each sample held: the
    stops, the creep, the quadratic term and the offset on the measured position."""
    p = MODELS[name]
    dt = 1e-3
    tk, uk = knots(5)
    u = np.interp(np.arange(0.0, 1.5, dt), tk, uk)
    want = reference_held_model(u, dt, p)
    stage = PiezoStage(p, dt)
    got = []
    for value in u:
        stage.apply(value)
        got.append(stage.position[0])
        stage.advance()
    assert np.max(np.abs(np.array(got) - want)) <= 1e-6 * np.ptp(want)
    trace = simulate(u, dt, p).displacement
    assert np.max(np.abs(trace - np.array(got))) <= 1e-12 * np.ptp(want)


@pytest.mark.parametrize('name', MODELS)
def test_one_joint_steps_on_floats_as_that_joint_among_two(name):
    """A one-joint stage runs on floats (its stops too), two joints on arrays: the same
    positions and states to round-off, through apply, advance, advance_by and step."""
    p = MODELS[name]
    one, two = PiezoStage(p, 1e-4), PiezoStage([p, p.with_values(d=2.0e-6)], 1e-4)
    tk, uk = knots(7)
    for k, value in enumerate(np.interp(np.arange(0.0, 1.2, 1e-3), tk, uk)):
        if k % 3 == 0:
            one.step(value)
            two.step(np.array([value, 0.0]))
        else:
            one.apply(value)
            two.apply(np.array([value, 0.0]))
            one.advance_by(3.7e-4)
            two.advance_by(3.7e-4)
        assert one.position[0] == pytest.approx(two.position[0], rel=1e-12, abs=1e-18), k
        assert np.allclose(one.z[0], two.z[0], rtol=1e-12, atol=1e-18), k


@pytest.mark.parametrize('name', MODELS)
def test_one_long_step_equals_many_short_ones(name):
    """advance(n), advance_by(n dt) and n single steps: the same state, to round-off."""
    p = MODELS[name]
    stages = [PiezoStage(p, 1e-4) for _ in range(3)]
    for s in stages:
        s.apply(70.0)
    stages[0].advance(250)
    stages[1].advance_by(0.025)
    for _ in range(250):
        stages[2].advance()
    scale = np.abs(stages[2].position).max()
    for s in stages[:2]:
        assert abs(s.position[0] - stages[2].position[0]) <= 1e-12 * scale
        assert abs(s.rate[0] - stages[2].rate[0]) <= 1e-9 * abs(stages[2].rate[0]) + 1e-15


def test_the_sensor_offset_moves_the_reading_not_the_stage():
    """f_ext pushes the stage (a transient from rest); the sensor offset shifts the reading
    from the first tick on, and the stage's own x stays that of no offset."""
    offset = StageParams(sensor_offset=2e-6)
    force = StageParams(f_ext=StageParams().k * 2e-6)
    a, b, plain = PiezoStage(offset), PiezoStage(force), PiezoStage()
    for s in (a, b, plain):
        s.step(0.0)
    assert a.position[0] == pytest.approx(2e-6, rel=1e-12)
    assert a.x[0] == plain.x[0] == 0.0
    assert 0.0 < b.position[0] < 1e-6  # still on its way


def test_the_paper_s_model_is_unchanged_by_the_extensions():
    """Every new parameter at its default: the numbers of today's stage, bit for bit on
    the same path, and no numba where a node ticks."""
    u = 80.0 * np.abs(np.sin(np.arange(500) * 0.01))
    p = StageParams(creep_gains=(), d_quadratic=0.0, sensor_offset=0.0)
    assert p.classical and p == StageParams()
    one, two = PiezoStage(), PiezoStage(p)
    assert [one.step(v)[0] for v in u] == [two.step(v)[0] for v in u]
    assert one.position is one.x


def test_a_stage_of_plays_and_creep_refuses_what_it_cannot_be():
    with pytest.raises(ParameterError, match='increasing'):
        StageParams(hysteresis='prandtl_ishlinskii', pi_thresholds=(5.0, 3.0),
                    pi_weights=(1e-8, 1e-8))
    with pytest.raises(ParameterError, match='>= 0'):
        StageParams(hysteresis='prandtl_ishlinskii', pi_thresholds=(5.0,), pi_weights=(-1e-8,))
    with pytest.raises(ParameterError, match='d or less'):
        StageParams(hysteresis='prandtl_ishlinskii', pi_thresholds=(5.0,), pi_weights=(2e-6,))
    with pytest.raises(ParameterError, match='1 creep_gains for 2'):
        StageParams(creep_gains=(1e-8,), creep_time_constants_s=(0.1, 1.0))
    with pytest.raises(ParameterError, match='> 0'):
        StageParams(creep_gains=(1e-8,), creep_time_constants_s=(0.0,))
    with pytest.raises(ParameterError, match='finite'):
        StageParams(creep_gains=(float('nan'),), creep_time_constants_s=(1.0,))
    with pytest.raises(ParameterError, match="need hysteresis 'prandtl_ishlinskii'"):
        StageParams(pi_thresholds=(1.0,), pi_weights=(1e-8,))
    with pytest.raises(ParameterError, match='hysteresis must be one of'):
        StageParams(hysteresis='preisach')


def test_element_lists_are_shared_or_given_joint_by_joint():
    joints = joint_params({'creep_time_constants_s': [0.1, 2.0],
                           'creep_gains': [1e-8, 2e-8, 3e-8, 4e-8]}, ['x', 'y'])
    assert [j.creep_gains for j in joints] == [(1e-8, 2e-8), (3e-8, 4e-8)]
    shared = joint_params({'creep_time_constants_s': [0.1, 2.0],
                           'creep_gains': [1e-8, 2e-8]}, ['x', 'y', 'z'])
    assert {j.creep_gains for j in shared} == {(1e-8, 2e-8)}
    with pytest.raises(ParameterError, match='3 values for 2 element'):
        joint_params({'creep_time_constants_s': [0.1, 2.0], 'creep_gains': [1e-8] * 3},
                     ['x', 'y'])


def test_a_replay_of_an_extended_model_equals_the_stage():
    """applied_commands replayed on a creeping Prandtl-Ishlinskii stage of two joints: what
    the stage published, to round-off."""
    dt_ns = 1_000_000
    two = (PLAYS, StageParams(**{**PLAYS.as_dict(), 'pi_weights': (2e-7, 1e-7, 1e-7, 5e-8),
                                 'sensor_offset': -4e-7}))
    stage = PiezoStage(two, dt_ns * 1e-9)
    rng = np.random.default_rng(8)
    events, published, times = [Applied(0, np.zeros(2), rest=True)], [], []
    for i in range(300):
        if i % 7 == 0:
            u = rng.uniform(-20.0, 100.0, 2)
            stage.apply(u)
            events.append(Applied(i * dt_ns, u.copy()))
        times.append((i + 1) * dt_ns)
        stage.advance()
        published.append(stage.position.copy())
    got = replay(two, events, np.array(times))
    assert np.max(np.abs(got.displacement - np.array(published))) <= 1e-12 * np.ptp(published)


# --- Prandtl-Ishlinskii: the inverse ---------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.5, 60.0), min_size=1, max_size=6, unique=True),
       st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6), st.integers(0, 2 ** 31))
def test_the_analytic_inverse_undoes_the_operator_to_round_off(thresholds, shares, seed):
    """forward(inverse(y)) = y along a random path of the output, to 1e-12 of its range."""
    r = np.sort(np.array(thresholds))
    d = 1e-6
    w = np.array(shares[:r.size]) * (0.9 * d / r.size)
    s, d_inv, w_inv = pi_inverse(r, w, d)
    forward, inverse = PrandtlIshlinskii(r, w[None]), PrandtlIshlinskii(s, w_inv[None])
    y = np.cumsum(np.random.default_rng(seed).normal(0.0, 3e-6, 400))
    e_inv, e_fwd, y_before, u_before, worst = inverse.rest(), forward.rest(), 0.0, 0.0, 0.0
    for target in y:
        e_inv = inverse.update(e_inv, np.array([target - y_before]))
        u = d_inv * target - inverse.output(e_inv)[0]
        e_fwd = forward.update(e_fwd, np.array([u - u_before]))
        worst = max(worst, abs(d * u - forward.output(e_fwd)[0] - target))
        y_before, u_before = target, u
    assert worst <= 1e-12 * max(np.ptp(y), 1e-9)


def test_an_operator_flat_after_a_reversal_has_no_inverse():
    with pytest.raises(ParameterError, match='no inverse'):
        pi_inverse([5.0, 10.0], [5e-7, 5e-7], 1e-6)


# --- identification ------------------------------------------------------------------

def recording(p: StageParams, seconds: float = 3.2, rate_hz: float = 10_000.0,
              noise_m: float = 5e-9, seed: int = 1) -> Record:
    """What a data recorder would export of the stage p on a bipolar 1 Hz sine of growing
    amplitude after a rest: 10 kHz, 5 nm of white noise."""
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    u = np.where(t < 0.2, 0.0, 120.0 * np.sin(2 * np.pi * (t - 0.2)) * np.minimum(1.0, t / 1.5))
    x = displacement(p, Sampled(u, 1.0 / rate_hz)) \
        + noise_m * np.random.default_rng(seed).standard_normal(t.size)
    return Record('synthetic', Sampled(u, 1.0 / rate_hz), x, t, u)


def grid_thresholds(record: Record) -> tuple[float, ...]:
    """The stops' thresholds the fit spreads over the record's voltage span."""
    span = np.ptp(record.voltage)
    return tuple(span / 2.0 * (np.arange(1, STOPS + 1) / (STOPS + 1)) ** 2)


@pytest.mark.parametrize('model', ['bouc_wen', 'bouc_wen_creep'])
def test_a_bouc_wen_model_is_identified_to_half_a_percent(model):
    """Data of parameters not the defaults (b/m as the fits hold it), 10 kHz, 5 nm noise:
    every identifiable parameter within 0.5 %."""
    b = 5100.0
    truth = StageParams(m=TABLE.m, b=TABLE.m * FAST, k=TABLE.m * FAST * 90.0, d=1.2e-6,
                        alpha=0.42, beta=0.021, gamma=0.008, sensor_offset=-1.1e-6,
                        **({'d_quadratic': 3e-10, 'creep_gains': (8e-8, 1.5e-7),
                            'creep_time_constants_s': (0.05, 0.8)} if model != 'bouc_wen'
                           else {}))
    assert b  # b/m is the fits' own: b follows from the mass
    result = fit_candidate([recording(truth)], model)
    p = result.params
    names = ['d', 'alpha', 'beta', 'gamma']
    for name in names:
        assert getattr(p, name) == pytest.approx(getattr(truth, name), rel=0.005), name
    assert p.sensor_offset == pytest.approx(truth.sensor_offset, abs=5e-10)
    if model != 'bouc_wen':
        assert p.d_quadratic == pytest.approx(truth.d_quadratic, rel=0.005)
        assert p.creep_gains == pytest.approx(truth.creep_gains, rel=0.005)
        assert p.creep_time_constants_s == pytest.approx(truth.creep_time_constants_s,
                                                         rel=0.005)


def test_creep_elements_come_out_by_time_constant_whichever_order_the_search_took():
    """The creep elements are interchangeable: a search that found them the other way
    round (started so) writes the same model, elements by time constant, each with its
    own gain."""
    truth = StageParams(m=TABLE.m, b=TABLE.m * FAST, k=TABLE.m * FAST * 90.0, d=1.2e-6,
                        alpha=0.42, beta=0.021, gamma=0.008, creep_gains=(8e-8, 1.5e-7),
                        creep_time_constants_s=(0.05, 0.8))
    swapped = np.array([math.log(0.021), 0.008 / 0.021, math.log(90.0),
                        math.log(0.8), math.log(0.05)])
    p = fit_candidate([recording(truth)], 'bouc_wen_creep', start=swapped).params
    assert p.creep_time_constants_s == pytest.approx((0.05, 0.8), rel=0.005)
    assert p.creep_gains == pytest.approx((8e-8, 1.5e-7), rel=0.005)


def test_a_prandtl_ishlinskii_model_is_identified_to_half_a_percent():
    """Weights on the fit's own thresholds, creep and a quadratic term: each within 0.5 %."""
    probe = recording(StageParams())
    r = grid_thresholds(probe)
    weights = tuple(np.where(np.arange(STOPS) % 3 == 0, 0.0,
                             np.linspace(2e-8, 6e-8, STOPS)))
    keep = [i for i, w in enumerate(weights) if w > 0.0]
    truth = StageParams(m=TABLE.m, b=TABLE.m * FAST, k=TABLE.m * FAST * 120.0, d=1.3e-6,
                        d_quadratic=-2e-10, sensor_offset=5e-7, creep_gains=(1e-7,),
                        creep_time_constants_s=(0.3,), hysteresis='prandtl_ishlinskii',
                        pi_thresholds=tuple(r[i] for i in keep),
                        pi_weights=tuple(weights[i] for i in keep))
    result = fit_candidate([recording(truth)], 'prandtl_ishlinskii', creep=1)
    p = result.params
    on_grid = np.zeros(STOPS)  # the fitted weights by threshold, 0 where a stop was left out
    on_grid[[int(np.argmin(np.abs(np.array(r) - t))) for t in p.pi_thresholds]] = p.pi_weights
    assert set(p.pi_thresholds) <= set(r)
    assert on_grid[keep] == pytest.approx(np.array(weights)[keep], rel=0.005)
    assert np.max(np.delete(on_grid, keep)) <= 0.005 * max(weights)
    assert p.d == pytest.approx(truth.d, rel=0.005)
    assert p.creep_time_constants_s == pytest.approx(truth.creep_time_constants_s, rel=0.005)


def test_auto_keeps_the_simplest_model_the_data_need():
    """The paper's model, no creep: auto compares the three and keeps Bouc-Wen."""
    truth = StageParams(m=TABLE.m, b=TABLE.m * FAST, k=TABLE.m * FAST * 70.0, d=1.0e-6,
                        alpha=0.36, beta=0.03, gamma=0.01)
    chosen, compared = identify([recording(truth)])
    assert [c.model for c in compared] == ['bouc_wen', 'bouc_wen_creep', 'prandtl_ishlinskii']
    assert chosen.model == 'bouc_wen'
    assert chosen.params.alpha == pytest.approx(truth.alpha, rel=0.005)


@pytest.fixture(scope='module')
def real() -> Record:
    return read_csv(REPO / 'test' / 'data' / 'real_stage_train.csv')


def test_the_real_stage_is_predicted_on_cycles_the_fit_never_saw(real):
    """auto on the real recording's first 80 %: its choice predicts the last 20 % within
    0.2 % of range (after a constant offset), and no parameter sits at an absurd value."""
    rows = [np.arange(int(0.8 * real.displacement.size))]
    chosen, compared = identify([real])
    best = min(compared, key=lambda c: c.held_back_rms)
    assert best.held_back_rms <= 0.2
    assert chosen.model == best.model
    assert held_back_rms(chosen.params, [real], rows) <= 0.25  # refitted on all of it
    p = chosen.params
    assert 1e-8 < p.d < 1e-5 and p.k < 1e9 and abs(p.sensor_offset) < 5e-6


def test_the_degenerate_bouc_wen_optimum_is_not_returned(real):
    """The full nonlinear fit ended at alpha 0.99999, beta 3e-8, d 9e-3 m/V: now beta stays
    in its searched range (reported when on its bound) and d is a piezo's."""
    result = fit_candidate([real], 'bouc_wen')
    p = result.params
    assert p.beta >= BETA_V[0] * (1 - 1e-9) and p.d < 1e-5 and p.alpha < 0.99
    assert all('beta' not in note or 'bound' in note for note in result.notes)


def test_of_two_near_optima_the_plain_model_keeps_the_one_that_follows_the_end(real):
    """The plain Bouc-Wen model has two basins on the real recording, beta near 4e-4 and
    near 6e-3 1/V, whose least squares agree within NEAR_OPTIMA; the fit keeps the one whose
    residual over the last HELD_BACK of the samples is smaller, and says so. The reference:
    scipy's least_squares of the same residual (all samples after the leading rest, offset
    removed) started in each basin."""
    from scipy.optimize import least_squares

    from piezo_ros.core.identify.models import HELD_BACK, NEAR_OPTIMA
    from piezo_ros.core.identify.simulate import displacement

    found = fit_candidate([real], 'bouc_wen')
    moving = int(np.flatnonzero(real.voltage != 0.0)[0]) - 1
    end = int(round((1.0 - HELD_BACK) * (real.voltage.size - moving)))

    def residual(theta: np.ndarray) -> np.ndarray:
        ln_k, ln_d, alpha, ln_beta, ratio = theta
        p = found.params.with_values(k=math.exp(ln_k), d=math.exp(ln_d), alpha=alpha,
                                     beta=math.exp(ln_beta), gamma=math.exp(ln_beta) * ratio,
                                     sensor_offset=0.0)
        e = (displacement(p, real.excitation) - real.displacement)[moving:]
        return (e - e.mean()) * 1e6

    basins = []
    for start in ([6.5e7, 7.9e-7, 0.84, 3.9e-4, 0.28], [6.5e7, 1.7e-7, 0.37, 5.6e-3, 0.34]):
        x = least_squares(residual, [math.log(start[0]), math.log(start[1]), start[2],
                                     math.log(start[3]), start[4]], method='trf',
                          x_scale='jac').x
        assert 0.5 < math.exp(x[3]) / start[3] < 2.0  # stayed in its basin
        e = residual(x)
        basins.append((float(np.mean(e ** 2)), float(np.var(e[end:])), math.exp(x[3])))
    (cost_a, end_a, beta_a), (cost_b, end_b, beta_b) = basins
    assert abs(cost_a - cost_b) < NEAR_OPTIMA * min(cost_a, cost_b) and end_a < 0.9 * end_b
    assert abs(found.params.beta / beta_a - 1.0) < 0.05
    assert any('optima fit within' in n for n in found.notes)


def test_a_state_of_another_model_is_refused_but_rest_fits_any():
    stage = PiezoStage(PLAYS)
    stage.set_state(StageState.rest())
    assert stage.z.shape == (1, 4) and stage.at_rest
    with pytest.raises(ParameterError, match='shape'):
        stage.set_state(StageState(np.zeros(1), np.zeros(1), np.ones(3), np.zeros(1)))


def test_the_stops_path_is_each_stop_by_its_definition():
    """Hysteresis.path of Prandtl-Ishlinskii stops: each stop follows the voltage within
    [-r, r] of its own, joint by joint, from a given state."""
    h = PrandtlIshlinskii([3.0, 10.0], [[1e-7, 2e-7], [3e-7, 1e-8]])
    u = np.cumsum(np.random.default_rng(5).normal(0.0, 4.0, (300, 2)), axis=0)
    start = np.array([[1.0, -2.0], [0.5, 9.0]])
    got = h.path(u, np.array([0.2, -0.1]), start)
    stops, before = start.copy(), np.array([0.2, -0.1])
    for i, row in enumerate(u):
        for j in range(2):
            for q, r in enumerate((3.0, 10.0)):
                stops[j, q] = min(max(stops[j, q] + (row[j] - before[j]), -r), r)
        before = row
        assert np.max(np.abs(got[i] - stops)) <= 1e-14 * 10.0
    assert np.allclose(h.output(got[-1]), (stops * h.weights).sum(axis=1), rtol=1e-15)
