"""The user docs (README.md, docs/) are what runs: the library example as written, the
plugin example as the file the suite runs; every piezo_ros name they give exists, every
relative link resolves, and they carry no development history."""
from __future__ import annotations

import importlib
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


PAGES = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]


def python_blocks(page: str) -> list[str]:
    return re.findall(r'```python\n(.*?)```', (ROOT / page).read_text(), re.S)


def test_the_library_example_runs_as_written():
    scope: dict = {}
    exec(compile(python_blocks('docs/model.md')[0], 'docs/model.md', 'exec'), scope)
    u, res, res3 = scope['u'], scope['res'], scope['res3']
    assert res.displacement.shape == u.shape and np.ptp(res.displacement) > 50e-6
    assert res3.displacement.shape == (u.size, 3)
    assert scope['stage'].params[0].alpha == 0.4


def test_the_plugin_example_is_the_example_the_suite_runs():
    example = (ROOT / 'examples' / 'test_pi_controller.py').read_text()
    assert python_blocks('docs/testing.md')[0] in example


def test_every_piezo_ros_name_the_readme_gives_exists():
    missing = []
    text = '\n'.join(page.read_text() for page in PAGES)
    for name in sorted(set(re.findall(r'piezo_ros(?:\.[A-Za-z_]\w*)+', text))):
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


def anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation but - and _ dropped,
    spaces as -."""
    return re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')


def test_every_relative_link_of_the_docs_resolves():
    broken = []
    for page in PAGES:
        text = re.sub(r'```.*?```', '', page.read_text(), flags=re.S)
        for target in re.findall(r'\]\(([^)\s]+)\)', text):
            if re.match(r'[a-z]+://', target):
                continue
            path, _, fragment = target.partition('#')
            file = (page.parent / path).resolve() if path else page
            if not file.exists():
                broken.append(f'{page.name}: {target}')
            elif fragment and file.suffix == '.md':
                headings = re.findall(r'^#+ (.*)$', file.read_text(), re.M)
                if fragment not in {anchor(h) for h in headings}:
                    broken.append(f'{page.name}: {target} (no such heading)')
    assert not broken, broken


def test_the_readme_is_a_user_s_page_and_no_page_carries_development_history():
    readme = (ROOT / 'README.md').read_text().splitlines()
    assert len(readme) <= 350
    assert any(line == '## Quick start' for line in readme[:60])
    history = re.compile(r'\bsessions? \d+|this session|\buntil session|\bbefore this',
                         re.I)
    found = [f'{page.name}: {line.strip()}' for page in PAGES
             for line in page.read_text().splitlines() if history.search(line)]
    assert not found, found
