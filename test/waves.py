"""Sampled test inputs."""
from __future__ import annotations

import numpy as np


def paper_triangle(amplitude: float, dt: float, cycles: int = 1, f: float = 1.0) -> np.ndarray:
    """0 -> amplitude -> 0 V at f Hz, sampled at k dt, including the final sample."""
    t = np.arange(int(round(cycles / f / dt)) + 1) * dt
    phase = np.mod(t * f, 1.0)
    return np.where(phase < 0.5, 2.0 * amplitude * phase, 2.0 * amplitude * (1.0 - phase))
