"""Waveforms as pure functions of time, against their closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_ros.core import ParameterError
from piezo_ros.core.signals.waveforms import Waveform


def test_paper_triangle_peaks_and_zeros():
    w = Waveform(amplitude=80.0, cycles=5)
    t = np.arange(0, 5.0, 0.25)
    expected = np.tile([0.0, 40.0, 80.0, 40.0], 5)
    np.testing.assert_allclose(w.sample(t), expected, atol=1e-12)
    assert w.duration_s == 5.0 and w.final_value == 0.0 and w.value(7.0) == 0.0


def test_triangle_symmetry_and_offset():
    w = Waveform(amplitude=50.0, offset=10.0, frequency_hz=2.0, symmetry=0.8)
    peak = 0.8 / 2.0
    assert w.value(peak) == pytest.approx(60.0)
    t = np.linspace(0, 0.5, 10001)
    v = w.sample(t)
    assert t[np.argmax(v)] == pytest.approx(peak, abs=1e-4)
    assert v.min() == pytest.approx(10.0)
    rise = np.diff(v[t < peak])
    assert np.all(rise > 0) and np.allclose(rise, rise[0])  # linear rise


def test_no_drift_over_long_runs():
    w = Waveform(amplitude=100.0, frequency_hz=1.0)
    assert w.value(1e6 + 0.5) == pytest.approx(100.0, abs=1e-6)  # peak after 10^6 periods


def test_phase_in_radians():
    w = Waveform(amplitude=80.0, phase=math.pi)  # half a period ahead
    assert w.value(0.0) == pytest.approx(80.0)


def test_sine_square_sawtooth():
    sine = Waveform(shape='sine', amplitude=20.0, offset=5.0)
    assert sine.value(0.0) == pytest.approx(5.0) and sine.value(0.5) == pytest.approx(25.0)
    t = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(sine.sample(t), 5.0 + 10.0 * (1 - np.cos(2 * np.pi * t)))
    square = Waveform(shape='square', amplitude=30.0, symmetry=0.25)
    assert square.value(0.1) == 30.0 and square.value(0.3) == 0.0
    assert np.mean(square.sample(np.arange(0, 1, 1e-3)) > 0) == pytest.approx(0.25)
    saw = Waveform(shape='sawtooth', amplitude=10.0)
    assert saw.value(0.5) == pytest.approx(5.0) and saw.value(1.0) == pytest.approx(0.0)


def test_chirp_instantaneous_frequency():
    w = Waveform(shape='chirp', amplitude=2.0, frequency_hz=1.0, chirp_end_hz=21.0,
                 sweep_s=10.0, cycles=1)
    t = np.linspace(0.0, 10.0, 2_000_001)
    v = w.sample(t)
    # minima (v = 0) occur where the phase is a whole number of turns: f0 t + (f1-f0) t^2 / 2T = n
    turns = 1.0 * t + 0.5 * 2.0 * t ** 2
    for n in (1, 10, 50, 100):
        i = np.argmin(np.abs(turns - n))
        assert v[i] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(w.instantaneous_frequency_hz([0.0, 5.0, 9.999]),
                               [1.0, 11.0, 20.998])
    assert w.duration_s == 10.0


def test_steps_sequence():
    w = Waveform(shape='steps', levels=(0.0, 25.0, 50.0, 25.0), dwell_s=0.5, cycles=2)
    np.testing.assert_array_equal(w.sample([0.0, 0.49, 0.5, 1.0, 1.6, 2.0, 3.9, 4.0, 9.0]),
                                  [0.0, 0.0, 25.0, 50.0, 25.0, 0.0, 25.0, 25.0, 25.0])
    assert w.period_s == 2.0 and w.duration_s == 4.0


@pytest.mark.parametrize('bad', [
    {'frequency_hz': 0.0}, {'frequency_hz': -1.0}, {'symmetry': 0.0}, {'symmetry': 1.0},
    {'amplitude': math.nan}, {'offset': math.inf}, {'shape': 'zigzag'}, {'cycles': -1},
    {'cycles': 1.5}, {'dwell_s': 0.0}, {'levels': (1.0, math.nan)},
    {'shape': 'steps', 'levels': ()},
])
def test_invalid_waveforms_rejected(bad):
    with pytest.raises(ParameterError):
        Waveform().with_values(**bad)


@pytest.mark.parametrize('bad, reason', [
    ({'amplitude': 1e308}, 'amplitude must be within'), ({'offset': -1e308}, 'offset must be'),
    ({'shape': 'chirp', 'chirp_end_hz': 1e308}, 'chirp_end_hz must be'),
    ({'shape': 'steps', 'dwell_s': 5e-324}, 'dwell_s must be in'),
    ({'levels': (0.0, 1e300)}, 'levels must be within'), ({'phase': 1e300}, 'phase must be'),
    ({'cycles': 10**12}, 'cycles must be')])
def test_finite_but_absurd_values_are_refused_with_a_reason(bad, reason):
    with pytest.raises(ParameterError, match=reason):
        Waveform(**bad)


finite_wave = st.builds(
    Waveform, shape=st.sampled_from(['triangle', 'sine', 'square', 'sawtooth', 'chirp',
                                     'steps']),
    amplitude=st.floats(-1e6, 1e6), offset=st.floats(-1e6, 1e6),
    frequency_hz=st.floats(1e-300, 1e6, exclude_min=False), cycles=st.integers(0, 10**9),
    symmetry=st.floats(1e-9, 1 - 1e-9), phase=st.floats(-1e9, 1e9),
    chirp_end_hz=st.floats(1e-300, 1e6), sweep_s=st.floats(1e-6, 1e9),
    levels=st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=5).map(tuple),
    dwell_s=st.floats(1e-6, 1e9))


@settings(max_examples=300, deadline=None)
@given(finite_wave, st.lists(st.floats(-1e12, 1e12), min_size=1, max_size=20))
def test_every_accepted_waveform_gives_finite_values(wave, times):
    values = wave.sample(np.array(times))
    assert np.all(np.isfinite(values))
