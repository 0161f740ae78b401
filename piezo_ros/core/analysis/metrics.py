"""Quantities of a hysteresis experiment, computed alike from recordings and simulations."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezo_ros.core.signals.waveforms import Waveform


def rms_percent(error: np.ndarray, scale: float) -> float:
    """The RMS of an error in % of a scale (a range or span [m]): the literature's measure
    of tracking and of a model's fit."""
    error = np.asarray(error, float)
    return 100.0 * float(np.sqrt(np.mean(error * error))) / max(scale, 1e-300)


@dataclass(frozen=True)
class Trace:
    """Samples taken together, time from the waveform's start [s].

    Attributes:
        time: Sample times [s].
        voltage: Voltage applied [V].
        displacement: Displacement x [m].
        settled: Where x comes to rest if that voltage is held, d u - z + f_ext / k [m];
            it depends only on the voltage path, not on how fast it was travelled.
    """

    time: np.ndarray
    voltage: np.ndarray
    displacement: np.ndarray
    settled: np.ndarray


@dataclass(frozen=True)
class LoopMetrics:
    """The paper's observations, in SI units.

    Attributes:
        peak_displacement_m: Largest displacement of the run.
        residual_displacement_m: Where the stage settles when the voltage is back at its
            start after the first peak: the loop does not return to the origin. Independent
            of sample timing (the hysteresis is rate independent).
        loop_width_m: Descending minus ascending branch at mid voltage, last full cycle.
        peak_lag_s: Displacement peak after voltage peak, first cycle (the voltage peak
            where lines fitted to the two ramps cross).
    """

    peak_displacement_m: float
    residual_displacement_m: float
    loop_width_m: float
    peak_lag_s: float


def loop_metrics(trace: Trace, waveform: Waveform) -> LoopMetrics:
    """Compute LoopMetrics of a triangle-driven trace.

    Raises:
        ValueError: If the trace does not cover the waveform's cycles.
    """
    period = waveform.period_s
    cycles = max(int(waveform.cycles), 1)
    t, u, x = trace.time, trace.voltage, trace.displacement
    if t.size < 4 or t[-1] < cycles * period * 0.999:
        raise ValueError(f'trace of {t[-1] if t.size else 0:.3f} s does not cover '
                         f'{cycles} cycle(s) of {period} s')
    first = t < period * 1.5
    peak = int(np.argmax(np.where(t < period, u, -np.inf)))
    after = np.nonzero(first & (np.arange(t.size) > peak)
                       & (np.abs(u - waveform.offset) <= 1e-9 * abs(waveform.amplitude)))[0]
    back = after[0] if after.size else peak + int(np.argmin(u[peak:][first[peak:]]))
    residual = float(trace.settled[back])
    start = (cycles - 1) * period
    rise_end = start + waveform.symmetry * period
    up = (t >= start) & (t <= rise_end)
    down = (t >= rise_end) & (t <= start + period)
    mid = waveform.offset + waveform.amplitude / 2.0
    x_up = np.interp(mid, u[up], x[up])
    x_down = np.interp(mid, u[down][::-1], x[down][::-1])
    cycle = t < period
    lag = t[cycle][np.argmax(x[cycle])] - _peak_time(t[cycle], u[cycle], waveform)
    return LoopMetrics(float(np.max(x)), residual, float(x_down - x_up), float(lag))


def _peak_time(t: np.ndarray, u: np.ndarray, waveform: Waveform) -> float:
    """When the triangle peaks: where lines fitted to its two ramps (50-95 % of the span)
    cross, so a late or missing sample near the top does not move it."""
    top = int(np.argmax(u))
    band = (u - waveform.offset >= 0.5 * waveform.amplitude) & (
        u - waveform.offset <= 0.95 * waveform.amplitude)
    up, down = band & (np.arange(t.size) < top), band & (np.arange(t.size) > top)
    if up.sum() < 2 or down.sum() < 2:
        return float(t[top])
    (a1, b1), (a2, b2) = np.polyfit(t[up], u[up], 1), np.polyfit(t[down], u[down], 1)
    return float((b2 - b1) / (a1 - a2))


def one_cycle(trace: Trace, period_s: float, index: int = 0) -> Trace:
    """The samples of cycle `index`, time from that cycle's start."""
    mask = (trace.time >= index * period_s) & (trace.time < (index + 1) * period_s)
    return Trace(trace.time[mask] - index * period_s, trace.voltage[mask],
                 trace.displacement[mask], trace.settled[mask])
