"""Identification: fit wall time and each parameter's error, on synthetic recordings
(Radau on a continuous drive, parameters other than Table 1), on bags recorded
through the nodes, and the real stage's recording by piezo_identify's default."""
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
from piezo_ros.core.identify.data import read_bag, read_csv  # noqa: E402
from piezo_ros.core.identify.fit import Record, fit, rms_percent  # noqa: E402
from piezo_ros.core.identify.simulate import Events, Sampled, displacement  # noqa: E402
from piezo_ros.core.model.params import StageParams  # noqa: E402

TRUE = StageParams(b=5200.0, k=2.6e5, d=1.1e-6, alpha=0.32, beta=0.04, gamma=0.02)
NAMES = ('d', 'alpha', 'beta', 'gamma', 'b/k', 'b', 'k')
REPO = Path(__file__).resolve().parents[1]
EXP_PASSES = 8.3  # the simulator's target: 1e8 samples/s where an np.exp pass costs 1.2 ns


def _value(p: StageParams, name: str) -> float:
    return p.b / p.k if name == 'b/k' else getattr(p, name)


def _row(case: str, records: list[Record], true: StageParams, target: str,
         holdout: Record | None = None, noiseless: bool = False) -> list:
    wall = float('inf')
    for _ in range(3):  # the best of three: a slow phase of the host is not the fit's
        started = time.perf_counter()
        result = fit(records)
        wall = min(wall, time.perf_counter() - started)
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


def _rate(excitation, runs: int = 20) -> float:
    """Samples per second of the simulator on excitation: the best of runs."""
    n = excitation.samples.size if isinstance(excitation, Events) else excitation.voltage.size
    best = float('inf')
    for _ in range(runs):
        start = time.perf_counter()
        displacement(TRUE, excitation)
        best = min(best, time.perf_counter() - start)
    return n / best


def _timed_exp(u: np.ndarray) -> float:
    start = time.perf_counter()
    np.exp(u)
    return time.perf_counter() - start


def simulator(u: np.ndarray, dt: float) -> None:
    """The identification simulator's throughput on the 10 kHz recording's input."""
    t_ns = np.round(np.arange(u.size) * dt * 1e9).astype(np.int64)
    # the stage's timeline: each voltage applied 0.3 of a period after its sample instant
    events = Events(np.concatenate([[0.0], (t_ns + int(0.3 * dt * 1e9)) * 1e-9]),
                    np.concatenate([[0.0], u]), 0.0, dt, np.arange(u.size))
    rows = []
    exp_pass = min(_timed_exp(u) for _ in range(20)) / u.size
    for name, excitation in (('sampled, linear hold', Sampled(u, dt)),
                             ('sampled, held (zoh)', Sampled(u, dt, 'zoh')),
                             ('events at arbitrary instants', events)):
        rate = _rate(excitation)
        passes = 1.0 / (rate * exp_pass)
        rows.append([name, u.size, f'{rate:.3g}', f'{1e9 / rate:.2f}',
                     f'{exp_pass * 1e9:.2f}', f'{passes:.2f}',
                     'yes' if passes <= EXP_PASSES else 'NO'])
    write_table('identification_simulator', 'Identification simulator throughput',
                ['input', 'samples', 'samples/s', 'ns/sample', 'np.exp pass [ns/element]',
                 'simulator / np.exp', f'<= {EXP_PASSES:g} np.exp passes'], rows,
                'displacement() of one parameter set over the 10 kHz recording of the next '
                'table (5 triangles), best of 20, compiled; what each of a fit\'s thousands '
                'of simulations costs; np.exp: one pass over as many elements, in the same '
                'run. Target: >= 1e8 samples/s where an np.exp pass costs 1.2 ns (AVX-512, '
                f'where it was set), i.e. <= {EXP_PASSES:g} np.exp passes per sample.')


def real_stage() -> None:
    """piezo_identify's default (auto) on the real stage's recording: each candidate's fit
    and held-back error, and the whole identification's wall time."""
    from piezo_ros.core.identify.models import identify

    record = read_csv(REPO / 'test' / 'data' / 'real_stage_train.csv')
    warm = np.linspace(0.0, 50.0, 100)
    for p in (StageParams(creep_gains=(1e-8,), creep_time_constants_s=(0.1,)),
              StageParams(hysteresis='prandtl_ishlinskii', pi_thresholds=(5.0,),
                          pi_weights=(1e-7,))):
        displacement(p, Sampled(warm, 1e-3))  # the kernels loaded, not timed
    started = time.perf_counter()
    chosen, compared = identify([record])
    wall = time.perf_counter() - started
    rows = [[c.model, f'{max(c.rms.values()):.4f}', f'{c.held_back_rms:.4f}',
             f'{c.wall_s:.2f}', c.evaluations, 'chosen' if c.model == chosen.model else '', '']
            for c in compared]
    rows.append(['auto: the three, then the choice refitted on all', '', '', f'{wall:.2f}',
                 sum(c.evaluations for c in compared) + chosen.evaluations, chosen.model,
                 '<= 10 s for 30 000 samples'])
    write_table('identify_real', 'Identification of a real stage (30 000 samples, 5 kHz)',
                ['model', 'fit RMS [% of range]', 'held-back RMS [%]', 'wall [s]',
                 'evaluations', 'chosen', 'target'], rows,
                'test/data/real_stage_train.csv (a real stage, 0 to 6 s); each candidate '
                'fitted on the first 80 % and judged on the last 20 % (after a constant '
                'offset), as piezo_identify --model auto does; the kernels loaded before.')


def main() -> None:
    real_stage()
    mixed, one = (60.0, 100.0, 80.0, 70.0, 90.0), (80.0, 90.0, 100.0)
    fine, *single = untimed_in_parallel(_clean, [10000.0] + [1000.0] * 3,
                                        [mixed] + [(a,) * 5 for a in one])
    simulator(fine[1], 1e-4)  # also loads the kernels before the fits are timed
    from scipy.optimize import least_squares  # noqa: F401  nor is the import timed
    rows = []
    for rate, noise in ((10000.0, 0.0), (10000.0, 5e-9), (1000.0, 10e-9)):
        t, u, x = _noisy(fine, noise, 1, int(10000.0 / rate))
        target = ('<= 0.1 %; wall <= 0.5 s' if noise == 0 else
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
                'uncertainty; the best of three fits. Target <= 10 s for one 5-cycle '
                'recording.')


if __name__ == '__main__':
    main()
