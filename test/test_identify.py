"""`piezo_identify`: the fitting simulator against independent references, the fit's
accuracy and honesty on synthetic recordings, bags through the nodes, and bad input."""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from piezo_ros.core import StageParams, replay
from piezo_ros.core.analysis.experiment import timeline
from piezo_ros.core.bag import BagWriter, read_joint_states
from piezo_ros.core.identify import fit as fit_module
from piezo_ros.core.identify.data import read_bag, read_csv
from piezo_ros.core.identify.fit import FitError, Record, fit, rms_percent
from piezo_ros.core.identify.simulate import Events, Sampled, displacement
from piezo_ros.core.model.runner import Applied
from piezo_ros.core.model.stage import simulate
from lockstep_bags import record
from reference import reference_held, triangles_recorded

REPO = Path(__file__).resolve().parents[1]
# parameters other than Table 1, so that a fit returning the defaults fails
STAGES = {
    'stiffer': StageParams(b=5200.0, k=2.6e5, d=1.1e-6, alpha=0.32, beta=0.04, gamma=0.02),
    'softening': StageParams(b=3900.0, k=3.4e5, d=7.5e-7, alpha=0.45, beta=0.028,
                             gamma=-0.012),
}
SHARP = ('d', 'alpha', 'beta', 'gamma', 'b/k')


def true_value(p: StageParams, name: str) -> float:
    return p.b / p.k if name == 'b/k' else getattr(p, name)


def relative_errors(result, p: StageParams) -> dict[str, float]:
    return {n: abs(result.value(n) / true_value(p, n) - 1.0) for n in SHARP + ('b', 'k')}


def write_csv(path: Path, t, u, x, header=('time_s', 'voltage_v', 'displacement_m'),
              scale=(1.0, 1.0, 1.0)) -> Path:
    with open(path, 'w', newline='') as stream:
        w = csv.writer(stream)
        w.writerow(header)
        for row in zip(t / scale[0], u / scale[1], x / scale[2]):
            w.writerow([repr(float(v)) for v in row])
    return path


def identify(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'piezo_ros.cli.identify', *args], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


# --- the simulator the fit runs --------------------------------------------------------

def test_linear_hold_equals_radau_on_a_continuous_drive():
    """The continuous piecewise-linear drive at 2 kHz: within 1e-9 of range of Radau."""
    p = STAGES['softening']
    t, u, x = triangles_recorded(p, 2000.0, amplitudes=(90.0, 40.0))
    ours = displacement(p, Sampled(u, 1 / 2000.0, 'linear'))
    assert np.max(np.abs(ours - x)) <= 1e-9 * np.ptp(x)
    held = displacement(p, Sampled(u, 1 / 2000.0, 'zoh'))
    assert np.max(np.abs(held - x)) > 1e-4 * np.ptp(x)  # half a sample: the hold matters


def test_zero_order_hold_equals_lsoda_on_held_samples():
    p = STAGES['stiffer']
    u = np.concatenate([np.linspace(0, 70, 300), np.linspace(70, 10, 200), np.full(50, 10.0)])
    x = reference_held(u, 1e-3, p)
    ours = displacement(p, Sampled(u, 1e-3, 'zoh'))
    assert np.max(np.abs(ours - x)) <= 1e-9 * np.ptp(x)


def test_events_at_arbitrary_instants_equal_the_stage_replay():
    """Commands between grid points, several in one step, one on a grid instant, gaps in the
    samples: the same as stepping the stage through them (core.replay)."""
    rng = np.random.default_rng(4)
    p = STAGES['softening']
    dt_ns = 1_000_000
    t_ns = rng.integers(0, 400 * dt_ns, 600)
    t_ns[10] = 50 * dt_ns  # on a sample instant: acts after that sample
    t_ns.sort()
    volts = np.cumsum(rng.normal(0.0, 4.0, t_ns.size)) + 30.0
    events = [Applied(-3 * dt_ns // 2, np.array([0.0]), rest=True)] + [
        Applied(int(t), np.array([v])) for t, v in zip(t_ns, volts)]
    samples = np.flatnonzero(rng.random(420) < 0.8)  # a tick now and then catches up
    want = replay([p], events, samples * dt_ns).displacement[:, 0]
    ours = displacement(p, Events(np.array([e.t_ns for e in events]) * 1e-9,
                                  np.array([e.voltage[0] for e in events]), 0.0, 1e-3,
                                  samples))
    assert np.max(np.abs(ours - want)) <= 1e-12 * np.ptp(want)


def test_zoh_samples_equal_the_core_simulate():
    p = STAGES['stiffer']
    u = 50.0 + 40.0 * np.sin(np.linspace(0.0, 12.0, 3000)) ** 3
    u[0] = 0.0
    want = simulate(u, 2e-4, [p]).displacement
    ours = displacement(p, Sampled(u, 2e-4, 'zoh'))
    assert np.max(np.abs(ours - want)) <= 1e-12 * np.ptp(want)


# --- the fit ------------------------------------------------------------------------

@pytest.fixture(scope='module')
def recorded_10khz():
    """The issue's case: 10 kHz, 5 cycles of changing amplitude, 5 nm RMS noise."""
    p = STAGES['stiffer']
    return p, triangles_recorded(p, 10000.0, noise_m=5e-9, seed=1)


def test_fit_of_a_10khz_recording_with_5nm_noise(recorded_10khz):
    """d, alpha, beta, gamma, b/k within 0.5 %, b and k within 2 %, and each 1-sigma covers
    its true error within 3 sigma."""
    p, (t, u, x) = recorded_10khz
    result = fit([Record('r', Sampled(u, 1e-4), x, t, u)])
    errors = relative_errors(result, p)
    assert all(errors[n] <= 0.005 for n in SHARP), errors
    assert errors['b'] <= 0.02 and errors['k'] <= 0.02, errors
    for n in SHARP + ('b', 'k'):
        assert abs(result.value(n) - true_value(p, n)) <= 3.0 * result.sigma[n], n
    assert 4.5e-9 < result.noise_m < 5.5e-9
    assert result.correlation[('b', 'k')] > 0.999  # the valley the report speaks of
    assert result.rms['r'] < 0.01


@pytest.mark.parametrize('stage', sorted(STAGES))
def test_fit_of_a_1khz_recording_with_10nm_noise(stage):
    p = STAGES[stage]
    t, u, x = triangles_recorded(p, 1000.0, noise_m=10e-9, seed=2)
    result = fit([Record('r', Sampled(u, 1e-3), x, t, u)])
    errors = relative_errors(result, p)
    assert all(errors[n] <= 0.01 for n in SHARP), errors


@pytest.mark.parametrize('stage', sorted(STAGES))
def test_fit_of_noiseless_data_returns_the_parameters(stage):
    p = STAGES[stage]
    t, u, x = triangles_recorded(p, 2000.0, amplitudes=(100.0, 50.0, 80.0))
    result = fit([Record('r', Sampled(u, 5e-4), x, t, u)])
    errors = relative_errors(result, p)
    assert max(errors.values()) <= 1e-4, errors


@pytest.mark.parametrize('stage', sorted(STAGES))
def test_a_joint_fit_of_80_and_100_volts_predicts_90_volts(stage):
    """Five cycles of one amplitude each: the slow data that once let the solver trade the
    fast pole for the hysteresis (b/m -> inf, gamma 28 % off)."""
    p = STAGES[stage]
    records = {}
    for a in (80.0, 90.0, 100.0):
        t, u, x = triangles_recorded(p, 1000.0, amplitudes=(a,) * 5, noise_m=5e-9, seed=int(a))
        records[a] = Record(f'{a:g} V', Sampled(u, 1e-3), x, t, u)
    result = fit([records[80.0], records[100.0]])
    errors = relative_errors(result, p)
    assert all(errors[n] <= 0.005 for n in SHARP), errors
    assert rms_percent(result.params, records[90.0]) <= 0.2
    assert rms_percent(StageParams(), records[90.0]) > 1.0  # Table 1 would not


def test_held_parameters_stay_and_the_mass_scales_b_and_k(recorded_10khz):
    p, (t, u, x) = recorded_10khz
    record = Record('r', Sampled(u, 1e-4), x, t, u)
    held = fit([record], fixed={'gamma': 0.021, 'f_ext': 0.0})
    assert held.params.gamma == 0.021 and held.params.f_ext == 0.0
    assert 'gamma' not in held.sigma
    heavier = fit([record], mass=4.34)  # b/m and k/m are what the data see
    assert heavier.params.b / 4.34 == pytest.approx(p.b / p.m, rel=0.02)
    assert heavier.params.k / 4.34 == pytest.approx(p.k / p.m, rel=0.02)


def test_a_solver_that_runs_out_of_evaluations_says_so(recorded_10khz, monkeypatch):
    p, (t, u, x) = recorded_10khz
    monkeypatch.setattr(fit_module, 'MAX_EVALUATIONS', 3)
    with pytest.raises(FitError, match='did not converge'):
        fit([Record('r', Sampled(u[::10], 1e-3), x[::10], t[::10], u[::10])])


# --- the command --------------------------------------------------------------------

def test_csv_command_with_other_columns_and_units(tmp_path, recorded_10khz):
    """Columns named otherwise, in ms and um: the same classical fit as in SI, a params file
    the stage reads, a report, a figure, progress on stderr; the same input gives the same
    output."""
    p, (t, u, x) = recorded_10khz
    path = write_csv(tmp_path / 'lab.csv', t[::5], u[::5], x[::5],
                     header=('t [ms]', 'U', 'x [um]'), scale=(1e-3, 1.0, 1e-6))
    outputs = []
    for run in ('a', 'b'):
        proc = identify(str(path), '--columns', 't [ms],U,x [um]', '--time-unit', 'ms',
                        '--displacement-unit', 'um', '--model', 'classical',
                        '--out', str(tmp_path / run / 'p.yaml'))
        assert proc.returncode == 0, proc.stderr
        assert 'iteration 3, RMS residual' in proc.stderr
        outputs.append((tmp_path / run / 'p.yaml').read_text())
    assert outputs[0] == outputs[1]
    values = yaml.safe_load(outputs[0])['/**']['ros__parameters']
    assert all(isinstance(v, float) for v in values.values())
    assert values['alpha'] == pytest.approx(p.alpha, rel=0.005)
    assert values['d'] == pytest.approx(p.d, rel=0.005)
    report = (tmp_path / 'a' / 'p.md').read_text()
    assert '| alpha | 0.3' in report and 'only b/m and k/m are seen' in report
    assert (tmp_path / 'a' / 'p.png').stat().st_size > 10_000


@pytest.mark.parametrize('case, reason', [
    ('nan', 'holds NaN or Inf'),
    ('backwards', 'time does not increase at sample 300 (0.299 then 0.299)'),
    ('short', 'too few to fit'), ('constant', 'the voltage is constant'),
    ('text', 'is not 3 numbers'), ('columns', 'no column'),
    ('missing', 'no such file'), ('uneven', 'not on a uniform grid'),
    ('one_late', 'not on a uniform grid (sample 250, at 0.2503 s'),
    ('huge_voltage', 'a voltage of 1e+308 V at sample 250, beyond 1e+06 V'),
    ('huge_displacement', 'a displacement of -2 m at sample 250, beyond 1 m')])
def test_bad_csv_is_refused_in_one_line_with_exit_2(tmp_path, case, reason):
    t = np.arange(500) * 1e-3
    u = 80.0 * np.abs(np.sin(t * 3))
    x = 9e-7 * u
    path = tmp_path / 'in.csv'
    if case == 'nan':
        x[200] = np.nan
    elif case == 'backwards':
        t[300] = t[299]
    elif case == 'short':
        t, u, x = t[:50], u[:50], x[:50]
    elif case == 'constant':
        u[:] = 80.0
    elif case == 'uneven':
        t[100:] += 4e-4
    elif case == 'one_late':  # beyond a clock's jitter: a sample taken late
        t[250] += 3e-4
    elif case == 'huge_voltage':  # finite: it overflowed the fit into a traceback
        u[250] = 1e308
    elif case == 'huge_displacement':
        x[250:260] = -2.0
    if case != 'missing':
        write_csv(path, t, u, x, header=('time_s', 'voltage_v',
                                         'x_m' if case == 'columns' else 'displacement_m'))
    if case == 'text':
        path.write_text(path.read_text().replace('\n0.2', '\n0.2e', 1))
    proc = identify(str(path), '--out', str(tmp_path / 'out' / 'p.yaml'))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and reason in lines[0] and str(path) in lines[0], proc.stderr
    assert not (tmp_path / 'out').exists()


def test_a_real_recording_s_jittered_clock_is_read_on_its_least_squares_grid():
    """The real stage's timestamps (a 0.2 ms grid, about 1e-8 s of jitter) were refused:
    the grid came from the first interval, and sample 4999 sat 0.5 of it off."""
    record = read_csv(REPO / 'test' / 'data' / 'real_stage_train.csv')
    t = np.loadtxt(REPO / 'test' / 'data' / 'real_stage_train.csv', delimiter=',',
                   skiprows=1, usecols=0)
    assert record.excitation.dt_s == pytest.approx(2e-4, rel=1e-8)
    assert np.max(np.abs(record.time_s - (t - t[0]))) < 1e-7
    assert record.voltage.size == 30_000


@pytest.mark.parametrize('jitter', [0.0, 0.09])
def test_a_grid_with_jitter_up_to_a_tenth_of_a_period_is_fitted_to_all_samples(
        tmp_path, recorded_10khz, jitter):
    """Every sample's time off its grid by up to 0.09 of a period, and the grid's origin
    and period not round: the period is found to far better than the jitter."""
    _, (t, u, x) = recorded_10khz
    dt = 5.0 * (t[1] - t[0]) * (1.0 + 3e-7)
    n = t[::5].size
    noisy = 0.37 + np.arange(n) * dt + jitter * dt * np.random.default_rng(2).uniform(-1, 1, n)
    record = read_csv(write_csv(tmp_path / 'in.csv', noisy, u[::5], x[::5]))
    assert record.excitation.dt_s == pytest.approx(dt, rel=max(jitter, 1e-9) * 1e-4)


def test_a_real_recording_by_default_compares_the_models_and_simulates_the_choice(tmp_path):
    """auto on the real stage's recording: progress on stderr, a report comparing the three
    candidates, a params file whose model piezo_simulate runs, and predicts the recording's
    last fifth (held back from the comparison's fits) within 0.25 % of range."""
    source = REPO / 'test' / 'data' / 'real_stage_train.csv'
    proc = identify(str(source), '--out', str(tmp_path / 'fit.yaml'))
    assert proc.returncode == 0, proc.stderr
    assert 'auto: bouc_wen_creep predicts the held-back part best' in proc.stderr
    report = (tmp_path / 'fit.md').read_text()
    for model in ('| bouc_wen |', '| bouc_wen_creep |', '| prandtl_ishlinskii |'):
        assert model in report
    assert 'b/m is held' in report
    values = yaml.safe_load((tmp_path / 'fit.yaml').read_text())['/**']['ros__parameters']
    assert values['hysteresis'] == 'bouc_wen' and values['creep_gains']
    assert values['voltage_min'] == -150.0  # the bipolar drive recorded, not clamped at -30 V
    sim = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.simulate',
                          str(tmp_path / 'fit.yaml'), str(source), '--out',
                          str(tmp_path / 'sim.csv')], cwd=REPO, capture_output=True,
                         text=True, timeout=300)
    assert sim.returncode == 0, sim.stderr
    measured = np.loadtxt(source, delimiter=',', skiprows=1)[:, 2]
    error = np.loadtxt(tmp_path / 'sim.csv', delimiter=',', skiprows=1)[:, 2] - measured
    last = error[int(0.8 * error.size):]
    assert 100 * np.std(last) / np.ptp(measured) <= 0.25


def test_holding_a_parameter_is_for_the_classical_model(tmp_path, recorded_10khz):
    _, (t, u, x) = recorded_10khz
    path = write_csv(tmp_path / 'in.csv', t[::10], u[::10], x[::10])
    proc = identify(str(path), '--fix', 'alpha=0.3', '--out', str(tmp_path / 'p.yaml'))
    assert proc.returncode == 2 and '--model classical' in proc.stderr
    assert not (tmp_path / 'p.yaml').exists()


def test_an_output_that_exists_is_not_overwritten(tmp_path, recorded_10khz):
    _, (t, u, x) = recorded_10khz
    path = write_csv(tmp_path / 'in.csv', t[::10], u[::10], x[::10])
    for existing in ('p.yaml', 'p.md'):
        (tmp_path / existing).write_text('mine')
        proc = identify(str(path), '--out', str(tmp_path / 'p.yaml'))
        assert proc.returncode == 2 and 'exists already' in proc.stderr
        assert (tmp_path / existing).read_text() == 'mine'
        assert sorted(p.name for p in tmp_path.iterdir()) == ['in.csv', existing]
        (tmp_path / existing).unlink()


# --- bags through the nodes ----------------------------------------------------------

TWO_JOINTS = {'joint_names': ['x', 'y'], 'b': 5000.0, 'k': 2.8e5, 'd': [1.0e-6, 8.0e-7],
              'alpha': [0.34, 0.42], 'beta': 0.04, 'gamma': [0.025, 0.01]}


@pytest.fixture(scope='module')
def two_joint_bag(tmp_path_factory) -> tuple[Path, Path]:
    """Steps (the identification preset) into a two-joint stage of non-default parameters,
    recorded in lockstep."""
    root = tmp_path_factory.mktemp('identify')
    steps = yaml.safe_load((REPO / 'config' / 'identify_steps.yaml').read_text())
    return root, record(root / 'steps', TWO_JOINTS,
                        steps['/**']['ros__parameters'])


def stage_params(joint: int) -> StageParams:
    values = {k: (v[joint] if isinstance(v, list) else v) for k, v in TWO_JOINTS.items()
              if k != 'joint_names'}
    return StageParams(**values)


@pytest.fixture(scope='module')
def round_trip(two_joint_bag) -> tuple[subprocess.CompletedProcess, Path, Path]:
    """Identify the steps bag, then record a triangle with the stage run from the fit."""
    root, bag = two_joint_bag
    proc = identify(str(bag), '--out', str(root / 'fitted.yaml'))
    if proc.returncode == 0:
        record(root / 'again', {}, {'shape': 'triangle', 'amplitude': 90.0, 'cycles': 1},
               stage_file=root / 'fitted.yaml')
    return proc, root, root / 'again'


def test_bag_round_trip_through_the_nodes(round_trip):
    """Identify each joint of a bag recorded through the nodes, run the stage with the
    fitted file, and get the same loop: the new recording equals the replay of its own
    timeline with the parameters the first stage ran with."""
    proc, root, again = round_trip
    assert proc.returncode == 0, proc.stderr
    assert 'warning' not in proc.stderr
    fitted = yaml.safe_load((root / 'fitted.yaml').read_text())['/**']['ros__parameters']
    assert fitted['joint_names'] == ['x', 'y']
    for j in range(2):
        want = stage_params(j)
        for n in SHARP + ('b', 'k'):
            got = fitted['b'][j] / fitted['k'][j] if n == 'b/k' else fitted[n][j]
            assert got == pytest.approx(true_value(want, n), rel=1e-6), (j, n)
    states = read_joint_states(again, 'joint_states')
    events = timeline(read_joint_states(again, 'applied_commands'))
    twin = replay([stage_params(0), stage_params(1)], events, states.stamps_ns)
    span = np.ptp(states.position, axis=0)
    assert np.all(np.max(np.abs(states.position - twin.displacement), axis=0) <= 1e-6 * span)


def test_a_bag_without_applied_commands_is_fitted_from_effort_with_a_warning(round_trip):
    """Without applied_commands each voltage is taken as applied half a sample before its
    sample, so the fit sees the commands' timing errors (they vary by run: the arrival
    phase, the host's jitter). It must explain the data at least as well as the true
    parameters do, and, fed the exact timeline of the original bag, predict the stage
    about as well as the true parameters predict the mistimed record."""
    _, root, bag = round_trip
    stripped = root / 'no_applied'
    with BagWriter(stripped) as writer:
        for stamp, data, schema in _raw(bag, '/joint_states'):
            writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', schema)
            writer.write('/joint_states', data, stamp)
    warnings = []
    records = read_bag(stripped, 'y', warn=warnings.append)
    assert len(records) == 1 and 'joint_states effort' in warnings[0]
    result, true = fit(records), stage_params(1)
    for n in ('d', 'alpha'):  # the gain and the loop's width hardly depend on the timing
        assert result.value(n) == pytest.approx(true_value(true, n), rel=0.02), n
    mistimed = rms_percent(true, records[0])
    assert rms_percent(result.params, records[0]) <= mistimed
    exact = read_bag(bag, 'y')[0]
    assert rms_percent(true, exact) <= 1e-8
    assert rms_percent(result.params, exact) <= 2.0 * mistimed


def _raw(bag: Path, topic: str):
    from mcap.reader import make_reader
    from piezo_ros.core.bag import bag_files
    for path in bag_files(bag):
        with open(path, 'rb') as stream:
            for schema, _c, m in make_reader(stream).iter_messages(topics=[topic]):
                yield m.log_time, m.data, schema.data.decode()


@pytest.mark.parametrize('case, reason', [
    ('joint', "no joint 'z'"), ('topic', 'no messages on /joint_states'),
    ('hold', '--input-hold applies to CSV files'), ('file', 'give its bag directory')])
def test_bad_bag_input_is_refused_with_exit_2(two_joint_bag, tmp_path, case, reason):
    _root, bag = two_joint_bag
    args = [str(bag), '--out', str(tmp_path / 'p.yaml')]
    if case == 'joint':
        args += ['--joint', 'z']
    elif case == 'topic':
        empty = tmp_path / 'other'
        with BagWriter(empty) as writer:
            writer.add_topic('/voltage', 'std_msgs/msg/Float64', 'float64 data\n')
            writer.write('/voltage', b'\x00\x01\x00\x00' + bytes(8), 1)
        args[0] = str(empty)
    elif case == 'file':
        args[0] = str(next(bag.glob('*.mcap')))
    else:
        args += ['--input-hold', 'linear']
    proc = identify(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and reason in lines[0], proc.stderr
    assert not (tmp_path / 'p.yaml').exists()


def test_csv_reader_scales_units(tmp_path):
    t = np.arange(200) * 1e-3
    u = np.linspace(0.0, 50.0, 200)
    x = 1e-6 * u
    path = write_csv(tmp_path / 'a.csv', t, u, x, scale=(1e-3, 1e-3, 1e-9))
    r = read_csv(path, units={'time': 'ms', 'voltage': 'mV', 'displacement': 'nm'})
    assert r.excitation.dt_s == pytest.approx(1e-3)
    assert np.allclose(r.voltage, u) and np.allclose(r.displacement, x)


@pytest.mark.parametrize('stage', sorted(STAGES))
def test_fit_of_steps_at_exact_instants(stage):
    """The identification preset's steps, applied between samples at known instants: the
    seed must leave out what has not settled (a step's lag once sent it to alpha = 4.7)."""
    p = STAGES[stage]
    levels = [0.0, 40.0, 80.0, 20.0, 100.0, 60.0, 90.0, 10.0, 70.0, 30.0, 50.0, 0.0] * 2
    dt_ns = 1_000_000
    t_ns = [-dt_ns // 3] + [int(100 * dt_ns * i + 0.37 * dt_ns) for i in range(len(levels))]
    events = [Applied(t_ns[0], np.array([0.0]), rest=True)] + [
        Applied(t, np.array([v])) for t, v in zip(t_ns[1:], levels)]
    samples = np.arange(100 * len(levels) + 200)
    want = replay([p], events, samples * dt_ns)
    record = Record('steps', Events(np.array(t_ns) * 1e-9, np.array([0.0] + levels), 0.0,
                                    1e-3, samples),
                    want.displacement[:, 0], samples * 1e-3, want.voltage[:, 0])
    result = fit([record])
    errors = relative_errors(result, p)
    assert max(errors.values()) <= 1e-6, errors
