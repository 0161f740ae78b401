"""Loop metrics, checked on the independent reference and on closed-form traces."""
from __future__ import annotations

import numpy as np
import pytest
from reference import reference_held, reference_hysteresis
from waves import paper_triangle

from piezo_ros.core import StageParams, simulate
from piezo_ros.core.analysis.metrics import Trace, loop_metrics
from piezo_ros.core.signals.waveforms import Waveform


def test_metrics_of_model_equal_metrics_of_reference():
    dt = 1e-3
    u = paper_triangle(100.0, dt, cycles=2)
    t = np.arange(u.size) * dt
    w = Waveform(amplitude=100.0, cycles=2)
    p = StageParams()
    res = simulate(u, dt)
    model = loop_metrics(Trace(t, u, res.displacement, p.d * u - res.hysteresis), w)
    ref = loop_metrics(Trace(t, u, reference_held(u, dt), p.d * u - reference_hysteresis(u, p)),
                       w)
    scale = ref.peak_displacement_m
    for field in ('peak_displacement_m', 'residual_displacement_m', 'loop_width_m'):
        assert getattr(model, field) == pytest.approx(getattr(ref, field), abs=1e-9 * scale)
    assert model.peak_lag_s == ref.peak_lag_s
    assert ref.loop_width_m > 0.05 * scale and ref.residual_displacement_m > 0.05 * scale


def test_metrics_of_a_known_trace():
    """x = 0.5 u shifted by 10 ms, plus a bump of 0.5 sin on the way down."""
    t = np.arange(0, 1.0001, 1e-4)
    w = Waveform(amplitude=10.0, cycles=1)
    u = w.sample(t)
    x = 0.5 * w.sample(t - 0.01) + np.where(t > 0.51, 0.5 * np.sin(np.pi * (t - 0.51) / 0.49), 0)
    m = loop_metrics(Trace(t, u, x, 0.5 * u + 0.25), w)
    assert m.peak_lag_s == pytest.approx(0.01, abs=2e-4)
    assert m.peak_displacement_m == pytest.approx(5.0, abs=1e-3)
    # at 5 V: up at t = 0.25 (x = 0.5 w(0.24)), down at t = 0.75 (x = 0.5 w(0.74) + bump)
    up, down = 0.5 * w.value(0.24), 0.5 * w.value(0.74) + 0.5 * np.sin(np.pi * 0.24 / 0.49)
    assert m.loop_width_m == pytest.approx(down - up, abs=1e-3)
    assert m.residual_displacement_m == pytest.approx(0.25)  # settled value when u is back at 0


def test_too_short_trace_is_refused():
    with pytest.raises(ValueError, match='does not cover'):
        loop_metrics(Trace(np.linspace(0, 0.5, 10), np.zeros(10), np.zeros(10), np.zeros(10)),
                     Waveform(cycles=1))
