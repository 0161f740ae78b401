"""Machine description and table output shared by the benchmarks."""
from __future__ import annotations

import csv
import multiprocessing
import os
import platform
from concurrent.futures import ProcessPoolExecutor
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

OUT = Path(os.environ.get('BENCH_OUT', 'runs/bench'))
# `make bench QUICK=1`: shorter windows and fewer repetitions, to see that every row runs
QUICK = os.environ.get('QUICK', '') not in ('', '0')


def machine() -> str:
    """One line naming the machine and the versions."""
    model = 'unknown CPU'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    try:
        rclpy_version = version('ros-jazzy-rclpy')
    except PackageNotFoundError:
        rclpy_version = 'unknown'
    return (f'{os.cpu_count()} cores, {model}; Python {platform.python_version()}, '
            f'rclpy {rclpy_version}')


def untimed_in_parallel(fn, *iterables) -> list:
    """fn over the iterables on every core, for work no table times (reference solutions):
    it halves what the bench waits for them. Spawned workers, so that no DDS thread state
    of this process is forked."""
    with ProcessPoolExecutor(os.cpu_count(),
                             mp_context=multiprocessing.get_context('spawn')) as pool:
        return list(pool.map(fn, *iterables))


def write_table(name: str, title: str, header: list[str], rows: list[list],
                notes: str = '') -> str:
    """Print a Markdown table and write it as runs/bench/<name>.md and .csv."""
    OUT.mkdir(parents=True, exist_ok=True)
    lines = [f'## {title}', '', f'Machine: {machine()}', '']
    if notes:
        lines += [notes, '']
    lines += ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(_fmt(v) for v in row) + ' |' for row in rows]
    text = '\n'.join(lines) + '\n'
    (OUT / f'{name}.md').write_text(text)
    with open(OUT / f'{name}.csv', 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    print(text)
    return text


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.3g}'
    return str(v)
