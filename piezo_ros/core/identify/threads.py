"""OpenBLAS held to one thread while a fit runs.

The fit's matrices are tall and thin (samples x parameters): OpenBLAS's threads gain
nothing on them, and after each call they spin on the cores that the simulator's threads
need. numpy and scipy each load an OpenBLAS of their own; both are set through their C
API (as threadpoolctl does), found among the libraries the process has mapped. Where none
is found (another BLAS, or no /proc), nothing changes.
"""
from __future__ import annotations

import ctypes
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

# the thread-count functions of OpenBLAS builds: plain, and numpy's and scipy's wheels'
PREFIXES = ('openblas_', 'scipy_openblas_')
SUFFIXES = ('', '64_')


def _controls() -> list[tuple[ctypes._CFuncPtr, ctypes._CFuncPtr]]:
    """(get, set) of the number of threads of each OpenBLAS the process has loaded."""
    try:
        maps = Path('/proc/self/maps').read_text()
    except OSError:
        return []
    out = []
    for path in sorted(set(re.findall(r'\s(/\S*openblas\S*\.so\S*)$', maps, re.M))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in PREFIXES:
            for suffix in SUFFIXES:
                get = getattr(lib, f'{prefix}get_num_threads{suffix}', None)
                put = getattr(lib, f'{prefix}set_num_threads{suffix}', None)
                if get is not None and put is not None:
                    out.append((get, put))
    return out


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every loaded OpenBLAS on one thread; restore them after."""
    controls = _controls()
    before = [get() for get, _ in controls]
    for _, put in controls:
        put(1)
    try:
        yield
    finally:
        for (_, put), threads in zip(controls, before):
            put(threads)
