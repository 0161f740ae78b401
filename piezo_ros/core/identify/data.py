"""Recordings to fit: a bag of the stage, or a CSV export of a lab's data recorder.

Each reader checks what a fit needs (finite samples, increasing and uniform time, enough
samples, a voltage that moves) and raises `InputError` with the file and the reason.
"""
from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from piezo_ros.core import names
from piezo_ros.core.bag import BagError, JointStates, read_joint_states
from piezo_ros.core.identify.fit import Record
from piezo_ros.core.identify.simulate import Events, Sampled
from piezo_ros.core.model.params import DRIVE_VOLTS_MAX, STROKE_MAX_M
from piezo_ros.core.model.runner import rest_marks

COLUMNS = ('time_s', 'voltage_v', 'displacement_m')
UNITS = {'time': {'s': 1.0, 'ms': 1e-3, 'us': 1e-6},
         'voltage': {'V': 1.0, 'mV': 1e-3, 'kV': 1e3},
         'displacement': {'m': 1.0, 'mm': 1e-3, 'um': 1e-6, 'nm': 1e-9}}
MIN_SAMPLES = 100
GRID_TOLERANCE = 0.1  # of a sample period: how far a sample time may sit off its grid


class InputError(ValueError):
    """A recording that cannot be fitted; the message names the file and the reason."""


def check_grid(where: str, t: np.ndarray, gaps: bool = True) -> tuple[float, np.ndarray]:
    """The sample period and each sample's index on a uniform grid (with gaps where gaps is
    true, else refused), the grid fitted to every sample by least squares: a data
    recorder's clock jitters.

    Each interval is a whole number of periods of the median interval (a jitter of up to
    GRID_TOLERANCE of a period moves an interval by at most twice that); the line
    t = t0 + dt i through all samples then gives the period."""
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        i = int(np.flatnonzero(steps <= 0.0)[0])
        raise InputError(f'{where}: time does not increase at sample {i + 1} '
                         f'({t[i]:.9g} then {t[i + 1]:.9g})')
    index = np.concatenate([[0], np.cumsum(np.round(steps / np.median(steps)))])
    index = index.astype(np.int64)
    period, _ = np.polyfit(index.astype(float), t - t[0], 1)
    # the residuals as fractions of a period (the intercept removed by the fit's mean)
    off = (t - t[0]) / period - index
    off -= np.mean(off)
    if np.abs(off).max() > GRID_TOLERANCE:
        i = int(np.argmax(np.abs(off)))
        raise InputError(f'{where}: the samples are not on a uniform grid (sample {i}, at '
                         f'{t[i]:.9g} s, is {abs(off[i]):.3g} of a period of {period:.6g} s '
                         f'off the grid fitted to all; up to {GRID_TOLERANCE:g} is taken as '
                         'jitter); resample it first')
    if not gaps and np.any(np.diff(index) != 1):
        raise InputError(f'{where}: samples are missing (a gap after sample '
                         f'{int(np.flatnonzero(np.diff(index) != 1)[0])}); resample it first')
    return float(period), index


def check_range(where: str, values: np.ndarray, limit: float, what: str, unit: str) -> None:
    """Refuse samples beyond +-limit, naming the first.

    Raises:
        InputError: If a sample is beyond (a unit's error: mV read as V, um as m).
    """
    beyond = np.flatnonzero(np.abs(values) > limit)
    if beyond.size:
        i = int(beyond[0])
        raise InputError(f'{where}: a {what} of {values[i]:g} {unit} at sample {i}, beyond '
                         f'{limit:g} {unit} ({beyond.size} such samples); is its unit right?')


def _check_signal(where: str, u: np.ndarray, x: np.ndarray) -> None:
    if u.size < MIN_SAMPLES:
        raise InputError(f'{where}: {u.size} samples, too few to fit (at least {MIN_SAMPLES})')
    # finite but absurd samples (1e308 V) overflow the fit's sums
    check_range(where, u, DRIVE_VOLTS_MAX, 'voltage', 'V')
    check_range(where, x, STROKE_MAX_M, 'displacement', 'm')
    if np.ptp(u) == 0.0:
        raise InputError(f'{where}: the voltage is constant ({u[0]:g} V): no excitation')
    if np.ptp(x) == 0.0:
        raise InputError(f'{where}: the displacement is constant: nothing to fit')


def read_csv(path: str | Path, columns: Sequence[str] = COLUMNS, hold: str = 'linear',
             units: dict[str, str] | None = None) -> Record:
    """A data-recorder export: a header row, then time, voltage and displacement columns.

    Args:
        path: The CSV file.
        columns: Names of the time, voltage and displacement columns in the header.
        hold: How the voltage moves between samples, 'linear' or 'zoh'.
        units: Units of 'time', 'voltage' and 'displacement' (keys of UNITS; SI default).

    Raises:
        InputError: If the file is missing or damaged, or the data cannot be fitted.
    """
    path = Path(path)
    units = {**{'time': 's', 'voltage': 'V', 'displacement': 'm'}, **(units or {})}
    for kind, unit in units.items():
        if unit not in UNITS[kind]:
            raise InputError(f'{kind} unit must be one of {", ".join(UNITS[kind])}, '
                             f'got {unit!r}')
    data = read_columns(path, columns)
    t = data[:, 0] * UNITS['time'][units['time']]
    u = data[:, 1] * UNITS['voltage'][units['voltage']]
    x = data[:, 2] * UNITS['displacement'][units['displacement']]
    _check_signal(str(path), u, x)
    dt, index = check_grid(str(path), t, gaps=False)
    return Record(path.name, Sampled(u, dt, hold), x, index * dt, u)


def read_columns(path: Path, columns: Sequence[str]) -> np.ndarray:
    """The named columns of a CSV file with a header row, as floats (rows x columns).

    Raises:
        InputError: If the file is missing or damaged, a column is missing, or a value is
            not a finite number.
    """
    try:
        with open(path, newline='') as stream:
            rows = list(csv.reader(stream))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f'{path}: cannot be read ({exc})') from exc
    if not rows:
        raise InputError(f'{path}: empty file')
    header = [h.strip() for h in rows[0]]
    missing = [c for c in columns if c not in header]
    if missing:
        raise InputError(f'{path}: no column {", ".join(missing)} in the header '
                         f'({", ".join(header)}); name them with --columns')
    cols = [header.index(c) for c in columns]
    data = np.empty((len(rows) - 1, len(cols)))
    for line, row in enumerate(rows[1:], start=2):
        try:
            data[line - 2] = [float(row[c]) for c in cols]
        except (ValueError, IndexError):
            raise InputError(f'{path}: line {line} is not {len(cols)} numbers in the named '
                             f'columns: {",".join(row)[:80]!r}') from None
    bad = ~np.all(np.isfinite(data), axis=1)
    if bad.any():
        raise InputError(f'{path}: line {int(np.flatnonzero(bad)[0]) + 2} holds NaN or Inf '
                         f'({int(bad.sum())} such rows)')
    return data


def read_bag(path: str | Path, joint: str | None = None,
             warn=print) -> list[Record]:
    """Records of a bag written by piezo_recorder: x from `joint_states`, the input from
    `applied_commands` (the exact instants), one record per joint (or only `joint`).

    Without a replayable `applied_commands` the voltage is taken from `joint_states`
    effort, as applied half a sample before it (where a command between two samples
    arrives on average): each command then acts up to half a sample off, and `warn` says
    so.

    Raises:
        InputError: If the bag or its joint_states is missing or damaged, or the joint is
            unknown.
    """
    path = Path(path)
    try:
        states = read_joint_states(path, names.JOINT_STATES)
    except BagError as exc:
        raise InputError(f'{path}: {exc}') from None
    joints = list(states.names)
    if joint is not None and joint not in joints:
        raise InputError(f'{path}: no joint {joint!r} (the bag has {", ".join(joints)})')
    if states.lost:
        warn(f'{path}: the recorder counted {states.lost} joint_states samples sent and never '
             'received; fitting the samples it has')
    t_ns = states.stamps_ns
    dt, index = check_grid(f'{path} joint_states', (t_ns - t_ns[0]) * 1e-9)
    events = _events(path, states, warn)
    out = []
    for j, name in enumerate(joints):
        if joint is not None and name != joint:
            continue
        x, u = states.position[:, j], states.effort[:, j]
        label = path.name if len(joints) == 1 else f'{path.name}:{name}'
        _check_signal(f'{path} joint {name}', u, x)
        if events is None and not abs(x[0]) <= 1e-3 * np.ptp(x):
            raise InputError(f'{path} joint {name}: joint_states does not start at rest, so '
                             'it cannot be fitted without the applied_commands timeline')
        if events is None:  # a sample's voltage arrived since the one before: mid-way, say
            excitation = Events((index - 0.5) * dt, u, 0.0, dt, index)
        else:
            t_events, volts = events
            excitation = Events((t_events - t_ns[0]) * 1e-9, volts[:, j], 0.0, dt, index)
        out.append(Record(label, excitation, x, (t_ns - t_ns[0]) * 1e-9, u, name))
    return out


def _events(path: Path, states: JointStates, warn) -> tuple[np.ndarray, np.ndarray] | None:
    """The applied voltages from the last return to rest before the first sample, or None
    (with a warning) where the bag has no such timeline."""
    try:
        applied = read_joint_states(path, names.APPLIED_COMMANDS)
    except BagError as exc:
        warn(f'{path}: {exc}; taking the voltage from joint_states effort, as applied half '
             'a sample before each sample (commands then act up to half a sample off)')
        return None
    rest = rest_marks(applied.position)
    first = states.stamps_ns[0]
    before = np.flatnonzero(rest & (applied.stamps_ns <= first))
    later = np.flatnonzero(rest & (applied.stamps_ns > first))
    if applied.lost or applied.names != states.names or not before.size or later.size:
        why = (f'the recorder counted {applied.lost} of its messages sent and never received'
               if applied.lost else
               'its joints differ from joint_states' if applied.names != states.names else
               'the stage was reset during the recording' if later.size else
               'no return to rest before the first sample (the recording started late, or '
               'the history was longer than the topic keeps)')
        warn(f'{path}: applied_commands cannot be replayed exactly: {why}; taking the '
             'voltage from joint_states effort, as applied half a sample before each sample')
        return None
    keep = slice(int(before[-1]), None)
    return applied.stamps_ns[keep], applied.effort[keep]
