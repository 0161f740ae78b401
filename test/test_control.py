"""The control library: exact inverse, feedforward, PID, against independent references."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from reference import assert_round_off, reference_held, reference_hysteresis

from piezo_ros.core import ParameterError, PiezoStage, StageParams
from piezo_ros.core.control import (InverseHysteresis, Pid, PidGains, RoundedTriangle,
                                    feedforward, monotonicity)
from piezo_ros.core.control.servo import Sensor, SensorModel, Servo, TargetRamp

TABLE1 = StageParams()
MISMATCHED = TABLE1.with_values(alpha=TABLE1.alpha * 1.1, beta=TABLE1.beta * 0.8,
                                gamma=TABLE1.gamma * 0.8)
SPAN = 60e-6


@st.composite
def invertible(draw) -> StageParams:
    beta = draw(st.floats(1e-4, 0.2))
    p = StageParams(d=draw(st.floats(1e-8, 1e-5)), alpha=draw(st.floats(0.0, 2.0)), beta=beta,
                    gamma=draw(st.floats(-beta, beta)))
    assume(monotonicity(p) < 0.95)
    return p


@st.composite
def paths(draw) -> np.ndarray:
    """Quasi-static targets with reversals and steps, in metres."""
    # held, or moving by at least 1 µV: the Radau reference fails on denormal intervals
    volt = st.one_of(st.just(0.0), st.floats(1e-6, 20.0), st.floats(-20.0, -1e-6))
    steps = draw(st.lists(volt, min_size=2, max_size=80))
    jumps = draw(st.lists(st.tuples(st.integers(0, 79), volt.map(lambda v: 3.0 * v)),
                          max_size=4))
    volts = np.cumsum(steps)
    for i, jump in jumps:
        volts[min(i, volts.size - 1):] += jump
    return volts


@settings(max_examples=200, deadline=None)
@given(invertible(), paths())
@example(StageParams(d=7.472836782298555e-07, alpha=2.882610767999904e-24, beta=0.0005,
                     gamma=-0.0004999999999999999), np.array([0.0, 1.0]))  # g == 0 at once
def test_the_inverse_is_exact(p, volts):
    """The forward model (integrated independently, Radau along u) on the inverse's
    voltages gives back the target path to 1e-12 of its range."""
    target = p.d * volts * 0.5  # a path the stage can follow
    assume(np.ptp(target) >= 1e-3 * np.max(np.abs(target)))  # a path that moves
    inverse = InverseHysteresis([p])
    u = inverse.path(target)
    z = reference_hysteresis(u, p)
    assert np.max(np.abs(p.d * u - z - target)) <= 1e-8 * np.ptp(target) + 1e-20
    from piezo_ros.core.model.stage import bouc_wen
    closed = p.d * u - bouc_wen([p]).path(u[:, None], np.zeros(1), np.zeros(1))[:, 0]
    assert np.max(np.abs(closed - target)) <= 1e-12 * np.ptp(target) + 1e-21


@settings(max_examples=100, deadline=None)
@given(invertible(), paths())
def test_one_joint_solves_as_the_vectorised_inverse_does(p, volts):
    """The scalar path of one joint and the numpy path of many give the same voltages."""
    target = p.d * volts * 0.5
    one = InverseHysteresis([p]).path(target)
    other = p.with_values(alpha=p.alpha * 0.5)  # a second, different joint
    many = InverseHysteresis([p, other]).path(np.c_[target, target])[:, 0]
    assert np.max(np.abs(one - many)) <= 1e-12 * (1.0 + np.max(np.abs(one)))
    # and the output the servo's reach is taken from, from the state the path left
    single, pair = InverseHysteresis([p]), InverseHysteresis([p, other])
    single.path(target)
    pair.path(np.c_[target, target])
    for volt in (-30.0, volts[-1] + 1.0, 150.0):
        assert single.output(np.array([volt]))[0] == pytest.approx(
            pair.output(np.array([volt, volt]))[0], rel=1e-12, abs=1e-12 * p.d)


def test_a_compensator_that_breaks_monotonicity_is_refused():
    with pytest.raises(ParameterError, match=r'2 alpha beta / \(beta \+ gamma\) = 2 >= 1'):
        InverseHysteresis([StageParams(alpha=1.0, beta=0.05, gamma=0.0)])
    assert monotonicity(TABLE1) == pytest.approx(0.4, abs=0.01)


def rms_and_max_percent(f_hz: float, corner_s: float, dt: float, compensator: StageParams,
                        gains: PidGains | None) -> tuple[float, float]:
    """Offline: the plant (Table 1) driven by feedforward from the compensator, plus PID on
    the measured x if gains are given; errors after the first period, in % of the span."""
    ref = RoundedTriangle(SPAN, f_hz, corner_s)
    n = int(round(3.0 / f_hz / dt))
    t = np.arange(n) * dt
    ff = feedforward(ref.sample, t, dt, [compensator])[:, 0]
    r = ref.sample(t)[0]
    if gains is None:
        x = reference_held(ff, dt, TABLE1)  # independent: LSODA on the held voltages
    else:
        stage, pid, x = PiezoStage(TABLE1, dt), Pid(gains, [-30.0], [150.0]), np.empty(n)
        for k in range(n):
            x[k] = stage.x[0]
            stage.apply(pid.update(r[k], stage.x, dt, ff[k]))
            stage.advance()
    e = (x - r)[int(round(1.0 / f_hz / dt)):]
    return 100.0 * math.sqrt(np.mean(e ** 2)) / SPAN, 100.0 * np.max(np.abs(e)) / SPAN


@pytest.mark.parametrize('f_hz, corner_s', [(1.0, 0.05), (10.0, 0.01)])
def test_nominal_feedforward_tracks_to_a_hundredth_of_a_percent(f_hz, corner_s):
    rms, _ = rms_and_max_percent(f_hz, corner_s, 1e-3, TABLE1, None)
    assert rms <= 0.01


@pytest.mark.parametrize('f_hz, corner_s, bound', [(1.0, 0.05, 0.5), (10.0, 0.01, 2.0)])
def test_mismatched_feedforward_plus_pid(f_hz, corner_s, bound):
    rms, _ = rms_and_max_percent(f_hz, corner_s, 1e-3, MISMATCHED, PidGains())
    alone, _ = rms_and_max_percent(f_hz, corner_s, 1e-3, MISMATCHED, None)
    assert rms <= bound and rms < alone / 3.0  # the loop corrects the model's error


def closed_loop(targets: np.ndarray, gains: PidGains, dt: float = 1e-3) -> np.ndarray:
    stage, pid, x = PiezoStage(TABLE1, dt), Pid(gains, [-30.0], [150.0]), []
    for r in targets:
        x.append(stage.x[0])
        stage.apply(pid.update(r, stage.x, dt))
        stage.advance()
    return np.array(x)


def test_a_held_target_settles_within_a_hundredth_of_a_percent():
    x = closed_loop(np.full(300, 20e-6), PidGains())
    assert np.all(np.abs(x[150:] - 20e-6) <= 1e-4 * 20e-6)  # from 150 ms on
    assert x.max() <= 20e-6 * 1.05  # overshoot under 5 %


def test_anti_windup_recovers_quickly_from_a_target_out_of_reach():
    """1 s at a target the voltage limit cannot reach, then back to 30 µm. The integrator
    stays within the voltage range (a free one would hold 2.2e8 * 370 µm * 1 s = 81 kV), so
    the way back takes the stage's own time (14 ms time constant from 130 µm), no more."""
    dt, stage, pid = 1e-3, PiezoStage(TABLE1, 1e-3), Pid(PidGains(), [-30.0], [150.0])
    x = []
    for k, r in enumerate(np.concatenate([np.full(1000, 500e-6), np.full(500, 30e-6)])):
        x.append(stage.x[0])
        stage.apply(pid.update(r, stage.x, dt))
        stage.advance()
        if k == 999:
            assert pid.saturated[0] and abs(pid.integral[0]) <= 180.0
    back = np.flatnonzero(np.abs(np.array(x[1000:]) - 30e-6) <= 0.01 * 30e-6)
    assert back.size and back[0] < 100  # ms; ln(100 µm / 0.3 µm) * 14 ms = 81 ms


def _scalar_pid(g: PidGains, low: float, high: float, steps) -> list[float]:
    """The PID as its docstring states it, on floats, one joint."""
    integral = derivative = u_last = 0.0
    last, out = None, []
    for target, y, dt, ff in steps:
        e = target - y
        if last is not None and g.kd:
            derivative += dt / (g.derivative_filter_s + dt) * (g.kd * -(y - last) / dt
                                                               - derivative)
        last = y
        candidate = integral + g.ki * e * dt
        raw = ff + g.kp * e + candidate + derivative
        u = min(max(raw, low), high)
        if math.isfinite(g.slew_v_per_s):
            u = min(max(u, u_last - g.slew_v_per_s * dt), u_last + g.slew_v_per_s * dt)
        if not ((u < raw and e > 0.0) or (u > raw and e < 0.0)):  # conditional integration
            integral = candidate
        u_last = u
        out.append(u)
    return out


@pytest.mark.parametrize('gains', [PidGains(kp=2e6, ki=3e8, kd=40.0, derivative_filter_s=3e-3,
                                            slew_v_per_s=2e4),
                                   PidGains(kp=5e6, ki=1e8)])
def test_the_pid_is_its_stated_law_step_by_step(gains):
    """Two joints with their own limits, targets in and out of reach on both sides, a
    feedforward and uneven periods, against the law on floats."""
    rng = np.random.default_rng(7)
    n = 600
    target = np.repeat(rng.uniform(-80e-6, 160e-6, (n // 40, 2)), 40, axis=0)
    y = np.cumsum(rng.normal(0.0, 2e-6, (n, 2)), axis=0)
    dt = rng.uniform(0.5e-3, 2e-3, n)
    ff = rng.uniform(-10.0, 10.0, (n, 2))
    low, high = np.array([-30.0, -20.0]), np.array([150.0, 100.0])
    pid = Pid(gains, low, high)
    got = np.array([pid.update(target[k], y[k], dt[k], ff[k]) for k in range(n)])
    for j in range(2):
        want = _scalar_pid(gains, low[j], high[j], zip(target[:, j], y[:, j], dt, ff[:, j]))
        np.testing.assert_allclose(got[:, j], want, rtol=1e-12, atol=1e-12)
        # a PID of this joint alone takes its path on floats: the same voltages to a few ulp
        alone = Pid(gains, low[j:j + 1], high[j:j + 1])
        one = [alone.update(target[k, j], y[k, j:j + 1], dt[k], ff[k, j:j + 1])[0]
               for k in range(n)]
        assert_round_off(one, got[:, j], ulps=4, scale=max(abs(low[j]), abs(high[j])))
        assert alone.saturated[0] == pid.saturated[j]
        assert_round_off(alone.integral[0], pid.integral[j], ulps=4,
                         scale=abs(pid.integral[j]))
    assert np.any(got == low) and np.any(got == high)  # both limits were in play


@pytest.mark.parametrize('with_feedforward', [True, False])
def test_a_servo_of_one_joint_steps_as_that_joint_among_two(with_feedforward):
    """One joint's servo runs on floats, two joints' on arrays: the same voltages to
    round-off (the hysteresis's closed forms differ in their last bits), targets in and out
    of reach, a lagging sensor (noise would differ: two joints draw twice as many numbers),
    uneven periods."""
    compensator = MISMATCHED.with_values(f_ext=0.02)
    other = compensator.with_values(alpha=0.3)
    sensor = SensorModel(bandwidth_hz=300.0)
    gains = PidGains(kp=2e6, ki=1e8, kd=20.0, slew_v_per_s=2e4)

    def servo(joints):
        n = len(joints)
        return Servo(joints, gains, np.full(n, -15.0), np.full(n, 95.0), 1e-3,
                     with_feedforward, sensor)
    one, two = servo([compensator]), servo([compensator, other])
    stage = PiezoStage(TABLE1.with_values(alpha=0.41), 1e-3)
    one.engage(stage.u, stage.x)
    two.engage(np.r_[stage.u, 0.0], np.r_[stage.x, 0.0])
    targets = np.r_[np.full(300, 20e-6), np.full(300, 90e-6), np.full(200, -8e-6),
                    40e-6 + 30e-6 * np.sin(np.arange(600) * 0.01)]
    for k, target in enumerate(targets):
        one.target[:], two.target[:] = target, target
        dt = 1e-3 if k % 7 else 1.3e-3
        # the targets' velocity on most steps, a fast one aiming the feedforward out of reach
        velocity = None if k % 3 == 0 else 0.05 * math.sin(k * 0.013)
        u = one.step(stage.x, dt, None if velocity is None else np.array([velocity]))
        got = two.step(np.r_[stage.x, 0.0], dt,
                       None if velocity is None else np.array([velocity, 0.0]))
        assert got[0] == pytest.approx(u[0], rel=1e-9, abs=1e-9)
        stage.apply(u)
        stage.advance()
    assert one.targets_clamped == two.targets_clamped > 0
    assert one.inverse.iterations == two.inverse.iterations or not with_feedforward


@pytest.mark.parametrize('joints', [1, 2])
def test_a_non_finite_position_is_refused_and_the_servo_kept(joints):
    """A NaN reading would stay in the sensor's lag and the integrator for good: refused,
    the next voltages are those of a twin that never saw it."""
    def servo():
        s = Servo([MISMATCHED] * joints, PidGains(kp=2e6, ki=1e8, kd=20.0),
                  np.full(joints, -15.0), np.full(joints, 95.0), 1e-3, True,
                  SensorModel(bandwidth_hz=300.0))
        s.target[:] = 20e-6
        return s
    hit, twin = servo(), servo()
    x = np.full(joints, 3e-6)
    for s in (hit, twin):
        s.step(x)
    for bad in (math.nan, math.inf):
        y = x.copy()
        y[-1] = bad
        with pytest.raises(ParameterError, match='positions must be finite'):
            hit.step(y)
    assert np.array_equal(hit.step(x + 1e-7), twin.step(x + 1e-7))


@pytest.mark.parametrize('joints', [1, 3])
def test_the_pid_refuses_non_finite_input_and_changes_nothing(joints):
    gains = PidGains(kp=2e6, ki=1e8, kd=20.0)
    hit, twin = (Pid(gains, np.full(joints, -15.0), np.full(joints, 95.0)) for _ in range(2))
    target, x = np.full(joints, 20e-6), np.full(joints, 3e-6)
    for pid in (hit, twin):
        pid.update(target, x, 1e-3, 1.5)
    nan = np.full(joints, 1.0)
    nan[-1] = math.nan
    for bad in ({'target': target * nan}, {'measurement': x * nan}, {'feedforward': nan},
                {'measurement': x + math.inf}, {'dt_s': 0.0}, {'dt_s': math.nan},
                {'dt_s': -1e-3}):
        args = {'target': target, 'measurement': x, 'dt_s': 1e-3, 'feedforward': 1.5, **bad}
        with pytest.raises(ParameterError, match='finite'):
            hit.update(**args)
    assert np.array_equal(hit.update(target, x + 1e-7, 1e-3, 1.5),
                          twin.update(target, x + 1e-7, 1e-3, 1.5))


@pytest.mark.parametrize('joints', [1, 2])
def test_the_inverse_refuses_non_finite_values_and_changes_nothing(joints):
    hit, twin = (InverseHysteresis([MISMATCHED] * joints) for _ in range(2))
    for inverse in (hit, twin):
        inverse.step(np.full(joints, 30e-6))
    for bad in (math.nan, math.inf):
        values = np.full(joints, 40.0)
        values[-1] = bad
        for call in (hit.solve, hit.apply, hit.step):
            with pytest.raises(ParameterError, match='finite'):
                call(values)
    if joints == 1:
        for call in (hit.solve_one, hit.apply_one):
            with pytest.raises(ParameterError, match='finite'):
                call(math.nan)
    assert np.array_equal(hit.step(np.full(joints, 35e-6)), twin.step(np.full(joints, 35e-6)))


def test_switching_to_the_pid_is_bumpless():
    pid = Pid(PidGains(), [-30.0], [150.0])
    pid.track(np.array([42.0]), feedforward=10.0, error=1e-6)
    u = pid.update(np.array([1e-6]), np.array([0.0]), 1e-3, feedforward=10.0)
    assert u[0] == pytest.approx(42.0 + PidGains().ki * 1e-6 * 1e-3, abs=1e-9)


@pytest.mark.parametrize('bad', [{'kp': math.nan}, {'ki': math.inf}, {'kd': -1.0},
                                 {'kp': 1e308}, {'slew_v_per_s': 0.0}, {'kp': True}])
def test_bad_gains_are_refused(bad):
    with pytest.raises(ParameterError):
        PidGains(**bad)


def test_rounded_triangle_derivatives_are_its_own():
    ref = RoundedTriangle(SPAN, 2.0, 0.03)
    t = np.linspace(0.0, 1.0, 400_001)
    x, v, a = ref.sample(t)
    h = t[1] - t[0]
    assert np.max(np.abs(np.gradient(x, h) - v)) <= 1e-3 * np.max(np.abs(v))
    assert np.max(np.abs(np.gradient(v, h) - a)) <= 1e-3 * np.max(np.abs(a))
    assert np.max(np.abs(np.diff(a))) <= 1e-3 * np.max(np.abs(a))  # continuous acceleration


def test_the_longest_silence_is_that_of_any_process_in_the_window():
    """The closed-loop rows' silence: the longest stretch in the window with no stamp of
    one of the series (samples, commands), the window's edges included."""
    from piezo_ros.core.analysis.closed_loop import longest_silence_s
    every_ms = np.arange(0.0, 5.0, 1e-3)
    samples = every_ms[(every_ms < 2.0) | (every_ms >= 2.05)]  # 1.999 s, then 2.050 s
    commands = every_ms[(every_ms < 3.0) | (every_ms >= 3.12)]  # 2.999 s, then 3.120 s
    before = every_ms[(every_ms < 0.5) | (every_ms >= 0.9)]  # 400 ms, before the window
    assert longest_silence_s(1.0, 4.0, samples) == pytest.approx(0.051, abs=1e-9)
    assert longest_silence_s(1.0, 4.0, samples, commands[::-1]) == pytest.approx(0.121, abs=1e-9)
    assert longest_silence_s(1.0, 4.0, before) == pytest.approx(1e-3, abs=1e-9)
    assert longest_silence_s(1.0, 4.0, samples, np.array([0.2, 4.5])) == 3.0  # none inside
    assert longest_silence_s(1.0, 4.0, every_ms[every_ms < 3.7]) == pytest.approx(0.301, abs=1e-9)


def test_the_closed_loop_experiments_write_their_table_and_figures(tmp_path):
    from piezo_ros.cli.closed_loop import main
    from piezo_ros.core.analysis.closed_loop import experiments
    assert main(['--out', str(tmp_path)]) == 0
    assert {p.name for p in tmp_path.iterdir()} == {
        'closed_loop.md', 'closed_loop_error_1Hz.png', 'closed_loop_tracking_10Hz.png'}
    runs = {(r.mode, r.frequency_hz, r.compensator): r for r in experiments()}
    for f in (1.0, 10.0):
        assert runs['inverse hysteresis + dynamics', f, 'nominal'].rms_percent() <= 0.01
    assert runs['feedforward + PID', 1.0, 'mismatched'].rms_percent() <= 0.5
    assert runs['feedforward + PID', 10.0, 'mismatched'].rms_percent() <= 2.0
    assert runs['open loop, linear gain', 1.0, 'nominal'].rms_percent() > 5.0


def test_the_pid_s_float_path_is_its_array_path_for_one_joint():
    """`Pid.update_one` (one joint, floats) against `update` on two identical joints
    (arrays): only +, -, *, / and comparisons, each correctly rounded in both, so the
    voltages agree to the bit, through saturation, slew and the derivative filter."""
    gains = PidGains(kp=3.0e6, ki=2.0e8, kd=40.0, derivative_filter_s=2e-4, slew_v_per_s=4e4)
    one = Pid(gains, np.array([-30.0]), np.array([150.0]))
    two = Pid(gains, np.array([-30.0, -30.0]), np.array([150.0, 150.0]))
    rng = np.random.default_rng(7)
    x, saturated = 0.0, 0
    for k in range(3000):
        target = 60e-6 * math.sin(k * 0.01) + 40e-6 * (k > 1500)  # a jump: saturation
        dt = 1e-3 * (1.0 + 0.1 * rng.random())
        u = one.update_one(target, x, dt, 5.0)
        both = two.update(np.array([target, target]), np.array([x, x]), dt, 5.0)
        assert both[0] == both[1] == u, k
        saturated += bool(one.saturated[0])
        x += 1e-8 * (u - 1e6 * x) * rng.random()
    assert saturated > 0  # the limits and the slew were met


def test_the_inverse_s_float_path_is_its_array_path_within_a_few_ulp():
    """`InverseHysteresis.solve_one` (floats, math's expm1) against `solve` on two joints
    (numpy's, which may differ in the last bit): the same voltages within a few ulp of the
    range along a path with reversals, each in Newton's few steps on either path (none
    dithering at round-off)."""
    p = StageParams()
    one, two = InverseHysteresis([p]), InverseHysteresis([p, p])
    targets = 50e-6 * np.abs(np.sin(np.linspace(0.0, 7.0, 2000))) ** 1.3
    for y in targets:
        u = one.solve_one(float(y))
        both = two.solve(np.array([y, y]))
        assert abs(both[0] - u) <= 8 * np.finfo(float).eps * 150.0, (y, u, both)
        one.apply_one(u)
        two.apply(both)
    assert one.iterations <= 5 and two.iterations <= 5


@pytest.mark.parametrize('parabola', [False, True], ids=['ramp', 'parabola'])
def test_a_one_joint_ramp_is_the_arrays_ramp(parabola):
    """TargetRamp.at_one on floats: the arrays' arithmetic (at, velocity), to the bit
    (integer nanoseconds, the same products and sums in the same order)."""
    one, two = TargetRamp(1, parabola), TargetRamp(2, parabola)
    rng = np.random.default_rng(3)
    t = 0
    for k in range(200):
        t += int(rng.integers(1, 2_000_000))
        value = float(rng.normal(0.0, 1e-5))
        held = np.array([value, value])
        one.set(t, np.array([value]), None, held[:1])
        two.set(t, held, None, held)
        for ahead in (0, 37_000, 1_500_000, 5_000_000):
            assert one.at_one(t + ahead) == (two.at(t + ahead)[0], two.velocity(t + ahead)[0])


def test_a_parabola_through_targets_at_like_intervals_is_continued_along_it():
    """parabola: targets off one parabola, at intervals within 1.5x of each other, are
    continued along it between them, with its slope as their velocity (against the
    parabola itself); after an interval unlike the one before, along the slope from the
    last target, as ramp; a target that stops coming is held after its interval."""
    def q(t_ns):  # [m], t in ns
        t = t_ns * 1e-9
        return 4e-6 + 3e-4 * t - 2e-2 * t * t

    def dq(t_ns):  # [m/s]
        return 3e-4 - 4e-2 * t_ns * 1e-9

    ramp = TargetRamp(1, parabola=True)
    rng = np.random.default_rng(11)
    times = np.cumsum(rng.integers(900_000, 1_100_000, 40))
    for k, t in enumerate(times):
        ramp.set(int(t), np.array([q(t)]), None, np.zeros(1))
        if k < 2:
            continue
        span = int(times[k] - times[k - 1])
        for ahead in (0, 1, span // 3, span - 1, span):  # its end: the next one is due
            assert ramp.at(int(t) + ahead)[0] == pytest.approx(q(t + ahead), abs=1e-12 * 4e-6)
            assert ramp.velocity(int(t) + ahead)[0] == pytest.approx(dq(t + ahead), rel=1e-9)
    t_last, span = int(times[-1]), int(times[-1] - times[-2])
    assert ramp.at(t_last + 5 * span)[0] == ramp.at(t_last + span)[0]  # held
    assert ramp.velocity(t_last + span + 1)[0] == 0.0
    # an interval three times the last: a ramp from the last target
    late = t_last + 3 * span
    ramp.set(late, np.array([q(late)]), None, np.zeros(1))
    slope = (q(late) - q(t_last)) / (late - t_last)
    assert ramp.at(late + span)[0] == pytest.approx(q(late) + slope * span, abs=1e-15)
    assert ramp.velocity(late + span)[0] == pytest.approx(slope * 1e9, rel=1e-12)


@pytest.mark.parametrize('model', [SensorModel(), SensorModel(bandwidth_hz=300.0),
                                   SensorModel(noise_rms_m=2e-9, resolution_m=1e-10,
                                               bandwidth_hz=2000.0, seed=7)],
                         ids=['ideal', 'lag', 'lag, noise, resolution'])
def test_a_one_joint_sensor_reads_on_floats_as_on_its_array(model):
    """Sensor.read_one: read's arithmetic and noise draws, to the bit (IEEE multiply-adds
    and one normal deviate a reading either way), from a first reading through the lag's
    state; a reading on the array between keeps the two in step."""
    floats, arrays = Sensor(model, 1, 1e-4), Sensor(model, 1, 1e-4)
    x = 30e-6 * np.sin(np.arange(400) * 0.05)
    for k, value in enumerate(x):
        if k == 150:  # the servo's engage reads on the array
            floats.read(np.array([value]))
            arrays.read(np.array([value]))
            continue
        assert floats.read_one(float(value)) == arrays.read(np.array([value]))[0]
