"""What a fit writes: the stage's `--params-file`, a Markdown report and a figure."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from piezo_ros.core.identify.fit import FITTED, Fit, Record, predict, rms_percent
from piezo_ros.core.model.params import PHYSICAL
from piezo_ros.core.paramfile import WILDCARD

UNITS = {'m': 'kg', 'b': 'N s/m', 'k': 'N/m', 'd': 'm/V', 'alpha': '', 'beta': '1/V',
         'gamma': '1/V', 'f_ext': 'N', 'b/k': 's'}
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


def params_yaml(fits: Sequence[Fit], joint_names: Sequence[str] | None,
                sources: Sequence[str]) -> str:
    """A `--params-file` for piezo_stage: one value per parameter, or one per joint."""
    lines = [f'# fitted by piezo_identify from {", ".join(sources)}',
             '# use: ros2 run piezo_ros piezo_stage --ros-args --params-file <this file>',
             f'{WILDCARD}:', '  ros__parameters:']
    if joint_names:
        lines.append('    joint_names: [' + ', '.join(f"'{n}'" for n in joint_names) + ']')
    for name in PHYSICAL:
        values = [getattr(f.params, name) for f in fits]
        text = (yaml_float(values[0]) if len(values) == 1
                else '[' + ', '.join(yaml_float(v) for v in values) + ']')
        lines.append(f'    {name}: {text}')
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
        bottom.plot(r.time_s, 1e9 * (r.displacement - x), lw=0.6, color='C3')
        bottom.set(xlabel='time [s]', ylabel='measured - model [nm]',
                   title=f'RMS {100 * np.sqrt(np.mean((r.displacement - x) ** 2)) / r.range_m:.3g}'
                         ' % of range')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
