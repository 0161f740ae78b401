"""The core over many joints: against the scalar closed forms, the reference, and itself."""
from __future__ import annotations

import math

import numpy as np
import pytest
from reference import assert_round_off, reference_held
from waves import paper_triangle

from piezo_ros.core import (BoucWen, ParameterError, PiezoStage, StageParams,
                            hysteresis_update, joint_params, replay, simulate)
from piezo_ros.core.model.commands import CommandFilter, Verdict
from piezo_ros.core.model.discretize import zoh
from piezo_ros.core.model.hysteresis import COMPILED_FROM
from piezo_ros.core.model.runner import StageRunner

JOINTS = (StageParams(alpha=0.36), StageParams(alpha=0.38, k=2.5e5, b=3000.0),
          StageParams(alpha=0.40, beta=0.05, gamma=-0.01, m=1.5))


def scalar_trace(u: np.ndarray, p: StageParams, dt: float) -> np.ndarray:
    """The scalar core of one joint, as it was: the closed forms on Python floats."""
    c = zoh(p.m, p.b, p.k, dt)
    x = v = z = u_prev = 0.0
    out = []
    for value in u.tolist():
        z = hysteresis_update(z, value - u_prev, p.alpha * p.d, p.beta, p.gamma)
        u_prev = value
        out.append(x)
        f = p.k * (p.d * value - z) + p.f_ext
        x, v = c.p00 * x + c.p01 * v + c.g0 * f, c.p10 * x + c.p11 * v + c.g1 * f
    return np.array(out)


def voltages(n: int, seed: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([paper_triangle(100.0, 1e-3)[:n], rng.uniform(-20.0, 120.0, n),
                     np.repeat(rng.uniform(0.0, 100.0, n // 50 + 1), 50)[:n]], axis=1)


FORMS = {'float': float, 'numpy scalar': np.float64, '0-d array': np.array,
         'array of one': lambda value: np.array([value]), 'list of one': lambda value: [value]}


@pytest.mark.parametrize('form', FORMS)
@pytest.mark.parametrize('dt, p', [(1e-4, StageParams()), (1e-3, JOINTS[2])])
def test_one_joint_equals_the_scalar_core(dt, p, form):
    """simulate, apply/advance and step with the voltage in each form a caller may hold it
    (the stage takes one joint's floats by a path of its own)."""
    u = paper_triangle(90.0, dt, cycles=2)
    want = scalar_trace(u, p, dt)
    got = simulate(u, dt, p).displacement
    stage, other = PiezoStage(p, dt), PiezoStage(p, dt)
    stepped, by_step = [], []
    for value in u.tolist():
        command = FORMS[form](value)
        stage.apply(command)
        stepped.append(stage.x[0])
        stage.advance()
        by_step.append(other.x[0])
        other.step(command)
    peak = np.max(np.abs(want))
    assert np.max(np.abs(got - want)) <= 1e-13 * peak
    assert np.max(np.abs(np.array(stepped) - want)) <= 1e-13 * peak
    assert by_step == stepped and other.state == stage.state  # step = apply + advance
    held = stage.state
    command = np.array([12.5])
    stage.apply(command)
    command[0] = 99.0  # the stage holds a copy, and a state taken before stays as it was
    assert stage.u[0] == 12.5 and held.u[0] == u[-1] and held.z[0] != stage.z[0]


def test_three_joints_equal_three_independent_references():
    u = voltages(300)
    res = simulate(u, 1e-3, JOINTS)
    assert res.displacement.shape == (300, 3)
    for j, p in enumerate(JOINTS):
        ref = reference_held(u[:, j], 1e-3, p)
        assert np.max(np.abs(res.displacement[:, j] - ref)) <= 1e-8 * np.max(np.abs(ref))
        # the same trace path at another array size: SIMD kernels may differ in the last bit
        assert_round_off(res.displacement[:, j], simulate(u[:, j], 1e-3, p).displacement,
                         ulps=64)


def test_joints_sharing_their_mechanics_apart_equal_each_alone():
    """The linear stage is worked per (m, b, k): here joints 0 and 2 share theirs, joint 1
    between them not. To round-off: a matrix product sums in an order that follows its size."""
    u = voltages(300)
    joints = (JOINTS[0], JOINTS[1], StageParams(alpha=0.40))
    res = simulate(u, 1e-3, joints)
    for j, p in enumerate(joints):
        alone = simulate(u[:, j], 1e-3, p)
        assert_round_off(res.hysteresis[:, j], alone.hysteresis)
        for got, want in ((res.displacement, alone.displacement),
                          (res.velocity, alone.velocity)):
            np.testing.assert_allclose(got[:, j], want, rtol=0,
                                       atol=1e-14 * np.max(np.abs(want)))


def test_one_voltage_column_drives_every_joint_alike():
    """(samples,) against three joints: each as if driven alone by the same samples."""
    u = voltages(300)[:, 1]
    res = simulate(u, 1e-3, JOINTS)
    assert res.displacement.shape == res.voltage.shape == (300, 3)
    for j, p in enumerate(JOINTS):
        alone = simulate(u, 1e-3, p)
        np.testing.assert_array_equal(res.voltage[:, j], u)
        assert_round_off(res.hysteresis[:, j], alone.hysteresis)
        np.testing.assert_allclose(res.displacement[:, j], alone.displacement, rtol=0,
                                   atol=1e-14 * np.max(np.abs(alone.displacement)))


def test_per_step_over_joints_equals_the_trace():
    u = voltages(400)
    res = simulate(u, 1e-3, JOINTS)
    stage = PiezoStage(JOINTS, 1e-3)
    xs, zs = [], []
    for row in u:
        stage.apply(row)
        xs.append(stage.x.copy())
        zs.append(stage.z.copy())
        stage.advance()
    np.testing.assert_allclose(xs, res.displacement, rtol=0,
                               atol=1e-13 * np.max(np.abs(res.displacement)))
    np.testing.assert_allclose(zs, res.hysteresis, rtol=0,
                               atol=1e-13 * np.max(np.abs(res.hysteresis)))


@pytest.mark.parametrize('beta, gamma', [(0.0335, 0.0295), (0.03, 0.03), (0.02, -0.02),
                                         (0.0, 0.0), (0.05, 0.0)])
def test_vector_hysteresis_equals_the_scalar_update(beta, gamma):
    """Both the exp form and the series fallback (a decay rate of 0), across zero crossings;
    the path at every sample: reversals at every step, long runs that cross zero inside
    (found by bisection), holds."""
    rng = np.random.default_rng(11)
    du = rng.normal(0.0, 25.0, size=(200, 4))
    du[40:90], du[90:150], du[150:160], du[170:180, 1] = 3.0, -4.0, 0.0, 0.0
    ad = np.array([3.4e-7, 1e-7, 5e-7, 0.0])
    model = BoucWen(ad, [beta] * 4, [gamma] * 4)
    z = np.array([0.0, -2e-6, 3e-6, 1e-6])
    want = z.copy()
    rows = []
    for step in du:
        z = model.update(z, step)
        want = np.array([hysteresis_update(want[j], step[j], ad[j], beta, gamma)
                         for j in range(4)])
        np.testing.assert_allclose(z, want, rtol=1e-12, atol=1e-24)
        rows.append(want)
    path = model.path(np.cumsum(du, axis=0) + 7.0, np.full(4, 7.0),
                      np.array([0.0, -2e-6, 3e-6, 1e-6]))
    np.testing.assert_allclose(path, rows, rtol=1e-11, atol=1e-20)
    one = BoucWen(ad[1:2], [beta], [gamma]).path(np.cumsum(du[:, 1:2], axis=0) + 7.0, 7.0,
                                                 -2e-6)
    assert_round_off(one[:, 0], path[:, 1])  # alone as beside others


@pytest.mark.parametrize('case', ['all away', 'all towards', 'all cross', 'some cross',
                                  'mixed', 'held'])
def test_vector_hysteresis_on_one_branch_for_all_joints(case):
    """An update of many joints (one compiled loop) on every branch and across zero: each
    case against the float form joint by joint, and against each joint alone."""
    n = COMPILED_FROM + 6
    p = [StageParams(alpha=a, gamma=g) for a, g in zip(np.linspace(0.3, 0.4, n),
                                                       np.linspace(-0.03, 0.03, n))]
    ad = np.array([q.alpha * q.d for q in p])
    model = BoucWen(ad, [q.beta for q in p], [q.gamma for q in p])
    rng = np.random.default_rng(5)
    z = rng.uniform(0.5e-6, 4e-6, n) * rng.choice([-1.0, 1.0], n)
    w = rng.uniform(0.5, 2.0, n)
    du = {'all away': w * np.sign(z), 'all towards': -w * np.sign(z),
          'all cross': -400.0 * w * np.sign(z), 'mixed': w,
          'some cross': -np.where(np.arange(n) % 3, 1.0, 400.0) * w * np.sign(z),
          'held': np.zeros(n)}[case]
    want = [hysteresis_update(z[j], du[j], ad[j], p[j].beta, p[j].gamma) for j in range(n)]
    crossed = np.sign(want) != np.sign(z)
    assert crossed.all() if case == 'all cross' else crossed.any() == (case == 'some cross')
    got = model.update(z, du)
    for j in range(n):  # the compiled loop (its own expm1) against math's, a few ulp apart
        assert_round_off(want[j], got[j], ulps=8, scale=abs(z[j]) + abs(got[j]))
    alone = [BoucWen(ad[j:j + 1], [p[j].beta], [p[j].gamma]).update_one(z[j], du[j])
             for j in range(n)]
    assert alone == want  # one joint and the scalar update: the same float form


def test_a_joint_s_path_does_not_depend_on_the_joints_beside_it():
    """Alone, a triangle's few zero crossings of z are searched one by one; beside 39 other
    joints, all at once by bisection: the same samples, the same numbers to round-off."""
    p = StageParams()
    u = np.concatenate([paper_triangle(100.0, 1e-4, cycles=2), 40.0 - paper_triangle(
        70.0, 1e-4, f=2.0)])
    alone = BoucWen([p.alpha * p.d], [p.beta], [p.gamma]).path(u.reshape(-1, 1), 5.0, -1e-6)
    many = BoucWen([p.alpha * p.d] * 40, [p.beta] * 40, [p.gamma] * 40).path(
        np.repeat(u.reshape(-1, 1), 40, axis=1), 5.0, -1e-6)
    assert np.any(np.diff(np.sign(alone[:, 0])) != 0)
    assert_round_off(many, np.repeat(alone, 40, axis=1))
    shared = BoucWen([p.alpha * p.d], [p.beta], [p.gamma]).path(  # one set for all columns
        np.repeat(u.reshape(-1, 1), 40, axis=1), 5.0, -1e-6)
    assert_round_off(shared, many)
    z, before, want = -1e-6, 5.0, []
    for value in u.tolist():
        z = hysteresis_update(z, value - before, p.alpha * p.d, p.beta, p.gamma)
        before = value
        want.append(z)
    np.testing.assert_allclose(alone[:, 0], want, rtol=0, atol=1e-12 * np.max(np.abs(want)))


def test_a_held_joint_keeps_its_state_exactly():
    stage = PiezoStage(JOINTS)
    stage.apply([50.0, 60.0, 70.0])
    before = stage.z.copy()
    stage.apply([80.0, 60.0, 70.0])
    assert stage.z[1:].tolist() == before[1:].tolist()


def test_joint_parameters_name_the_joint_and_check_lengths():
    values = StageParams().as_dict()
    assert [p.alpha for p in joint_params(values | {'alpha': [0.3, 0.4]}, ['a', 'b'])] == [
        0.3, 0.4]
    with pytest.raises(ParameterError, match="joint 'b': m must be > 0"):
        joint_params(values | {'m': [1.0, -1.0]}, ['a', 'b'])
    with pytest.raises(ParameterError, match='alpha has 3 values for 2 joint'):
        joint_params(values | {'alpha': [0.3, 0.4, 0.5]}, ['a', 'b'])
    with pytest.raises(ParameterError, match='must be a number or 2 numbers'):
        joint_params(values | {'k': True}, ['a', 'b'])


def test_command_filter_refuses_whole_with_reasons_and_clamps_per_joint():
    f = CommandFilter(['x', 'y', 'z'], [-10.0, 0.0, 0.0], [100.0, 50.0, 150.0])
    assert f.per_joint([1.0, 2.0]).reason == "2 values for the 3 joints ['x', 'y', 'z']"
    nan = f.per_joint([1.0, math.nan, 2.0])
    assert nan.verdict is Verdict.REJECTED and "['y']" in nan.reason
    assert 'unknown joint' in f.by_name(['x', 'q'], [1.0, 2.0]).reason
    assert 'named twice' in f.by_name(['x', 'x'], [1.0, 2.0]).reason
    clamped = f.per_joint([1e308, 60.0, -1e308])
    assert clamped.verdict is Verdict.CLAMPED and clamped.voltage.tolist() == [100.0, 50.0, 0.0]
    named = f.by_name(['z', 'x'], [200.0, 5.0])
    assert named.voltage.tolist() == [150.0, 5.0] and named.joints.tolist() == [2, 0]
    assert dict(f.counts) == {'wrong_length': 1, 'non_finite': 1, 'unknown_joint': 1,
                              'duplicate_joint': 1, 'clamped': 2}
    assert f.rejected == 4 and f.clamped == 2


def test_replay_of_the_runner_s_timeline_gives_its_states():
    runner = StageRunner(PiezoStage(JOINTS), 1_000_000)
    runner.start(7_000_000_000)
    rng = np.random.default_rng(2)
    samples, states = [], []
    for k in range(1, 200):
        if k % 3:
            runner.command(7_000_000_000 + k * 1_000_000 - int(rng.integers(1, 999_999)),
                           rng.uniform(0.0, 120.0, 3))
        if k == 120:
            runner.reset()
        if k % 7 == 0:
            runner.command(7_000_000_000 + k * 1_000_000 - 1, [5.0], np.array([1]))
        runner.advance_to(7_000_000_000 + k * 1_000_000 + 400_000)
        samples.append(runner.t_ns)
        states.append(runner.stage.x.copy())
    events = runner.take_applied()
    assert sum(e.rest for e in events) == 2  # start and reset
    got = replay(JOINTS, events, np.array(samples)).displacement
    np.testing.assert_allclose(got, states, rtol=0, atol=1e-13 * np.max(np.abs(states)))
    with pytest.raises(ParameterError, match='no return to rest'):
        replay(JOINTS, [e for e in events if not e.rest], np.array(samples))


def test_a_stage_of_many_joints_steps_as_each_joint_alone():
    """From COMPILED_FROM joints on, apply and advance run in compiled loops: each joint's
    states over new voltages, held steps and partial steps are its one-joint stage's (the
    closed forms on floats) to round-off, with mechanics, hysteresis and f_ext per joint."""
    n = COMPILED_FROM + 6
    rng = np.random.default_rng(11)
    params = [StageParams(alpha=float(rng.uniform(0.3, 0.45)), beta=0.03 + 0.02 * (j % 3),
                          gamma=float(rng.uniform(-0.02, 0.02)), k=2.5e5 + 1e3 * (j % 7),
                          f_ext=0.5 * (j % 2)) for j in range(n)]
    many = PiezoStage(params, 1e-3)
    alone = [PiezoStage(p, 1e-3) for p in params]
    for i, row in enumerate(rng.uniform(-20.0, 120.0, (200, n))):
        many.apply(row)
        for stage, value in zip(alone, row.tolist()):
            stage.apply(value)
        if i % 3 == 0:
            many.advance_by(3.3e-4)
            for stage in alone:
                stage.advance_by(3.3e-4)
        else:
            many.advance(2 if i % 3 == 1 else 1)
            for stage in alone:
                stage.advance(2 if i % 3 == 1 else 1)
    for field in 'xvz':
        want = np.array([getattr(stage, field).item() for stage in alone])
        scale = np.max(np.abs(want))
        assert np.max(np.abs(getattr(many, field) - want)) <= 1e-12 * scale, field
