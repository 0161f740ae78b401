"""`piezo_simulate PARAMS.yaml INPUT.csv --out OUT.csv`: the displacement a parameter file
predicts for a recorded or planned voltage.

PARAMS.yaml is a `--params-file` of piezo_stage (what piezo_identify writes); INPUT.csv has
a header row and the columns time_s,voltage_v (others ignored), on a uniform grid (a data
recorder's jitter of up to a tenth of a period is taken as jitter). OUT.csv gets
time_s,voltage_v,displacement_m at the input's instants. The model starts at rest in
equilibrium under the first sample, as piezo_identify fits it.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from piezo_ros.core.identify.data import InputError, check_grid, check_range, read_columns
from piezo_ros.core.identify.simulate import HOLDS, Sampled, displacement
from piezo_ros.core.model.params import DRIVE_VOLTS_MAX, ParameterError, StageParams
from piezo_ros.core.paramfile import stage_joints
MIN_SAMPLES = 2


def _params(path: Path, joint: str | None) -> StageParams:
    """The stage parameters of one joint of a parameter file (Table 1 where it is silent)."""
    try:
        names, joints = stage_joints(path)
    except ParameterError as exc:
        raise InputError(str(exc)) from None
    if joint is None and len(names) > 1:
        raise InputError(f'{path}: {len(names)} joints ({", ".join(names)}); choose one with '
                         '--joint')
    if joint is not None and joint not in names:
        raise InputError(f'{path}: no joint {joint!r} (the file has {", ".join(names)})')
    return joints[names.index(joint) if joint is not None else 0]


def _input(path: Path, columns: list[str]) -> tuple[np.ndarray, np.ndarray, float]:
    """(time, voltage, sample period) of the input."""
    data = read_columns(path, columns)
    if len(data) < MIN_SAMPLES:
        raise InputError(f'{path}: {len(data)} samples, at least {MIN_SAMPLES} needed')
    t, u = data[:, 0], data[:, 1]
    check_range(str(path), u, DRIVE_VOLTS_MAX, 'voltage', 'V')
    dt, _ = check_grid(str(path), t, gaps=False)
    return t, u, dt


def _write(path: Path, t: np.ndarray, u: np.ndarray, x: np.ndarray) -> None:
    """Written beside its place, then renamed: a failure (a full disk) leaves nothing."""
    partial = path.with_name(f'.{path.name}.partial{os.getpid()}')
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(partial, np.column_stack([t, u, x]), delimiter=',', fmt='%.17g',
                   header='time_s,voltage_v,displacement_m', comments='')
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2: bad input or nothing could be written)."""
    parser = argparse.ArgumentParser(description=__doc__.split(':', 1)[1].strip())
    parser.add_argument('params', type=Path, help="a piezo_stage --params-file")
    parser.add_argument('input', type=Path, help='CSV with time_s and voltage_v columns')
    parser.add_argument('--out', type=Path, required=True, help='CSV to create')
    parser.add_argument('--input-hold', choices=HOLDS, default='linear',
                        help='how the voltage moves between samples: linear (a continuous '
                             'drive, the default) or zoh (each sample held until the next)')
    parser.add_argument('--joint', help='the joint of a multi-joint parameter file')
    parser.add_argument('--columns', default='time_s,voltage_v',
                        help='CSV column names of time and voltage')
    args = parser.parse_args(argv)
    try:
        if args.out.exists():
            raise InputError(f'{args.out} exists already, not overwriting')
        columns = [c.strip() for c in args.columns.split(',')]
        if len(columns) != 2:
            raise InputError(f'--columns needs two names (time, voltage), got {args.columns!r}')
        params = _params(args.params, args.joint)
        t, u, dt = _input(args.input, columns)
        with np.errstate(all='ignore'):
            x = displacement(params, Sampled(u, dt, args.input_hold))
        if not np.all(np.isfinite(x)):
            raise InputError(f'{args.params}: the model is not finite on this input')
        _write(args.out, t, u, x)
    except (InputError, OSError) as exc:
        print(f'piezo_simulate: {exc}', file=sys.stderr)
        return 2
    print(f'piezo_simulate: wrote {args.out} ({t.size} samples)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
