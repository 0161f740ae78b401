"""Closed-loop positioning experiments offline: every mode, nominal and mismatched, on the
core's stage, with the tracking error in % of the range (the literature's measure)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezo_ros.core.analysis.metrics import rms_percent
from piezo_ros.core.control import Pid, PidGains, RoundedTriangle, feedforward
from piezo_ros.core.control.servo import Servo, target_ramp
from piezo_ros.core.model.params import VOLTAGE_MAX_V, VOLTAGE_MIN_V, StageParams
from piezo_ros.core.model.stage import PiezoStage, simulate

SPAN_M = 60e-6
PLANT = StageParams()
MISMATCHED = PLANT.with_values(alpha=PLANT.alpha * 1.1, beta=PLANT.beta * 0.8,
                               gamma=PLANT.gamma * 0.8)
# the corners rounded over 5 % of the period: the inverse dynamics needs a finite r''
REFERENCES = {1.0: RoundedTriangle(SPAN_M, 1.0, 0.05), 10.0: RoundedTriangle(SPAN_M, 10.0, 0.005)}


@dataclass(frozen=True)
class Mode:
    """A way to position the stage: its feedforward (none, 'linear' gain, inverse
    'hysteresis', or inverse hysteresis and 'dynamics') and its feedback (none, 'pid' on
    the stage's x, or the in-device 'servo' law)."""

    label: str
    feedforward: str | None
    feedback: str | None = None


MODES = (Mode('open loop, linear gain', 'linear'), Mode('inverse hysteresis', 'hysteresis'),
         Mode('inverse hysteresis + dynamics', 'dynamics'), Mode('PID', None, 'pid'),
         Mode('feedforward + PID', 'dynamics', 'pid'),
         Mode('in-device servo (PID + inverse hysteresis)', None, 'servo'))


@dataclass(frozen=True)
class Tracking:
    """One run: the reference and the stage's x at the samples, and its errors."""

    mode: str
    frequency_hz: float
    compensator: str
    time_s: np.ndarray
    reference_m: np.ndarray
    displacement_m: np.ndarray

    @property
    def error_m(self) -> np.ndarray:
        return self.displacement_m - self.reference_m

    def rms_percent(self) -> float:
        """RMS error after the first period, in % of the span."""
        e = self.error_m[self.time_s >= 1.0 / self.frequency_hz]
        return rms_percent(e, SPAN_M)

    def max_percent(self) -> float:
        e = self.error_m[self.time_s >= 1.0 / self.frequency_hz]
        return 100.0 * float(np.max(np.abs(e))) / SPAN_M


def linear_gain(p: StageParams) -> float:
    """The gain [m/V] a linear model would use: the span over the voltage that reaches it
    quasi-statically from rest (the loop's secant)."""
    from piezo_ros.core.control import InverseHysteresis
    u_peak = InverseHysteresis([p]).path(np.linspace(0.0, SPAN_M, 200))[-1]
    return SPAN_M / float(np.ravel(u_peak)[-1])


def run(mode: Mode, frequency_hz: float, compensator: StageParams, dt_s: float = 1e-3,
        periods: int = 3, gains: PidGains = PidGains()) -> np.ndarray:
    """x at each sample of `periods` periods of the reference, for one mode."""
    ref = REFERENCES[frequency_hz]
    n = int(round(periods / frequency_hz / dt_s))
    t = np.arange(n) * dt_s
    r = ref.sample(t)[0]
    stage = PiezoStage(PLANT, dt_s)
    ff = (r / linear_gain(compensator) if mode.feedforward == 'linear' else
          feedforward(ref.sample, t, dt_s, [compensator], mode.feedforward == 'dynamics')[:, 0]
          if mode.feedforward else np.zeros(n))
    x = np.empty(n)
    if mode.feedback is None:
        for k in range(n):
            x[k] = stage.x[0]
            stage.step(np.clip(ff[k], VOLTAGE_MIN_V, VOLTAGE_MAX_V))
        return x
    if mode.feedback == 'servo':
        servo = Servo([compensator], gains, np.array([VOLTAGE_MIN_V]), np.array([VOLTAGE_MAX_V]),
                      dt_s)
        servo.engage(stage.u, stage.x)
        for k in range(n):
            x[k] = stage.x[0]
            servo.target[:] = r[k]
            stage.step(servo.step(stage.x))
        return x
    pid = Pid(gains, np.array([VOLTAGE_MIN_V]), np.array([VOLTAGE_MAX_V]))
    for k in range(n):
        x[k] = stage.x[0]
        stage.step(pid.update(r[k], stage.x, dt_s, ff[k]))
    return x


def experiments(dt_s: float = 1e-3) -> list[Tracking]:
    """Every mode at 1 and 10 Hz with the nominal and the mismatched compensator."""
    out = []
    for f, ref in REFERENCES.items():
        for name, comp in (('nominal', PLANT), ('mismatched', MISMATCHED)):
            for mode in MODES:
                x = run(mode, f, comp, dt_s)
                t = np.arange(x.size) * dt_s
                out.append(Tracking(mode.label, f, name, t, ref.sample(t)[0], x))
    return out


def longest_silence_s(start_s: float, end_s: float, *stamps_s: np.ndarray) -> float:
    """The longest stretch of [start_s, end_s) without a stamp [s] of one of the series:
    how long one process of a loop went unheard (the loop cannot act then). The window's
    edges count, so a series with no stamp in it was silent throughout."""
    longest = 0.0
    for stamps in stamps_s:
        stamps = np.asarray(stamps, float)
        inside = np.sort(stamps[(stamps >= start_s) & (stamps < end_s)])
        longest = max(longest, float(np.max(np.diff(np.r_[start_s, inside, end_s]))))
    return longest


def markdown_table(runs: list[Tracking]) -> str:
    """RMS / max tracking error per mode, frequency and compensator."""
    head = ['mode'] + [f'{f:g} Hz {c}: RMS / max [%]' for f in REFERENCES
                       for c in ('nominal', 'mismatched')]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for mode in MODES:
        cells = [mode.label]
        for f in REFERENCES:
            for c in ('nominal', 'mismatched'):
                r = next(x for x in runs
                         if (x.mode, x.frequency_hz, x.compensator) == (mode.label, f, c))
                cells.append(f'{r.rms_percent():.4g} / {r.max_percent():.4g}')
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


TWIN_SPAN_M = 20e-6


@dataclass(frozen=True)
class TwinMode:
    """A way to drive the twin: which compensator (None: open loop through the model's
    linear gain), with PID or not, servo steps per sample, and the servo's
    target_prediction between samples (hold, ramp or parabola)."""

    label: str
    compensator: str | None
    pid: bool = False
    every: int = 1
    prediction: str = 'hold'
    gains: PidGains | None = None  # with pid: None = the servo's defaults


# PID gains for each servo rate on the twin: of a grid over kp, ki and kd, the best at
# 10 Hz (targets on a parabola) whose 10 um step under the classical compensator
# overshoots at most 10 % and settles to 0.1 % within 300 ms (test_compensation)
TUNED_GAINS = {1: PidGains(kp=1e6, ki=3e9, kd=3e3, derivative_filter_s=1e-3),
               20: PidGains(kp=0.0, ki=3e9, kd=0.0, derivative_filter_s=5e-5)}


TWIN_MODES = (TwinMode('open loop, linear gain', None),
              TwinMode('classical compensator', 'classical'),
              TwinMode('classical compensator + PID', 'classical', pid=True),
              TwinMode('identified compensator', 'identified'),
              TwinMode('identified compensator + PID', 'identified', pid=True),
              TwinMode('in-device servo at 1 kHz, targets ramped (identified + PID)',
                       'identified', True, 1, 'ramp'),
              TwinMode('in-device servo at 1 kHz, targets on a parabola (identified + PID)',
                       'identified', True, 1, 'parabola'),
              TwinMode('in-device servo at 20 kHz (identified + PID)', 'identified', True, 20),
              TwinMode('in-device servo at 20 kHz, targets ramped (identified + PID)',
                       'identified', True, 20, 'ramp'),
              TwinMode('in-device servo at 20 kHz, targets on a parabola (identified + PID)',
                       'identified', True, 20, 'parabola'),
              TwinMode('in-device servo at 1 kHz, targets on a parabola (identified + PID '
                       'tuned for 1 kHz)', 'identified', True, 1, 'parabola', TUNED_GAINS[1]),
              TwinMode('in-device servo at 20 kHz, targets on a parabola (identified + PID '
                       'tuned for 20 kHz)', 'identified', True, 20, 'parabola',
                       TUNED_GAINS[20]))


def twin_tracking(plant: StageParams, classical: StageParams, frequency_hz: float,
                  mode: TwinMode, periods: int = 3, dt_s: float = 1e-3) -> Tracking:
    """One mode on the identified twin of a real stage: a 0 -> 20 um rounded triangle
    (from the twin's position at 0 V) sampled every dt_s, each sample's target given just
    after the control step at its instant (as a host answering joint_states gives it, and
    as the stage takes a target between two ticks); the compensators' feedforward is
    the servo's (the inverse of the model's quasi-static output), with PID or without, at
    mode.every servo steps per sample, the targets between samples as mode.prediction
    gives them (as the stage's target_prediction: held, or continued along the slope from
    the one before or along the parabola, that slope the feedforward's velocity)."""
    ref = RoundedTriangle(TWIN_SPAN_M, frequency_hz, 0.05 / frequency_hz)
    n = int(round(periods / frequency_hz / dt_s))
    t = np.arange(n) * dt_s
    stage = PiezoStage(plant, dt_s)
    stage.step(0.0)
    r = ref.sample(t)[0] + stage.position[0]
    low, high = np.array([-150.0]), np.array([150.0])
    x = np.empty(n)
    if mode.compensator is None:
        gain = float(simulate(np.linspace(0.0, 150.0, 300), dt_s, plant).displacement[-1]
                     - stage.position[0]) / 150.0
        for k in range(n):
            x[k] = stage.position[0]
            stage.step(np.clip((r[k] - r[0]) / gain, low, high))
        return Tracking(mode.label, frequency_hz, 'twin', t, r, x)
    every = mode.every
    gains = (mode.gains or PidGains()) if mode.pid else PidGains(kp=0.0, ki=0.0)
    model = classical if mode.compensator == 'classical' else plant
    stage = PiezoStage(plant, dt_s / every)
    stage.step(0.0)
    servo = Servo([model], gains, low, high, dt_s / every)
    servo.target[:] = stage.position  # taken over where it rests: no bias held
    servo.engage(stage.u, stage.position)
    ramp = target_ramp(mode.prediction, 1)
    h_ns = round(dt_s * 1e9) // every
    for k in range(n):
        x[k] = stage.position[0]
        for j in range(every):
            stage.step(servo.step(stage.position) if ramp is None else
                       servo.step_ramped(stage.position, ramp, (k * every + j) * h_ns))
            if j == 0:  # sample k's target comes after its control step, as at the stage
                if ramp is not None:
                    ramp.set(k * every * h_ns, r[k:k + 1], None, servo.target)
                servo.target[:] = r[k]
    return Tracking(mode.label, frequency_hz, 'twin', t, r, x)


def twin_table(plant: StageParams, classical: StageParams) -> str:
    """RMS / max tracking error of each mode on the twin, at 1 and 10 Hz, in % of the span."""
    lines = ['| mode | 1 Hz: RMS / max [%] | 10 Hz: RMS / max [%] |', '|---|---|---|']
    for mode in TWIN_MODES:
        cells = []
        for f in (1.0, 10.0):
            run = twin_tracking(plant, classical, f, mode)
            e = run.error_m[run.time_s >= 1.0 / f]
            cells.append(f'{rms_percent(e, TWIN_SPAN_M):.3g} / '
                         f'{100 * float(np.max(np.abs(e))) / TWIN_SPAN_M:.3g}')
        lines.append(f'| {mode.label} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'
