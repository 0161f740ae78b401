"""The README's Python is what runs: its library example as written, its plugin example as
the file the suite runs."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def python_blocks() -> list[str]:
    return re.findall(r'```python\n(.*?)```', (ROOT / 'README.md').read_text(), re.S)


def test_the_library_example_runs_as_written():
    scope: dict = {}
    exec(compile(python_blocks()[0], 'README.md', 'exec'), scope)
    u, res, res3 = scope['u'], scope['res'], scope['res3']
    assert res.displacement.shape == u.shape and np.ptp(res.displacement) > 50e-6
    assert res3.displacement.shape == (u.size, 3)
    assert scope['stage'].params[0].alpha == 0.4


def test_the_plugin_example_is_the_example_the_suite_runs():
    example = (ROOT / 'examples' / 'test_pi_controller.py').read_text()
    assert python_blocks()[1] in example
