"""`piezo_experiment` and `piezo_report` as a user runs them: processes, DDS, files."""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from piezo_ros.core.analysis.experiment import load_experiment
from piezo_ros.core.analysis.report import analyse

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def one_cycle_bag(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp('exp') / 'triangle_100V'
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.experiment', '--amplitude',
                           '100', '--cycles', '1', '--out', str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f'recorded in {out}' in proc.stdout
    return out


def test_one_cycle_matches_the_offline_model(one_cycle_bag):
    row = analyse(load_experiment(one_cycle_bag))
    peak = row.offline.peak_displacement_m
    assert 80e-6 < peak < 85e-6
    # the settled displacement depends on the voltage path only: 1 % of the peak. The peak and
    # the loop width also depend on when the samples came: a waveform or stage held up for
    # h ms on a ramp lets the stage catch up on its lag (14 ms time constant, about 0.13 um
    # per ms at 1 Hz), which a busy 2-core host does: 3 % of the peak, the lag itself
    assert abs(row.node.residual_displacement_m
               - row.offline.residual_displacement_m) <= 0.01 * peak
    for field in ('peak_displacement_m', 'loop_width_m'):
        assert abs(getattr(row.node, field) - getattr(row.offline, field)) <= 0.03 * peak, field
    assert abs(row.node.peak_lag_s - row.offline.peak_lag_s) <= 0.005  # a few 1 ms ticks


def test_report_writes_figures_and_tables(one_cycle_bag, tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.report', str(one_cycle_bag),
                           '--out', str(tmp_path / 'report')], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = tmp_path / 'report'
    for suffix in ('time', 'loop', 'cycle'):
        png = (report / f'triangle_100V_{suffix}.png').read_bytes()
        assert png.startswith(b'\x89PNG') and len(png) > 10_000
    rows = list(csv.DictReader(open(report / 'results.csv')))
    assert [r['experiment'] for r in rows] == ['triangle_100V']
    assert float(rows[0]['peak_displacement_m_node']) > 80e-6
    assert 'peak displacement' in proc.stdout  # the table is printed


def test_existing_output_is_refused(one_cycle_bag):
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.experiment', '--out',
                           str(one_cycle_bag)], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1 and 'exists already, not overwriting' in proc.stderr


def test_report_of_a_bag_without_provenance_says_so(tmp_path):
    from piezo_ros.core.bag import BagWriter
    with BagWriter(tmp_path / 'bare'):
        pass
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.report', str(tmp_path / 'bare'),
                           '--out', str(tmp_path / 'r')], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1 and 'has no parameters of piezo_stage' in proc.stderr
