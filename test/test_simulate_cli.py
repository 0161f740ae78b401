"""`piezo_simulate`: a parameter file's prediction for a voltage, as the stage makes it."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.core import PiezoStage, StageParams

REPO = Path(__file__).resolve().parents[1]
PARAMS = StageParams(b=5200.0, k=2.6e5, d=1.1e-6, alpha=0.32, beta=0.04, gamma=0.015,
                     f_ext=0.0)
OTHER = StageParams(alpha=0.45, beta=0.05, gamma=0.02)


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'piezo_ros.cli.simulate', *args], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def params_file(path: Path, joints: dict[str, StageParams]) -> Path:
    """A --params-file as piezo_identify writes one: the wildcard section, one value per
    parameter, or a list per joint with joint_names."""
    lines = ['/**:', '  ros__parameters:']
    names = list(joints)
    if len(names) > 1:
        lines.append('    joint_names: [' + ', '.join(f"'{n}'" for n in names) + ']')
    for field in ('m', 'b', 'k', 'd', 'alpha', 'beta', 'gamma', 'f_ext'):
        values = [repr(float(getattr(p, field))) for p in joints.values()]
        text = values[0] if len(values) == 1 else '[' + ', '.join(values) + ']'
        lines.append(f'    {field}: {text}')
    path.write_text('\n'.join(lines) + '\n')
    return path


def drive(dt: float, seconds: float) -> np.ndarray:
    """From 0 V: triangles of changing amplitude with a random walk on top."""
    t = np.arange(int(round(seconds / dt))) * dt
    u = 90.0 * np.abs(((t * 1.3) % 2.0) - 1.0) * (1.0 - 0.3 * np.sin(t))
    walk = np.cumsum(np.random.default_rng(4).normal(0.0, 0.3, t.size))
    u = u + walk - walk[0]
    u[0] = 0.0
    return u


def write_input(path: Path, t: np.ndarray, u: np.ndarray, extra: bool = True) -> Path:
    header = 'time_s,voltage_v' + (',note' if extra else '')
    rows = [f'{a!r},{b!r}' + (',7' if extra else '') for a, b in zip(t.tolist(), u.tolist())]
    path.write_text(header + '\n' + '\n'.join(rows) + '\n')
    return path


@pytest.mark.parametrize('joint', [None, 'y'])
def test_a_held_input_gives_the_stage_s_displacement(tmp_path, joint):
    """The stage stepped on floats (apply, then advance one period) from rest: its
    displacement at each sample's instant, before the sample's voltage moves it."""
    dt = 5e-4
    u = drive(dt, 3.0)
    t = 12.5 + np.arange(u.size) * dt  # the recording's own clock
    p = PARAMS if joint is None else OTHER
    joints = {'piezo': PARAMS} if joint is None else {'x': PARAMS, 'y': OTHER, 'z': PARAMS}
    out = tmp_path / 'out.csv'
    proc = run(str(params_file(tmp_path / 'p.yaml', joints)),
               str(write_input(tmp_path / 'in.csv', t, u)), '--out', str(out),
               '--input-hold', 'zoh', *(['--joint', joint] if joint else []))
    assert proc.returncode == 0, proc.stderr
    got = np.loadtxt(out, delimiter=',', skiprows=1)
    header = out.read_text().splitlines()[0]
    assert header == 'time_s,voltage_v,displacement_m'
    stage = PiezoStage(p, dt)
    want = [0.0]
    for value in u[:-1].tolist():
        want.append(float(stage.step(value)[0]))
    want = np.array(want)
    assert np.array_equal(got[:, 0], t) and np.array_equal(got[:, 1], u)
    assert np.max(np.abs(got[:, 2] - want)) <= 1e-9 * np.ptp(want)


@pytest.mark.parametrize('p', [
    StageParams(alpha=0.5, beta=0.01, gamma=0.004, d_quadratic=2e-10, sensor_offset=-1.2e-6,
                creep_gains=(4e-8, 1e-7), creep_time_constants_s=(0.02, 0.4)),
    StageParams(d=1.1e-6, sensor_offset=3e-7, creep_gains=(5e-8,),
                creep_time_constants_s=(0.1,), hysteresis='prandtl_ishlinskii',
                pi_thresholds=(3.0, 12.0, 30.0), pi_weights=(1e-7, 2e-7, 1e-7))],
    ids=['creeping Bouc-Wen', 'Prandtl-Ishlinskii'])
def test_a_real_stage_s_model_gives_the_stage_s_position(tmp_path, p):
    """A file of the real stage's models, as piezo_identify writes it: the stage's measured
    position (creep and sensor offset included) at each sample, held."""
    from piezo_ros.core.identify.report import params_yaml
    dt = 5e-4
    u = drive(dt, 2.0)
    t = np.arange(u.size) * dt
    path = tmp_path / 'p.yaml'
    path.write_text(params_yaml([p], None, ['a recording']))
    out = tmp_path / 'out.csv'
    proc = run(str(path), str(write_input(tmp_path / 'in.csv', t, u)), '--out', str(out),
               '--input-hold', 'zoh')
    assert proc.returncode == 0, proc.stderr
    got = np.loadtxt(out, delimiter=',', skiprows=1)[:, 2]
    stage = PiezoStage(p, dt)
    want = [p.sensor_offset]
    for value in u[:-1].tolist():
        want.append(float(stage.step(value)[0]))
    assert np.max(np.abs(got - np.array(want))) <= 1e-9 * np.ptp(want)


def test_a_continuous_drive_is_followed_between_its_samples(tmp_path):
    """The default linear hold against the stage stepped 50 times finer on the same drive
    joined linearly: what a held input leaves out (half a sample of lag, 1.6e-3 of range
    here) is gone, to what the stepping leaves out of the ramp (half a fine step)."""
    dt, fine = 1e-3, 50
    t = np.arange(2001) * dt
    u = 80.0 * np.abs(np.sin(np.pi * t))
    out = tmp_path / 'out.csv'
    proc = run(str(params_file(tmp_path / 'p.yaml', {'piezo': PARAMS})),
               str(write_input(tmp_path / 'in.csv', t, u, extra=False)), '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    got = np.loadtxt(out, delimiter=',', skiprows=1)[:, 2]
    stage = PiezoStage(PARAMS, dt / fine)
    u_fine = np.interp(np.arange(t.size * fine - fine + 1) * dt / fine, t, u)
    want = [0.0]
    for i, value in enumerate(u_fine[:-1].tolist()):
        x = stage.step(value)[0]
        if (i + 1) % fine == 0:
            want.append(float(x))
    assert np.max(np.abs(got - np.array(want))) <= 1e-4 * np.ptp(want)


@pytest.mark.parametrize('case, reason', [
    ('no_params', 'p.yaml: not a parameter file piezo_stage reads'),
    ('bad_params', "beta must be >= |gamma|"),
    ('two_joints', 'choose one with --joint'),
    ('unknown_joint', "no joint 'w'"),
    ('no_input', 'in.csv: cannot be read'),
    ('nan', 'holds NaN or Inf'),
    ('backwards', 'time does not increase'),
    ('off_grid', 'not on a uniform grid (sample 40'),
    ('gap', 'samples are missing'),
    ('huge', 'a voltage of 1e+308 V at sample 7'),
    ('columns', 'no column voltage_v'),
    ('exists', 'exists already')])
def test_bad_input_is_refused_in_one_line_with_exit_2_and_nothing_written(tmp_path, case,
                                                                          reason):
    dt = 1e-3
    t, u = np.arange(100) * dt, 50.0 * np.abs(np.sin(np.arange(100) * 0.05))
    joints = {'piezo': PARAMS}
    if case == 'nan':
        u[30] = np.nan
    elif case == 'backwards':
        t[50] = t[49]
    elif case == 'off_grid':
        t[40] += 0.4 * dt
    elif case == 'gap':
        t[60:] += dt
    elif case == 'huge':
        u[7] = 1e308
    elif case in ('two_joints', 'unknown_joint'):
        joints = {'x': PARAMS, 'y': OTHER}
    params = params_file(tmp_path / 'p.yaml', joints)
    if case == 'no_params':
        params.write_text('not: [a, parameter file')
    elif case == 'bad_params':
        params.write_text(params.read_text().replace('gamma: 0.015', 'gamma: 0.5'))
    source = write_input(tmp_path / 'in.csv', t, u)
    if case == 'no_input':
        source.unlink()
    elif case == 'columns':
        source.write_text(source.read_text().replace('voltage_v', 'U'))
    out = tmp_path / 'out' / 'x.csv'
    if case == 'exists':
        out.parent.mkdir()
        out.write_text('mine')
    proc = run(str(params), str(source), '--out', str(out),
               *(['--joint', 'w'] if case == 'unknown_joint' else []))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and reason in lines[0], proc.stderr
    if case == 'exists':
        assert out.read_text() == 'mine'
    else:
        assert not (tmp_path / 'out').exists()
