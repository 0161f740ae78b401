"""`piezo_identify INPUT... --out params.yaml`: fit the stage's parameters to recordings.

Each INPUT is a bag directory written by piezo_recorder or a CSV file with a header row
(time_s,voltage_v,displacement_m by default). The inputs are fitted jointly; with several
joints in a bag, each joint on its own. Writes a --params-file for piezo_stage, a
Markdown report (uncertainties, errors, what the data do not determine) and a figure.

--model chooses the model of CSV recordings (a real stage's): bouc_wen, bouc_wen_creep,
prandtl_ishlinskii, or auto (the default: each fitted on all but the last part of each
record and the best predictor of that part refitted on all of it). Bags, whose voltages
the stage applied at recorded instants, are fitted with the classical model (as
--model classical does for a CSV: the paper's eqs 11-12 with f_ext, --fix).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from piezo_ros.core.identify.data import UNITS, InputError, read_bag, read_csv
from piezo_ros.core.identify.fit import FITTED, FitError, Record, fit
from piezo_ros.core.identify.models import (AUTO, CANDIDATES, CREEP_ELEMENTS, identify,
                                            uncertainties)
from piezo_ros.core.identify.report import candidates_markdown, figure, markdown, params_yaml
from piezo_ros.core.identify.simulate import HOLDS
from piezo_ros.core.model.params import StageParams

SINGLE = 'piezo'  # the joint a CSV (or a one-joint bag) stands for
CLASSICAL = 'classical'
MODELS = (AUTO, CLASSICAL) + CANDIDATES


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
    parser.add_argument('--model', choices=MODELS, default=AUTO,
                        help='the model of CSV recordings (default auto: the candidates '
                             'compared on a held-back part); bags fit the classical model')
    parser.add_argument('--creep-elements', type=int, default=CREEP_ELEMENTS,
                        help='first-order creep elements of the creep models (default '
                             f'{CREEP_ELEMENTS})')
    args = parser.parse_args(argv)
    try:
        if not (args.mass > 0.0 and args.mass < float('inf')):
            raise InputError(f'--mass must be a positive finite number of kg, got {args.mass}')
        fixed = _fixed(args.fix)
        StageParams(**{**StageParams().as_dict(), **fixed, 'm': args.mass})
        if not 0 <= args.creep_elements <= 4:
            raise InputError(f'--creep-elements must be 0 to 4, got {args.creep_elements}')
        paths = _outputs(args)
        fitted = [pair for path in args.inputs for pair in _read(path, args)]
        held = [pair for path in args.holdout for pair in _read(path, args)]
        bags = [path for path in args.inputs + args.holdout if path.is_dir()]
        classical = args.model == CLASSICAL or (bags and args.model == AUTO)
        if not classical and bags:
            raise InputError(f'{bags[0]}: a bag is fitted with the classical model '
                             f'(--model classical or auto), not {args.model}')
        if fixed and not classical:
            raise InputError('--fix holds parameters of the classical model: add '
                             '--model classical')
    except (InputError, ValueError) as exc:
        print(f'piezo_identify: {exc}', file=sys.stderr)
        return 2
    joints = list(dict.fromkeys(j for j, _ in fitted))
    fits, reports = [], []
    for joint in joints:
        records = [r for j, r in fitted if j == joint]
        holdout = [r for j, r in held if j == joint]
        try:
            if classical:
                result = fit(records, args.mass, fixed, _iterations(joint))
                report = markdown(result, records, holdout, f'piezo_identify: joint {joint}')
            else:
                result, compared = identify(
                    records, args.model, args.mass, args.creep_elements,
                    progress=lambda text, joint=joint: print(
                        f'piezo_identify: {joint}: {text}', file=sys.stderr, flush=True))
                report = candidates_markdown(result, compared, uncertainties(result, records),
                                             records, holdout, f'piezo_identify: joint {joint}')
        except FitError as exc:
            print(f'piezo_identify: {joint}: {exc}', file=sys.stderr)
            return 1
        fits.append((result, records, holdout))
        reports.append(report)
    sources = [str(p) for p in args.inputs]
    try:
        voltages = [r.voltage for _, r in fitted]
        text = params_yaml([f for f, _, _ in fits], joints if joints != [SINGLE] else None,
                           sources, (min(float(v.min()) for v in voltages),
                                     max(float(v.max()) for v in voltages)))
    except ValueError as exc:
        print(f'piezo_identify: {exc}', file=sys.stderr)
        return 1
    written = _write_all(paths, text, '\n'.join(reports), fits)
    print('\n'.join(reports))
    print('piezo_identify: wrote ' + ', '.join(str(p) for p in written))
    return 0


def _iterations(joint: str):
    """The classical fit's progress line on stderr."""
    def progress(i: int, rms_m: float) -> None:
        print(f'piezo_identify: {joint}: iteration {i}, RMS residual {1e9 * rms_m:.4g} nm',
              file=sys.stderr, flush=True)
    return progress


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
