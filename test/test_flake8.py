"""Lint: flake8 over the package, tests and benchmarks (ROS style, 99 columns)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_flake8_clean():
    proc = subprocess.run([sys.executable, '-m', 'flake8', '--max-line-length', '99',
                           'piezo_ros', 'test', 'benchmarks', 'setup.py'], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
