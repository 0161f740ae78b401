"""Figures of an experiment, after the paper's Figs 3-8 (matplotlib, no display needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from piezo_ros.core.analysis.metrics import Trace, one_cycle  # noqa: E402

UM = 1e6
REPLAY = 'replay of applied_commands'


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def time_figure(name: str, node: Trace, offline: Trace, path: Path) -> Path:
    """Input voltage and displacement against time (Figs 3, 5)."""
    fig, (ax_u, ax_x) = plt.subplots(2, 1, figsize=(7.5, 5.0), sharex=True)
    ax_u.plot(node.time, node.voltage, color='tab:blue', label='applied voltage (node)')
    ax_u.set_ylabel('voltage [V]')
    ax_u.set_title(f'{name}: (a) input, (b) output')
    ax_u.legend(loc='upper right')
    ax_x.plot(node.time, node.displacement * UM, color='tab:red', label='node (recorded)')
    ax_x.plot(offline.time, offline.displacement * UM, 'k--', lw=1, label=REPLAY)
    ax_x.set_xlabel('time [s]')
    ax_x.set_ylabel('displacement [µm]')
    ax_x.legend(loc='upper right')
    return _save(fig, path)


def loop_figure(name: str, node: Trace, offline: Trace, path: Path) -> Path:
    """Displacement against voltage: the hysteresis loop (Figs 4, 6)."""
    fig, ax = plt.subplots(figsize=(6.0, 4.8))
    ax.plot(node.voltage, node.displacement * UM, color='tab:red', label='node (recorded)')
    ax.plot(offline.voltage, offline.displacement * UM, 'k--', lw=1, label=REPLAY)
    ax.set_xlabel('voltage [V]')
    ax.set_ylabel('displacement [µm]')
    ax.set_title(f'{name}: hysteresis loop')
    ax.legend(loc='upper left')
    ax.grid(alpha=0.3)
    return _save(fig, path)


def cycle_figure(name: str, node: Trace, period_s: float, path: Path) -> Path:
    """One cycle of input and output, peaks marked (Figs 7, 8)."""
    c = one_cycle(node, period_s)
    fig, (ax_u, ax_x) = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True)
    iu, ix = c.voltage.argmax(), c.displacement.argmax()
    ax_u.plot(c.time, c.voltage, color='tab:blue', label='voltage')
    ax_u.axvline(c.time[iu], color='tab:blue', ls=':', label=f'voltage peak {c.time[iu]:.3f} s')
    ax_u.set_ylabel('voltage [V]')
    ax_u.set_title(f'{name}: one cycle')
    ax_u.legend(loc='upper right')
    ax_x.plot(c.time, c.displacement * UM, color='tab:red', label='displacement')
    ax_x.axvline(c.time[ix], color='tab:red', ls=':',
                 label=f'displacement peak {c.time[ix]:.3f} s')
    ax_x.set_xlabel('time in cycle [s]')
    ax_x.set_ylabel('displacement [µm]')
    ax_x.legend(loc='upper right')
    return _save(fig, path)


def loops_overlay(traces: dict[str, Trace], path: Path) -> Path:
    """The loops of several experiments in one figure."""
    fig, ax = plt.subplots(figsize=(6.5, 5.0))
    for name, trace in traces.items():
        ax.plot(trace.voltage, trace.displacement * UM, label=name)
    ax.set_xlabel('voltage [V]')
    ax.set_ylabel('displacement [µm]')
    ax.set_title('hysteresis loops')
    ax.legend(loc='upper left')
    ax.grid(alpha=0.3)
    return _save(fig, path)


def tracking_error_figure(runs, frequency_hz: float, compensator: str, path: Path) -> Path:
    """Tracking error against time, one line per mode (closed-loop experiments)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for r in runs:
        if r.frequency_hz == frequency_hz and r.compensator == compensator:
            ax.plot(r.time_s, r.error_m * UM, lw=1, label=f'{r.mode} ({r.rms_percent():.3g} %)')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('x - reference [µm]')
    ax.set_title(f'{frequency_hz:g} Hz, 0 -> 60 µm, {compensator} compensator: tracking error '
                 '(RMS in % of range)')
    ax.set_ylim(-8.0, 8.0)
    ax.legend(loc='lower right', fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def tracking_figure(runs, frequency_hz: float, compensator: str, path: Path) -> Path:
    """x against the reference, one line per mode: a straight line is perfect tracking."""
    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    for r in runs:
        if r.frequency_hz == frequency_hz and r.compensator == compensator:
            after = r.time_s >= 1.0 / frequency_hz
            ax.plot(r.reference_m[after] * UM, r.displacement_m[after] * UM, lw=1, label=r.mode)
    ax.set_xlabel('reference [µm]')
    ax.set_ylabel('displacement [µm]')
    ax.set_title(f'{frequency_hz:g} Hz, {compensator} compensator')
    ax.legend(loc='upper left', fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, path)
