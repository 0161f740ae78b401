"""The compensator of any model the stage runs: the general inverse against the model
evaluated by definition, the Prandtl-Ishlinskii closed form, refusals, and a servo that
compensates an identified model."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from piezo_ros.core import PiezoStage, StageParams
from piezo_ros.core.control import PidGains
from piezo_ros.core.control.inverse import InverseHysteresis, InverseModel, inverse_of
from piezo_ros.core.control.servo import Servo, check_compensator
from piezo_ros.core.identify.report import params_yaml
from piezo_ros.core.model.hysteresis import pi_inverse
from piezo_ros.core.model.params import ParameterError
from piezo_ros.core.paramfile import compensator_joints
from reference import reference_hysteresis

DT = 1e-3
LOW, HIGH = np.array([-150.0]), np.array([150.0])
PLAYS = StageParams(d=1.0e-6, d_quadratic=-4e-10, sensor_offset=2e-7, creep_gains=(5e-8,),
                    creep_time_constants_s=(0.05,), hysteresis='prandtl_ishlinskii',
                    pi_thresholds=(4.0, 15.0, 33.0, 60.0),
                    pi_weights=(1.0e-7, 2.0e-7, 5.0e-8, 1.2e-7))
CREEPING = StageParams(alpha=0.33, beta=0.03, gamma=0.012, d_quadratic=2e-10,
                       sensor_offset=-1.3e-6, creep_gains=(3e-8, 6e-8),
                       creep_time_constants_s=(0.04, 0.9))


def forward(p: StageParams, u: np.ndarray) -> np.ndarray:
    """The model's quasi-static output after each held voltage, by definition: the stops
    (clip of each stop's travel), or eq 12 by Radau along u (test/reference.py), plus the
    creep elements' exact recurrence over each step and the offset."""
    bouc_wen = reference_hysteresis(u, p) if p.hysteresis == 'bouc_wen' else None
    y, stops, z, c, before = [], np.zeros(len(p.pi_thresholds)), 0.0, \
        np.zeros(len(p.creep_gains)), 0.0
    r, w = np.array(p.pi_thresholds), np.array(p.pi_weights)
    g, tau = np.array(p.creep_gains), np.array(p.creep_time_constants_s)
    for i, v in enumerate(u):
        if bouc_wen is not None:
            z = bouc_wen[i]
        elif p.hysteresis == 'prandtl_ishlinskii':
            stops = np.clip(stops + (v - before), -r, r)
            z = float(np.dot(w, stops))
        before = v
        c = g * v + (c - g * v) * np.exp(-DT / tau)
        y.append(p.d * v + p.d_quadratic * v * v - z + c.sum() + p.sensor_offset)
    return np.array(y)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_the_inverse_of_plays_with_creep_is_exact(seed):
    """forward(inverse(r)) = r to 1e-12 of range along a random feasible path; each step
    in closed form on the pieces between the stops' ends (at most one piece per stop, and
    the last), and the output on floats that of the arrays."""
    rng = np.random.default_rng(seed)
    r = 2e-6 + np.cumsum(rng.normal(0.0, 1.5e-6, 300))
    inverse = InverseModel([PLAYS], DT, LOW, HIGH)
    u = inverse.path(r)
    assert np.all((u > LOW) & (u < HIGH))
    assert np.max(np.abs(forward(PLAYS, u) - r)) <= 1e-12 * max(np.ptp(r), 1e-6)
    assert inverse.iterations <= len(PLAYS.pi_thresholds) + 1
    for volts in (-150.0, u[-1] - 3.0, u[-1] + 20.0, 150.0):
        assert inverse.output_one(volts) == pytest.approx(
            inverse.output(np.array([volts]))[0], rel=1e-12, abs=1e-18)


def test_the_inverse_of_a_creeping_bouc_wen_is_exact():
    r = 5e-6 + 20e-6 * np.sin(np.linspace(0.0, 9.0, 200)) ** 2
    u = InverseModel([CREEPING], DT, LOW, HIGH).path(r)
    assert np.max(np.abs(forward(CREEPING, u) - r)) <= 1e-9 * np.ptp(r)  # Radau's tolerance


def test_the_plays_inverse_equals_the_closed_form():
    """No creep, no quadratic term: the per-step root is the analytic inverse operator."""
    p = StageParams(d=1.0e-6, hysteresis='prandtl_ishlinskii', pi_thresholds=(4.0, 15.0, 33.0),
                    pi_weights=(1.0e-7, 2.0e-7, 5.0e-8))
    y = np.cumsum(np.random.default_rng(3).normal(0.0, 2e-6, 300))
    s, d_inv, w_inv = pi_inverse(p.pi_thresholds, p.pi_weights, p.d)
    stops, before, want = np.zeros(3), 0.0, []
    for target in y:
        stops = np.clip(stops + (target - before), -s, s)
        before = target
        want.append(d_inv * target - float(np.dot(w_inv, stops)))
    got = InverseModel([p], DT, LOW, HIGH).path(y)
    assert np.max(np.abs(got - np.array(want))) <= 1e-12 * np.ptp(want)


def test_the_paper_s_model_keeps_its_own_inverse():
    assert isinstance(inverse_of([StageParams()], DT, LOW, HIGH), InverseHysteresis)
    assert isinstance(inverse_of([PLAYS], DT, LOW, HIGH), InverseModel)


@pytest.mark.parametrize('p, reason', [
    (StageParams(d=1e-6, hysteresis='prandtl_ishlinskii', pi_thresholds=(5.0,),
                 pi_weights=(1e-6,)), 'not strictly increasing'),
    (StageParams(d=1e-6, d_quadratic=-5e-9), 'not strictly increasing')])
def test_a_model_without_a_unique_inverse_is_refused(p, reason):
    with pytest.raises(ParameterError, match=reason):
        check_compensator([p], DT, LOW, HIGH)


def test_a_servo_compensating_the_identified_model_tracks_it(tmp_path):
    """The plant is a stiff Prandtl-Ishlinskii stage with creep; feedforward alone, with its
    own model from a parameter file against the paper's: the matching one leaves only the
    stage's dynamics (its lag 0.15 ms), a fifth or less."""
    plant = PLAYS.with_values(k=3.0e7)
    path = tmp_path / 'fit.yaml'
    path.write_text(params_yaml([plant], None, ['a recording']))
    (matching,) = compensator_joints(path, ['piezo'])
    assert matching == plant
    t = np.arange(3000) * DT
    r = 1e-6 + 15e-6 * (1.0 - np.cos(2 * np.pi * 0.5 * t))
    errors = {}
    for name, model in (('matching', matching), ('paper', StageParams())):
        stage = PiezoStage(plant, DT)
        servo = Servo([model], PidGains(kp=0.0, ki=0.0), LOW, HIGH, DT)
        servo.engage(stage.u, stage.position)
        x = []
        for target in r:
            servo.target[:] = target
            x.append(stage.position[0])
            stage.step(servo.step(stage.position))
        # a target is reached a step later; the integrator's take-over at engage holds a
        # constant: the error's shape counts
        errors[name] = np.std((np.array(x)[1:] - r[:-1])[500:])
    assert errors['matching'] < 0.2 * errors['paper']


def test_a_parameter_file_names_the_compensator_s_joints(tmp_path):
    path = tmp_path / 'two.yaml'
    path.write_text(params_yaml([PLAYS, PLAYS], ['x', 'y'], ['a recording']))
    assert compensator_joints(path, ['y', 'x']) == (PLAYS, PLAYS)
    with pytest.raises(ParameterError, match="no joint 'z'"):
        compensator_joints(path, ['x', 'z'])
    with pytest.raises(ParameterError, match='not a parameter file'):
        compensator_joints(tmp_path / 'missing.yaml', ['x'])


def test_on_a_real_stage_s_twin_its_own_compensator_tracks_best():
    """The demo's table in small: on a stiff creeping Prandtl-Ishlinskii twin (a lag of
    0.15 ms), its own compensator alone tracks a 1 Hz triangle three times better than a
    classical Bouc-Wen's or open loop."""
    from piezo_ros.core.analysis.closed_loop import TWIN_MODES, twin_tracking
    rms = {}
    for mode in (m for m in TWIN_MODES if not m.pid):  # open loop, and each alone
        run = twin_tracking(PLAYS.with_values(k=3.0e7), StageParams(), 1.0, mode, periods=2)
        rms[mode.label] = np.sqrt(np.mean(run.error_m[run.time_s >= 1.0] ** 2))
    assert rms['identified compensator'] < rms['classical compensator'] / 3
    assert rms['identified compensator'] < rms['open loop, linear gain'] / 3


def test_the_demo_gives_the_nodes_a_compensator_they_declare():
    """The closed-loop demo's command line: each argument a declared compensator_* double
    of the stage and the controller, a number each (never a list field)."""
    from piezo_ros.cli.closed_loop import compensator_arguments
    from piezo_ros.nodes.controller import PARAMETERS as CONTROLLER
    from piezo_ros.nodes.stage import SERVO
    args = compensator_arguments(StageParams(alpha=0.3))
    names = {name for name, _, _ in SERVO} & {name for name, _, _ in CONTROLLER}
    pairs = [a.split(':=') for a in args[1::2]]
    assert args[0::2] == ['-p'] * len(pairs) and len(pairs) == 8
    assert all(name in names and float(value) == float(value) for name, value in pairs)
    assert ['compensator_alpha', '0.3'] in pairs


# the demo's twin of test/data/real_stage_train.csv as piezo_identify gives it: stiff (an
# 870 Hz resonance, damped 0.18), creeping, a quadratic term and a sensor offset
REAL_TWIN = StageParams(k=65344327.96277349, d=1.557033686592093e-06, alpha=0.9310847792922556,
                        beta=0.00010000000001662146, gamma=2.109143740195769e-05,
                        d_quadratic=1.0413164061019363e-12, sensor_offset=-5.764687007739502e-07,
                        creep_gains=(2.343508279331367e-08,),
                        creep_time_constants_s=(0.06665965886721704,))


@pytest.mark.parametrize('p, dt_s', [(StageParams(), 1e-3), (StageParams(), 2e-5),
                                     (REAL_TWIN, 1e-3), (REAL_TWIN, 5e-5),
                                     (StageParams(b=0.0), 1e-3),  # undamped
                                     (StageParams(k=1e3), 1e-3),  # overdamped, far poles
                                     (StageParams(b=2.0 * np.sqrt(2.17 * 3e5)), 1e-3)])
def test_the_ramp_lead_is_the_held_sawtooth_s_periodic_response(p, dt_s):
    """ramp_lead against the matrix exponential of the stage augmented with the ramp
    (scipy): the periodic state after a step of the input w = t, at the step's end."""
    from scipy.linalg import expm
    from piezo_ros.core.control.servo import ramp_lead
    block = np.zeros((4, 4))
    block[:2, :2] = [[0.0, 1.0], [-p.k / p.m, -p.b / p.m]]
    block[1, 2], block[2, 3] = p.k / p.m, 1.0
    e = expm(block * dt_s)
    periodic = np.linalg.solve(np.eye(2) - e[:2, :2], e[:2, 3])
    assert ramp_lead(p, dt_s) == pytest.approx(periodic[0] / dt_s, rel=1e-9)


def twin_rms(f_hz: float, every: int, prediction: str, gains: PidGains | None = None
             ) -> float:
    """RMS tracking error (% of the span, after the first period) of the servo at every
    steps per 1 kHz target on the real stage's twin, its own compensator and the PID (the
    servo's defaults, or gains), the rounded triangle at f_hz, the targets between samples
    as prediction gives them."""
    from piezo_ros.core.analysis.closed_loop import TWIN_SPAN_M, TwinMode, twin_tracking
    from piezo_ros.core.analysis.metrics import rms_percent
    run = twin_tracking(REAL_TWIN, StageParams(), f_hz, TwinMode(
        'servo', 'identified', True, every, prediction, gains), periods=2)
    return rms_percent(run.error_m[run.time_s >= 1.0 / f_hz], TWIN_SPAN_M)


@pytest.mark.parametrize('f_hz, bound_percent', [(1.0, 0.05), (10.0, 0.5)])
def test_predicted_targets_give_the_feedforward_its_inverse_dynamics(f_hz, bound_percent):
    """The real stage's twin under its own compensator and the PID at 1 kHz, the targets
    a rounded triangle sent sample by sample, each after the control step at its instant,
    continued along the parabola: the feedforward aims where they will be (its lead and
    the stage's lag) and the PID compares at the instant, so the triangle is tracked
    within the bound (RMS, % of the span); held, it lags."""
    assert twin_rms(f_hz, 1, 'parabola') <= bound_percent < twin_rms(f_hz, 1, 'hold')


def test_a_20_khz_servo_continuing_targets_on_a_parabola_tracks_10_hz_best():
    """The real stage's twin under its own compensator and the PID, the 10 Hz rounded
    triangle sent at 1 kHz: the 20 kHz servo, its targets continued along the parabola
    through the last three, follows the corners between the samples. It tracks better
    than the 1 kHz servo given the same, better than either with ramped targets, and at
    least 3x better than the 1 kHz servo at its default (targets held). Given the same
    targets, the 20 kHz servo acts on each within its next step, the 1 kHz one a period
    later: with a parabola it tracks at least twice as well, with a ramp better."""
    parabola_20k, ramp_20k = twin_rms(10.0, 20, 'parabola'), twin_rms(10.0, 20, 'ramp')
    assert 3.0 * parabola_20k <= twin_rms(10.0, 1, 'hold')
    assert 2.0 * parabola_20k <= twin_rms(10.0, 1, 'parabola') < twin_rms(10.0, 1, 'ramp')
    assert parabola_20k < ramp_20k < twin_rms(10.0, 1, 'ramp')


# piezo_identify --model bouc_wen of the same recording: the classical model's mismatch
CLASSICAL_TWIN = StageParams(k=64785703.025735736, d=7.940735153683292e-07,
                             alpha=0.8444112894602246, beta=0.00038957511748614876,
                             gamma=0.00010759376648971232,
                             sensor_offset=-7.588447510384162e-07)


@pytest.mark.parametrize('every', [1, 20])
def test_the_gains_tuned_for_a_rate_keep_a_step_s_overshoot_and_settling(every):
    """TUNED_GAINS' criterion: on the twin under the classical compensator (the PID takes
    up its mismatch), a held 10 um step seen at 1 kHz overshoots at most 10 % and stays
    within 0.1 % of it after 300 ms."""
    from piezo_ros.core.analysis.closed_loop import TUNED_GAINS
    h = 1e-3 / every
    stage = PiezoStage(REAL_TWIN, h)
    stage.step(0.0)
    servo = Servo([CLASSICAL_TWIN], TUNED_GAINS[every], [-150.0], [150.0], h)
    servo.target[:] = stage.position
    servo.engage(stage.u, stage.position)
    rest = stage.position[0]
    servo.target[:] = rest + 10e-6
    x = []
    for i in range(1, int(0.4 / h) + 1):
        stage.step(servo.step(stage.position))
        if i % every == 0:
            x.append(stage.position[0] - rest)
    x = np.array(x)
    assert np.max(x) <= 1.1 * 10e-6
    assert np.all(np.abs(x[300:] - 10e-6) <= 1e-3 * 10e-6)


def test_a_20_khz_servo_with_gains_for_its_rate_tracks_10_hz_three_times_better():
    """With the PID tuned for each rate by one criterion (TUNED_GAINS) and the same targets
    on a parabola, the 20 kHz servo tracks the 10 Hz triangle at least 3x better than the
    1 kHz servo; each tune does better than the defaults at its rate."""
    from piezo_ros.core.analysis.closed_loop import TUNED_GAINS
    tuned_1k = twin_rms(10.0, 1, 'parabola', TUNED_GAINS[1])
    tuned_20k = twin_rms(10.0, 20, 'parabola', TUNED_GAINS[20])
    assert 3.0 * tuned_20k <= tuned_1k < twin_rms(10.0, 1, 'parabola')
    assert tuned_20k < twin_rms(10.0, 20, 'parabola')


# gamma < 0: z relaxes faster towards zero than away from it
ASYMMETRIC = CREEPING.with_values(beta=0.03, gamma=-0.005)


@pytest.mark.parametrize('p', [CREEPING, ASYMMETRIC, REAL_TWIN],
                         ids=['creeping', 'asymmetric', 'real twin'])
def test_one_bouc_wen_joint_inverts_on_floats_as_among_two_in_newton_s_few_steps(p):
    """InverseModel of one Bouc-Wen joint solves on floats (a Newton step on y's slope from
    eq 12, bracketed): the voltages of the same joint among two (the arrays' regula falsi)
    to round-off, along a servo's path at 20 kHz with reversals, and each solve in at most
    five steps, as Newton's quadratic convergence gives where the slope is y's own."""
    dt_s = 5e-5
    one = InverseModel([p], dt_s, LOW, HIGH)
    two = InverseModel([p, p.with_values(alpha=0.2)], dt_s, LOW, HIGH)
    t = np.arange(4000) * dt_s
    r = p.sensor_offset + 12e-6 * (1.0 - np.cos(2 * np.pi * 5.0 * t)) + 1e-7 * np.sin(
        2 * np.pi * 170.0 * t)
    worst = 0
    for target in r:
        one.iterations = 0
        u = one.solve_one(float(target))
        worst = max(worst, one.iterations)
        got = two.solve(np.array([target, target]))[0]
        assert got == pytest.approx(u, rel=1e-12, abs=1e-12)
        one.apply_one(u)
        two.apply(np.array([u, u]))
    assert worst <= 5
    assert abs(one.output_one(one.u.item()) - two.output(two.u)[0]) <= 1e-12 * np.ptp(r)


@pytest.mark.parametrize('make, low', [
    (lambda: InverseHysteresis([StageParams()]), -30.0),
    *((lambda p=p: InverseModel([p], 5e-5, LOW, HIGH), -150.0)
      for p in (CREEPING, ASYMMETRIC, REAL_TWIN))],
    ids=['paper', 'creeping', 'asymmetric', 'real twin'])
def test_a_sure_reach_is_within_the_range_the_voltages_give(make, low):
    """reaches_one (the servo's shortcut past computing the reachable range) of one joint:
    whenever it says a target is surely reached, the output at the voltage limits
    brackets it; and it says so for a good share of the targets inside (the bound is
    looser where z's rates differ more), so that the shortcut is taken."""
    inverse = make()
    rng = np.random.default_rng(11)
    sure = inside = 0
    for _ in range(3000):
        inverse.apply_one(float(np.clip(inverse.u.item() + rng.normal(0.0, 20.0), low,
                                        150.0)))
        lo, hi = inverse.output_one(low), inverse.output_one(150.0)
        y = rng.uniform(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        if inverse.reaches_one(y, low, 150.0):
            sure += 1
            assert lo <= y <= hi
        inside += lo <= y <= hi
    assert sure > 0.4 * inside


def _real_stage(draw, d: float, **hysteresis) -> StageParams:
    """That hysteresis with a real stage's creep, quadratic term and offset, if the model
    has a unique inverse over the voltage range (else the example is dropped)."""
    p = StageParams(d=d, d_quadratic=draw(st.floats(-2e-3, 2e-3)) * d / 150.0,
                    sensor_offset=draw(st.floats(-1e-6, 1e-6)),
                    creep_gains=(draw(st.floats(-0.05, 0.2)) * d,),
                    creep_time_constants_s=(draw(st.floats(1e-3, 2.0)),), **hysteresis)
    try:
        InverseModel([p], 5e-5, LOW, HIGH)
    except ParameterError:
        assume(False)
    return p


@st.composite
def creeping_bouc_wen(draw) -> StageParams:
    """A real stage's Bouc-Wen model."""
    beta = draw(st.floats(1e-5, 0.05))
    return _real_stage(draw, draw(st.floats(2e-7, 3e-6)), alpha=draw(st.floats(0.0, 0.95)),
                       beta=beta, gamma=draw(st.floats(-beta, beta)))


@st.composite
def creeping_stops(draw) -> StageParams:
    """A real stage's Prandtl-Ishlinskii model (up to six stops)."""
    d = draw(st.floats(2e-7, 3e-6))
    n = draw(st.integers(1, 6))
    thresholds = sorted(set(draw(st.lists(st.floats(0.5, 120.0), min_size=n, max_size=n))))
    shares = draw(st.lists(st.floats(0.0, 1.0), min_size=len(thresholds),
                           max_size=len(thresholds)))
    total = draw(st.floats(0.0, 0.9))
    return _real_stage(draw, d, hysteresis='prandtl_ishlinskii',
                       pi_thresholds=tuple(thresholds),
                       pi_weights=tuple(total * d * w / max(sum(shares), 1e-9) for w in shares))


@settings(max_examples=80, deadline=None)
@given(st.one_of(creeping_bouc_wen(), creeping_stops()), st.integers(0, 2 ** 31))
def test_a_real_stage_joint_inverts_to_round_off_on_any_path(p, seed):
    """The one-joint solve on floats (Newton for Bouc-Wen, the pieces for stops) against
    the model's own output (eq 12's closed form or the stops, and the creep's recurrence,
    on arrays): each voltage puts the output on its target to 1e-12 of the path's range,
    along random feasible paths with reversals, holds and jumps."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 2.0, 400) * (rng.random(400) < 0.8) + 25.0 * (
        rng.random(400) < 0.02) * rng.choice([-1.0, 1.0], 400)
    volts = np.clip(20.0 + np.cumsum(steps), -140.0, 140.0)
    follower = InverseModel([p], 5e-5, LOW, HIGH)
    r = []
    for v in volts:  # a feasible path: what the model gives along these voltages
        r.append(follower.output(np.array([v]))[0])
        follower.apply(np.array([v]))
    r = np.array(r)
    inverse = InverseModel([p], 5e-5, LOW, HIGH)
    worst = 0.0
    for target in r:
        u = inverse.solve_one(float(target))
        worst = max(worst, abs(inverse.output(np.array([u]))[0] - target))
        inverse.apply_one(u)
    assert worst <= 1e-12 * max(np.ptp(r), 1e-9)
