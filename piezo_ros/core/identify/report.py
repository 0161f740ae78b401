"""What a fit writes: the stage's `--params-file`, a Markdown report and a figure."""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from piezo_ros.core.analysis.metrics import rms_percent as percent_of_range
from piezo_ros.core.identify.fit import FITTED, Fit, Record, predict, rms_percent
from piezo_ros.core.identify.models import (HELD_BACK, PARSIMONY, Candidate, fitted_names,
                                            value_of)
from piezo_ros.core.model.params import (ELEMENTS, EXTENSIONS, PHYSICAL, SHARED, VOLTAGE_MAX_V,
                                         VOLTAGE_MIN_V, StageParams)
from piezo_ros.core.paramfile import WILDCARD

UNITS = {'m': 'kg', 'b': 'N s/m', 'k': 'N/m', 'd': 'm/V', 'alpha': '', 'beta': '1/V',
         'gamma': '1/V', 'f_ext': 'N', 'b/k': 's', 'sensor_offset': 'm',
         'd_quadratic': 'm/V^2', 'creep_gains': 'm/V', 'creep_time_constants_s': 's',
         'pi_weights': 'm/V', 'pi_thresholds': 'V'}
COLLINEAR = 0.99  # |correlation| above which two parameters are not separately determined
LOOSE = 0.01  # relative 1-sigma above which a parameter is reported as poorly determined
SHARP = 1e-3  # relative 1-sigma under which correlated parameters are still determined


def yaml_float(value: float) -> str:
    """A float as YAML 1.1 reads a float: with a dot and a signed exponent (3.0e-07)."""
    text = repr(float(value))
    mantissa, _, exponent = text.partition('e')
    if '.' not in mantissa:
        mantissa += '.0'
    if exponent and exponent[0] not in '+-':
        exponent = '+' + exponent
    return mantissa + ('e' + exponent if exponent else '')


def params_yaml(fits: Sequence[Fit | StageParams], joint_names: Sequence[str] | None,
                sources: Sequence[str],
                voltage_range: tuple[float, float] | None = None) -> str:
    """A `--params-file` for piezo_stage: one value per parameter, or one per joint; the
    real stage's additions where a joint has them (element lists joined joint by joint);
    the amplifier's range widened to voltage_range where the recordings went beyond the
    stage's defaults (a bipolar drive)."""
    joints = [f if isinstance(f, StageParams) else f.params for f in fits]
    lines = [f'# fitted by piezo_identify from {", ".join(sources)}',
             '# use: ros2 run piezo_ros piezo_stage --ros-args --params-file <this file>',
             f'{WILDCARD}:', '  ros__parameters:']
    if joint_names:
        lines.append('    joint_names: [' + ', '.join(f"'{n}'" for n in joint_names) + ']')
    if voltage_range is not None:
        low, high = min(voltage_range[0], VOLTAGE_MIN_V), max(voltage_range[1], VOLTAGE_MAX_V)
        if (low, high) != (VOLTAGE_MIN_V, VOLTAGE_MAX_V):
            lines += [f'    voltage_min: {yaml_float(low)}',
                      f'    voltage_max: {yaml_float(high)}']
    extended = not all(p.classical for p in joints)
    for name in PHYSICAL + (EXTENSIONS if extended else ()):
        values = [getattr(p, name) for p in joints]
        text = (yaml_float(values[0]) if len(values) == 1
                else '[' + ', '.join(yaml_float(v) for v in values) + ']')
        lines.append(f'    {name}: {text}')
    if extended:
        models = {p.hysteresis for p in joints}
        if len(models) > 1:
            raise ValueError('the joints were fitted with different hysteresis models: one '
                             'stage runs one; fit each joint with --joint')
        lines.append(f'    hysteresis: {models.pop()}')
        for name in ELEMENTS:
            shared = name in SHARED.values()
            lists = [getattr(p, name) for p in joints]
            if shared and len(set(lists)) > 1:
                raise ValueError(f'the joints were fitted with different {name}: one stage '
                                 'shares them; fit each joint with --joint')
            values = lists[0] if shared or len(set(lists)) == 1 else sum(lists, ())
            if values:  # an empty list is left out: the stage's default
                lines.append(f'    {name}: [' + ', '.join(yaml_float(v) for v in values) + ']')
    return '\n'.join(lines) + '\n'


def _determined(fit: Fit) -> list[str]:
    notes = []
    for a, b, c in fit.strongest_correlations(len(fit.correlation)):
        loose = max(fit.sigma[n] / abs(fit.value(n)) for n in (a, b) if fit.value(n))
        if abs(c) >= COLLINEAR and loose <= SHARP:
            notes.append(f'- {a} and {b} are strongly correlated ({c:+.4f}), yet each is '
                         f'determined to {100 * loose:.2g} % or better (1 sigma).')
        elif abs(c) >= COLLINEAR:
            notes.append(f'- **{a} and {b} are not separately determined** by these data '
                         f'(correlation {c:+.4f}): only a combination of them is. '
                         + ('b/k (the slow time constant) is determined; b and k separately '
                            'hinge on the fast pole, which steps or a chirp excite: record '
                            'with config/identify_steps.yaml.' if {a, b} == {'b', 'k'}
                            else 'Hold one with --fix or excite more.'))
    for name in fit.free:
        value = fit.value(name)
        if name == 'f_ext':  # an offset: its value may rightly be 0
            continue
        if value != 0.0 and fit.sigma[name] > LOOSE * abs(value):
            notes.append(f'- {name} is determined to {100 * fit.sigma[name] / abs(value):.2g} '
                         f'% (1 sigma) only.')
    return notes or ['- Every fitted parameter is determined to better than '
                     f'{100 * LOOSE:g} % (1 sigma), no pair correlated above {COLLINEAR}.']


def markdown(fit: Fit, records: Sequence[Record], holdout: Sequence[Record],
             title: str) -> str:
    """The report: each parameter with its 1-sigma uncertainty, the errors, the solver."""
    rows = ['| parameter | value | 1 sigma | 1 sigma [%] | |', '|---|---|---|---|---|']
    for name in ('m',) + FITTED + ('b/k',):
        value = fit.value(name)
        unit = f' {UNITS[name]}' if UNITS[name] else ''
        if name in fit.sigma:
            s = fit.sigma[name]
            rel = f'{100 * s / abs(value):.3g}' if value else '-'
            rows.append(f'| {name} | {value:.7g}{unit} | {s:.3g} | {rel} | fitted |')
        else:
            rows.append(f'| {name} | {value:.7g}{unit} | - | - | '
                        f'{"given (--mass)" if name == "m" else "held (--fix)"} |')
    errors = ['| record | RMS error [% of range] | range [um] | |', '|---|---|---|---|']
    for r in records:
        errors.append(f'| {r.name} | {fit.rms[r.name]:.4f} | {1e6 * r.range_m:.3f} | fitted |')
    for r in holdout:
        errors.append(f'| {r.name} | {rms_percent(fit.params, r):.4f} | {1e6 * r.range_m:.3f} '
                      '| holdout |')
    corr = ', '.join(f'{a}-{b} {c:+.4f}' for a, b, c in fit.strongest_correlations())
    return '\n'.join([
        f'# {title}', '',
        *rows, '',
        *errors, '',
        f'Solver: scipy least_squares (trf) on the exact simulator, {fit.iterations} '
        f'iterations, {fit.evaluations} residual evaluations, {fit.wall_s:.2f} s wall; '
        f'stopped because {fit.status}',
        f'RMS residual {1e9 * fit.noise_m:.3g} nm (the noise the data show; the 1-sigma '
        'values assume it white).', '',
        '## What the data determine', '',
        'From voltage to displacement, x\'\' + (b/m) x\' + (k/m) x = (k/m)(d u - z): only b/m '
        'and k/m are seen, so m is given (--mass) and b, k follow from it; d, alpha, beta, '
        'gamma are identifiable. f_ext shows as a displacement offset f_ext/k.', '',
        f'Strongest correlations: {corr}.', '',
        *_determined(fit), ''])


def figure(panels: Sequence[tuple[Fit, Record, str]], path: Path) -> None:
    """Measured and fitted loops, and the residual against time: one column per
    (fit, record, 'fitted' or 'holdout')."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(panels), figsize=(4.5 * len(panels), 7), squeeze=False)
    for i, (fit, r, kind) in enumerate(panels):
        x = predict(fit.params, r)
        top, bottom = axes[0, i], axes[1, i]
        top.plot(r.voltage, 1e6 * r.displacement, lw=2.5, color='0.7', label='measured')
        top.plot(r.voltage, 1e6 * x, lw=0.8, color='C0', label='fitted model')
        top.set(xlabel='voltage [V]', ylabel='displacement [um]', title=f'{r.name} ({kind})')
        top.legend(loc='upper left')
        residual = r.displacement - x
        bottom.plot(r.time_s, 1e9 * residual, lw=0.6, color='C3')
        moved = np.flatnonzero(r.voltage != r.voltage[0])
        since = max(int(moved[0]) - 1, 0) if moved.size else 0
        rest = f' from {r.time_s[since]:.3g} s' if since else ''  # after a leading rest
        rms = percent_of_range(residual[since:], r.range_m)
        bottom.set(xlabel='time [s]', ylabel='measured - model [nm]',
                   title=f'RMS{rest} {rms:.3g} % of range')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def candidates_markdown(chosen: Candidate, compared: Sequence[Candidate],
                        sigma: dict[str, float], records: Sequence[Record],
                        holdout: Sequence[Record], title: str) -> str:
    """The report of a real-stage identification: the candidates compared, the chosen
    model's parameters with their 1-sigma, its errors and what the data do not determine."""
    lines = [f'# {title}', '']
    if len(compared) > 1:
        lines += [f'Candidates fitted on the first {100 * (1 - HELD_BACK):g} % of each record '
                  f'and judged on the rest (RMS in % of range, after a constant offset); '
                  f'the simplest within {100 * PARSIMONY:g} % of the best is chosen, then '
                  'refitted on all samples.', '',
                  '| model | fit [%] | held back [%] | parameters | time [s] | |',
                  '|---|---|---|---|---|---|']
        for c in compared:
            fit_error = max(c.rms.values())
            lines.append(f'| {c.model} | {fit_error:.4f} | {c.held_back_rms:.4f} | '
                         f'{len(fitted_names(c))} | {c.wall_s:.2f} | '
                         f'{"**chosen**" if c.model == chosen.model else ""} |')
        lines.append('')
    p = chosen.params
    lines += [f'Model: **{chosen.model}** (hysteresis {p.hysteresis}'
              + (f', {len(p.creep_gains)} creep element(s)' if p.creep_gains else '')
              + ').', '', '| parameter | value | 1 sigma [%] | |', '|---|---|---|---|']
    for name in ('m', 'b'):
        lines.append(f'| {name} | {getattr(p, name):.7g} {UNITS[name]} | - | held |')
    for name in fitted_names(chosen):
        value = value_of(p, name)
        unit = UNITS[name.partition('[')[0]]
        s = sigma.get(name, math.inf)
        rel = '-' if not math.isfinite(s) or not value else f'{100 * s / abs(value):.3g}'
        extra = (f' (threshold {p.pi_thresholds[int(name[11:-1])]:.4g} V)'
                 if name.startswith('pi_weights') else '')
        lines.append(f'| {name}{extra} | {value:.7g}{" " + unit if unit else ""} | {rel} | '
                     'fitted |')
    lines += ['', '| record | RMS error [% of range] | range [um] | |', '|---|---|---|---|']
    for r in records:
        lines.append(f'| {r.name} | {chosen.rms[r.name]:.4f} | {1e6 * r.range_m:.3f} | '
                     'fitted |')
    for r in holdout:
        lines.append(f'| {r.name} | {rms_percent(p, r):.4f} | {1e6 * r.range_m:.3f} | '
                     'holdout |')
    lines += ['', f'Search: a grid of starts and Nelder-Mead over the shape parameters, the '
              f'linear ones solved exactly (variable projection); {chosen.evaluations} '
              f'model evaluations, {chosen.wall_s:.2f} s wall.', '',
              '## What the data determine', '', *chosen.notes]
    loose = [n for n in fitted_names(chosen)
             if not math.isfinite(sigma.get(n, math.inf))
             or sigma[n] > LOOSE * abs(value_of(p, n) or 1.0)]
    if loose:
        lines.append(f'- Determined to worse than {100 * LOOSE:g} % (1 sigma): '
                     + ', '.join(loose) + '.')
    return '\n'.join(lines) + '\n'
