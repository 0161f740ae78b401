"""`piezo_identify INPUT... --out params.yaml`: fit the stage's parameters to recordings.

Each INPUT is a bag directory written by piezo_recorder or a CSV file with a header row
(time_s,voltage_v,displacement_m by default). The inputs are fitted jointly; with several
joints in a bag, each joint on its own. Writes a --params-file for piezo_stage, a
Markdown report (uncertainties, correlations, errors) and a figure beside it.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from piezo_ros.core.identify.data import UNITS, InputError, read_bag, read_csv
from piezo_ros.core.identify.fit import FITTED, FitError, Record, fit
from piezo_ros.core.identify.report import figure, markdown, params_yaml
from piezo_ros.core.identify.simulate import HOLDS
from piezo_ros.core.model.params import StageParams

SINGLE = 'piezo'  # the joint a CSV (or a one-joint bag) stands for


def _fixed(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        name, _, value = item.partition('=')
        if name not in FITTED:
            raise InputError(f'--fix {item}: the parameters are {", ".join(FITTED)} '
                             '(the mass is --mass)')
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f'--fix {item}: {value!r} is not a number') from None
    return out


def _read(path: Path, args: argparse.Namespace) -> list[tuple[str, Record]]:
    """(joint, record) pairs of one input."""
    if path.is_dir():
        if args.input_hold == 'linear':
            raise InputError(f'{path}: a bag is held at its commands\' instants; '
                             '--input-hold applies to CSV files')
        records = read_bag(path, args.joint, warn=lambda text: print(
            f'piezo_identify: warning: {text}', file=sys.stderr))
        # a one-joint bag stands for the stage as a CSV does: fitted together with them
        return [(r.joint if len(records) > 1 else args.joint or SINGLE, r) for r in records]
    if not path.exists():
        raise InputError(f'{path}: no such file or bag directory')
    if path.suffix == '.mcap':
        raise InputError(f'{path}: an MCAP file; give its bag directory (with metadata.yaml)')
    units = {'time': args.time_unit, 'voltage': args.voltage_unit,
             'displacement': args.displacement_unit}
    columns = [c.strip() for c in args.columns.split(',')]
    if len(columns) != 3:
        raise InputError(f'--columns needs three names (time, voltage, displacement), '
                         f'got {args.columns!r}')
    return [(args.joint or SINGLE, read_csv(path, columns, args.input_hold or 'linear',
                                            units))]


def _outputs(args: argparse.Namespace) -> dict[str, Path]:
    out = args.out
    paths = {'params': out, 'report': args.report or out.with_suffix('.md'),
             'figure': args.figure or out.with_suffix('.png')}
    for path in paths.values():
        if path.exists():
            raise InputError(f'{path} exists already, not overwriting')
    if len(set(paths.values())) < len(paths):
        raise InputError('the params file, report and figure need three different paths')
    return paths


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2: bad input, 1: the fit failed)."""
    parser = argparse.ArgumentParser(description=__doc__.split(':', 1)[1].strip())
    parser.add_argument('inputs', nargs='+', type=Path, help='bag directories or CSV files')
    parser.add_argument('--out', type=Path, required=True, help='params YAML to create')
    parser.add_argument('--report', type=Path, help='Markdown report (default OUT.md)')
    parser.add_argument('--figure', type=Path, help='figure (default OUT.png)')
    parser.add_argument('--holdout', type=Path, action='append', default=[],
                        help='a recording to validate on, not fitted (repeatable)')
    parser.add_argument('--joint', help='fit only this joint of the bags')
    parser.add_argument('--mass', type=float, default=StageParams().m,
                        help='moving mass [kg] (not identifiable; default Table 1)')
    parser.add_argument('--fix', action='append', default=[], metavar='NAME=VALUE',
                        help=f'hold a parameter ({", ".join(FITTED)}; SI units)')
    parser.add_argument('--columns', default='time_s,voltage_v,displacement_m',
                        help='CSV column names of time, voltage, displacement')
    parser.add_argument('--time-unit', default='s', choices=list(UNITS['time']))
    parser.add_argument('--voltage-unit', default='V', choices=list(UNITS['voltage']))
    parser.add_argument('--displacement-unit', default='m', choices=list(UNITS['displacement']))
    parser.add_argument('--input-hold', choices=HOLDS,
                        help='how the CSV voltage moves between samples (default linear: a '
                             'continuous drive sampled by a data recorder)')
    args = parser.parse_args(argv)
    try:
        if not (args.mass > 0.0 and args.mass < float('inf')):
            raise InputError(f'--mass must be a positive finite number of kg, got {args.mass}')
        fixed = _fixed(args.fix)
        StageParams(**{**StageParams().as_dict(), **fixed, 'm': args.mass})
        paths = _outputs(args)
        fitted = [pair for path in args.inputs for pair in _read(path, args)]
        held = [pair for path in args.holdout for pair in _read(path, args)]
    except (InputError, ValueError) as exc:
        print(f'piezo_identify: {exc}', file=sys.stderr)
        return 2
    joints = list(dict.fromkeys(j for j, _ in fitted))
    fits, reports = [], []
    for joint in joints:
        records = [r for j, r in fitted if j == joint]
        holdout = [r for j, r in held if j == joint]

        def progress(i: int, rms_m: float, joint=joint) -> None:
            print(f'piezo_identify: {joint}: iteration {i}, RMS residual {1e9 * rms_m:.4g} nm',
                  file=sys.stderr, flush=True)

        try:
            result = fit(records, args.mass, fixed, progress)
        except FitError as exc:
            print(f'piezo_identify: {joint}: {exc}', file=sys.stderr)
            return 1
        fits.append((result, records, holdout))
        reports.append(markdown(result, records, holdout, f'piezo_identify: joint {joint}'))
    sources = [str(p) for p in args.inputs]
    text = params_yaml([f for f, _, _ in fits], joints if joints != [SINGLE] else None,
                       sources)
    written = _write_all(paths, text, '\n'.join(reports), fits)
    print('\n'.join(reports))
    print('piezo_identify: wrote ' + ', '.join(str(p) for p in written))
    return 0


def _write_all(paths: dict[str, Path], params: str, report: str, fits) -> list[Path]:
    """Write each output beside its place, then rename: a failure leaves none half-written."""
    temporary = {k: p.with_name(f'.{p.name}.partial{os.getpid()}{p.suffix}')
                 for k, p in paths.items()}
    try:
        for path in temporary.values():
            path.parent.mkdir(parents=True, exist_ok=True)
        temporary['params'].write_text(params)
        temporary['report'].write_text(report)
        figure([(f, r, kind) for f, records, holdout in fits
                for kind, group in (('fitted', records), ('holdout', holdout))
                for r in group], temporary['figure'])
        for key, path in temporary.items():
            os.replace(path, paths[key])
    finally:
        for path in temporary.values():
            path.unlink(missing_ok=True)
    return list(paths.values())


if __name__ == '__main__':
    sys.exit(main())
