"""Identification: fit wall time and each parameter's error, on synthetic recordings
(Radau on a continuous drive, parameters other than Table 1) and on bags recorded
through the nodes."""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from reference import triangles_recorded  # noqa: E402

from benchmarks.common import untimed_in_parallel, write_table  # noqa: E402
from piezo_ros.core.identify.data import read_bag  # noqa: E402
from piezo_ros.core.identify.fit import Record, fit, rms_percent  # noqa: E402
from piezo_ros.core.identify.simulate import Sampled  # noqa: E402
from piezo_ros.core.model.params import StageParams  # noqa: E402

TRUE = StageParams(b=5200.0, k=2.6e5, d=1.1e-6, alpha=0.32, beta=0.04, gamma=0.02)
NAMES = ('d', 'alpha', 'beta', 'gamma', 'b/k', 'b', 'k')
REPO = Path(__file__).resolve().parents[1]


def _value(p: StageParams, name: str) -> float:
    return p.b / p.k if name == 'b/k' else getattr(p, name)


def _row(case: str, records: list[Record], true: StageParams, target: str,
         holdout: Record | None = None, noiseless: bool = False) -> list:
    started = time.perf_counter()
    result = fit(records)
    wall = time.perf_counter() - started
    errors = [100.0 * abs(result.value(n) / _value(true, n) - 1.0) for n in NAMES]
    covered = all(abs(result.value(n) - _value(true, n)) <= 3.0 * result.sigma[n]
                  for n in NAMES)
    held = f'{rms_percent(result.params, holdout):.3g}' if holdout else ''
    return [case, f'{wall:.2f}', result.iterations, *[f'{e:.2g}' for e in errors],
            'n/a (noiseless)' if noiseless else 'yes' if covered else 'no', held, target]


def _experiment(out: Path, *args: str) -> None:
    subprocess.run([sys.executable, '-m', 'piezo_ros.cli.experiment', '--out', str(out),
                    *args], cwd=REPO, check=True, capture_output=True, timeout=300)


def _clean(rate_hz: float, amplitudes: tuple[float, ...]) -> tuple:
    """(t, u, x) of the noiseless recording: one Radau solve (about 8 s here)."""
    return triangles_recorded(TRUE, rate_hz, amplitudes=amplitudes)


def _noisy(clean: tuple, noise_m: float, seed: int, every: int = 1) -> tuple:
    """The recording with seeded white noise, as triangles_recorded adds it, keeping every
    `every`-th sample (1 kHz from the 10 kHz solution: the same continuous drive)."""
    t, u, x = (a[::every] for a in clean)
    return t, u, x + noise_m * np.random.default_rng(seed).standard_normal(t.size)


def main() -> None:
    mixed, one = (60.0, 100.0, 80.0, 70.0, 90.0), (80.0, 90.0, 100.0)
    fine, *single = untimed_in_parallel(_clean, [10000.0] + [1000.0] * 3,
                                        [mixed] + [(a,) * 5 for a in one])
    rows = []
    for rate, noise in ((10000.0, 0.0), (10000.0, 5e-9), (1000.0, 10e-9)):
        t, u, x = _noisy(fine, noise, 1, int(10000.0 / rate))
        target = ('<= 0.1 %' if noise == 0 else
                  '<= 0.5 % (b, k <= 2 %)' if rate == 10000 else '<= 1 % (not b, k)')
        rows.append(_row(f'CSV {rate / 1000:g} kHz, {noise * 1e9:g} nm noise',
                         [Record('r', Sampled(u, 1 / rate), x, t, u)], TRUE, target,
                         noiseless=noise == 0))
    runs = {}
    for a, clean in zip(one, single):
        t, u, x = _noisy(clean, 5e-9, int(a))
        runs[a] = Record(f'{a:g} V', Sampled(u, 1e-3), x, t, u)
    rows.append(_row('CSV 80 + 100 V jointly, 1 kHz, 5 nm; holdout 90 V',
                     [runs[80.0], runs[100.0]], TRUE, 'holdout <= 0.2 % of range',
                     runs[90.0]))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        params = root / 'stage.yaml'
        params.write_text('piezo_stage:\n  ros__parameters:\n' + ''.join(
            f'    {n}: {getattr(TRUE, n)!r}\n'
            for n in ('b', 'k', 'd', 'alpha', 'beta', 'gamma')))
        # one at a time: two experiments at once (six processes, four of them real-time)
        # starved the recorders, which lost thousands of samples and said so
        for amplitude in (80, 90, 100):
            _experiment(root / f'tri{amplitude}', '--amplitude', str(amplitude), '--params-file',
                        str(params))
        _experiment(root / 'steps', '--waveform-params',
                    str(REPO / 'config' / 'identify_steps.yaml'), '--params-file', str(params))
        bags = {n: read_bag(root / n)[0] for n in ('tri80', 'tri90', 'tri100', 'steps')}
        rows.append(_row('bags 80 + 100 V through the nodes; holdout 90 V',
                         [bags['tri80'], bags['tri100']], TRUE, '<= 0.5 %; holdout <= 0.2 %',
                         bags['tri90'], noiseless=True))
        rows.append(_row('bag of config/identify_steps.yaml through the nodes',
                         [bags['steps']], TRUE, '<= 0.5 %, b and k <= 2 %', noiseless=True))
    write_table('identification', 'Identification: fit wall time and error of each parameter',
                ['data', 'wall [s]', 'iterations', *[f'{n} error [%]' for n in NAMES],
                 'true within 3 sigma', 'holdout RMS [% of range]', 'target'], rows,
                f'True parameters {TRUE.as_dict()} (not Table 1). Synthetic data: 1 Hz '
                'triangles of 60, 100, 80, 70, 90 V (or 5 of one amplitude), the displacement '
                'by Radau on the continuous drive (test/reference.py; the 1 kHz row takes every '
                '10th sample of the 10 kHz solution), seeded white noise; '
                'fitted with the linear hold. Bags: the stage run with the same parameters, '
                'the input from applied_commands. The wall time includes the seed and the '
                'uncertainty; target <= 10 s for one 5-cycle recording.')


if __name__ == '__main__':
    main()
