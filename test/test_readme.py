"""The README's Python is what runs: its library example as written, its plugin example as
the file the suite runs; and every piezo_ros name it gives exists."""
from __future__ import annotations

import importlib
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


def test_every_piezo_ros_name_the_readme_gives_exists():
    missing = []
    for name in sorted(set(re.findall(r'piezo_ros(?:\.[A-Za-z_]\w*)+',
                                      (ROOT / 'README.md').read_text()))):
        parts = name.split('.')
        for i in range(len(parts), 0, -1):  # the longest module, then attributes
            try:
                obj = importlib.import_module('.'.join(parts[:i]))
                break
            except ImportError:
                continue
        for part in parts[i:]:
            if not hasattr(obj, part):
                missing.append(name)
                break
            obj = getattr(obj, part)
    assert not missing
