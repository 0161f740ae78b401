"""Drive waveforms as pure functions of elapsed time (no accumulated increments, no drift).

Periodic shapes span [offset, offset + amplitude] and, except the square, start at
offset: the triangle of the paper's Fig. 3a rises to offset + amplitude at
`symmetry` of the period and returns. After `cycles` periods (0 = endless) the
waveform holds the value it ends the last period with.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from piezo_ros.core.model.params import DRIVE_VOLTS_MAX, ParameterError

SHAPES = ('triangle', 'sine', 'square', 'sawtooth', 'chirp', 'steps')
# finite but absurd values overflow the sums and products of the shapes (1e308 V gives inf,
# a 1e308 Hz chirp NaN, a 5e-324 s dwell an index past any array): a drive signal lives
# far inside these and DRIVE_VOLTS_MAX
FREQUENCY_HZ_MAX = 1e6
DURATION_S = (1e-6, 1e9)
CYCLES_MAX = 10**9


@dataclass(frozen=True)
class Waveform:
    """A drive waveform; all values in V, s, Hz and rad.

    Attributes:
        shape: One of SHAPES.
        amplitude: Span above offset [V] (negative spans go below offset).
        offset: Value the periodic shapes start from [V].
        frequency_hz: Repetition frequency; the chirp's start frequency.
        cycles: Number of periods (sweeps for the chirp, sequences for steps); 0 = endless.
        symmetry: Fraction of the period spent rising (triangle) or high (square), in (0, 1).
        phase: Phase advance [rad], 2 pi = one period.
        chirp_end_hz: The chirp's frequency at the end of a sweep.
        sweep_s: Duration of one chirp sweep [s].
        levels: Voltages of the step sequence [V].
        dwell_s: Time on each level of the step sequence [s].
    """

    shape: str = 'triangle'
    amplitude: float = 80.0
    offset: float = 0.0
    frequency_hz: float = 1.0
    cycles: int = 0
    symmetry: float = 0.5
    phase: float = 0.0
    chirp_end_hz: float = 10.0
    sweep_s: float = 10.0
    levels: tuple[float, ...] = field(default=(0.0, 20.0, 40.0, 60.0, 80.0))
    dwell_s: float = 1.0

    def __post_init__(self) -> None:
        """Reject invalid values at construction."""
        if self.shape not in SHAPES:
            raise ParameterError(f'shape must be one of {", ".join(SHAPES)}, got {self.shape!r}')
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if f.name == 'levels' else (() if f.name == 'shape' else (value,))
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ParameterError(f'{f.name} must be a finite number, got {value!r}')
        if isinstance(self.cycles, float) and not self.cycles.is_integer() or self.cycles < 0:
            raise ParameterError(f'cycles must be a whole number >= 0, got {self.cycles}')
        for name in ('frequency_hz', 'chirp_end_hz'):
            if not 0.0 < getattr(self, name) <= FREQUENCY_HZ_MAX:
                raise ParameterError(f'{name} must be > 0 and <= {FREQUENCY_HZ_MAX:g} Hz, got '
                                     f'{getattr(self, name)}')
        for name in ('sweep_s', 'dwell_s'):
            if not DURATION_S[0] <= getattr(self, name) <= DURATION_S[1]:
                raise ParameterError(f'{name} must be in [{DURATION_S[0]:g}, '
                                     f'{DURATION_S[1]:g}] s, got {getattr(self, name)}')
        for name in ('amplitude', 'offset'):
            if abs(getattr(self, name)) > DRIVE_VOLTS_MAX:
                raise ParameterError(f'{name} must be within +-{DRIVE_VOLTS_MAX:g} V, got '
                                     f'{getattr(self, name)}')
        if any(abs(v) > DRIVE_VOLTS_MAX for v in self.levels):
            raise ParameterError(f'levels must be within +-{DRIVE_VOLTS_MAX:g} V')
        if self.cycles > CYCLES_MAX:
            raise ParameterError(f'cycles must be <= {CYCLES_MAX}, got {self.cycles}')
        if abs(self.phase) > 1e9:
            raise ParameterError(f'phase must be within +-1e9 rad, got {self.phase}')
        if not 0.0 < self.symmetry < 1.0:
            raise ParameterError(f'symmetry must be in (0, 1), got {self.symmetry}')
        if self.shape == 'steps' and not self.levels:
            raise ParameterError('levels must not be empty for shape steps')

    @classmethod
    def from_parameters(cls, values: dict[str, Any]) -> Waveform:
        """The waveform of a piezo_waveform parameter set (a params file, a bag's
        provenance): other parameters, such as rate_hz, are left out.

        Raises:
            ParameterError: If a value is invalid.
        """
        known = {f.name for f in fields(cls)}
        return cls(**{k: (tuple(v) if k == 'levels' else v) for k, v in values.items()
                      if k in known})

    def with_values(self, **values: Any) -> Waveform:
        """Return a copy with some values replaced (validated as a whole).

        Raises:
            ParameterError: If a name is unknown or the result is invalid.
        """
        unknown = set(values) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError(f'unknown waveform parameter(s): {", ".join(sorted(unknown))}')
        if 'levels' in values:
            values['levels'] = tuple(values['levels'])
        return replace(self, **values)

    @property
    def span_v(self) -> tuple[float, float]:
        """The lowest and the highest voltage it drives [V]."""
        if self.shape == 'steps':
            return min(self.levels), max(self.levels)
        ends = (self.offset, self.offset + self.amplitude)
        return min(ends), max(ends)

    @property
    def period_s(self) -> float:
        """Length of one cycle [s]."""
        if self.shape == 'chirp':
            return self.sweep_s
        if self.shape == 'steps':
            return self.dwell_s * len(self.levels)
        return 1.0 / self.frequency_hz

    @property
    def duration_s(self) -> float:
        """Total length [s]; inf when endless."""
        return math.inf if self.cycles == 0 else self.cycles * self.period_s

    @property
    def final_value(self) -> float:
        """The value held after the last cycle [V]."""
        return float(self.sample(np.array([self.duration_s]))[0]) if self.cycles else math.nan

    def value(self, t: float) -> float:
        """Value at elapsed time t [s]."""
        return float(self.sample(np.array([t]))[0])

    def sample(self, t: ArrayLike) -> np.ndarray:
        """Values at elapsed times t [s] (t < 0 gives the starting value)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)
        at_end = t >= self.duration_s
        if self.shape == 'chirp':
            return self._chirp(t, at_end)
        p = t / self.period_s + self.phase / (2.0 * math.pi)
        cycle_pos = p - np.floor(p)
        # at the end of the last cycle hold the cycle's end, not the next one's start
        cycle_pos = np.where(at_end & (cycle_pos == 0.0), 1.0, cycle_pos)
        if self.shape == 'steps':
            levels = np.asarray(self.levels, dtype=float)
            idx = np.minimum((cycle_pos * len(levels)).astype(int), len(levels) - 1)
            return levels[idx]
        return self.offset + self.amplitude * _unit_shape(self.shape, cycle_pos, self.symmetry)

    def _chirp(self, t: np.ndarray, at_end: np.ndarray) -> np.ndarray:
        tau = np.where(at_end, self.sweep_s, np.mod(t, self.sweep_s))
        rate = (self.chirp_end_hz - self.frequency_hz) / self.sweep_s
        theta = 2.0 * math.pi * (self.frequency_hz * tau + 0.5 * rate * tau ** 2) + self.phase
        return self.offset + self.amplitude * 0.5 * (1.0 - np.cos(theta))

    def instantaneous_frequency_hz(self, t: ArrayLike) -> np.ndarray:
        """Instantaneous frequency [Hz]: constant, or linear in time within a chirp sweep."""
        t = np.asarray(t, dtype=float)
        if self.shape != 'chirp':
            return np.full(t.shape, 1.0 / self.period_s)
        tau = np.mod(t, self.sweep_s)
        return self.frequency_hz + (self.chirp_end_hz - self.frequency_hz) * tau / self.sweep_s


def _unit_shape(shape: str, q: np.ndarray, symmetry: float) -> np.ndarray:
    """The shape on [0, 1] over one period position q in [0, 1]."""
    if shape == 'triangle':
        return np.where(q < symmetry, q / symmetry, (1.0 - q) / (1.0 - symmetry))
    if shape == 'sine':
        return 0.5 * (1.0 - np.cos(2.0 * math.pi * q))
    if shape == 'square':
        return np.where(q < symmetry, 1.0, 0.0)
    return q  # sawtooth: rises over the whole period, falls at its end
