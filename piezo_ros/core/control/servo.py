"""The servo a piezo controller runs: sensor, feedforward through the inverse hysteresis, PID.

At each step it reads the position sensor, turns the target into the quasi-static input
d u - z it needs, inverts the compensator's hysteresis for the feedforward voltage and adds
the PID's correction. A target the voltage limits cannot reach is clamped to what the
limits give (and counted); the PID does not wind up there. Held targets carry no
derivative, so the PID takes up the stage's lag; targets given with their velocity (a
ramp's) also get the inverse dynamics a ramp needs: the feedforward aims
`velocity * (lead + b/k)` ahead of the target (`ramp_lead`).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_ros.core.control.inverse import inverse_of
from piezo_ros.core.control.pid import Pid, PidGains
from piezo_ros.core.model.discretize import zoh
from piezo_ros.core.model.params import ParameterError, StageParams


def ramp_lead(p: StageParams, dt_s: float) -> float:
    """Where in a step of dt_s a ramp's value must be taken for the voltage held over the
    step to put the stage on the ramp at the samples, as a fraction of the step.

    With the ramp's lag b/k added to the quasi-static target, what is left of a held ramp
    is a sawtooth; its periodic response at the samples must be what the lead adds. That
    is x* = (I - Phi)^-1 Gamma_1, Gamma_1 the response over a step to the ramp w = t,
    lead = x*_0 / dt_s: 1/2 for a stage slow against the step, near 1 for one that settles
    within it (a stiff stage's resonance under a slow servo). 1/2 where I - Phi is singular
    (an undamped resonance at a multiple of the step's frequency).
    """
    p00, p01, p10, p11, g0, g1 = zoh(p.m, p.b, p.k, dt_s)
    # Gamma_1 = h Gamma_0 - h A^-1 Phi B + A^-1 Gamma_0, with B = (0, k/m),
    # A^-1 = ((-b/k, -m/k), (1, 0)), A^-1 B = (-1, 0) and Gamma_0 = k (g0, g1)
    h, k = dt_s, p.k
    r0 = h * k * g0 + h * p00 - p.b * g0 - p.m * g1
    r1 = h * k * g1 + h * p10 + k * g0
    det = (1.0 - p00) * (1.0 - p11) - p01 * p10  # of I - Phi
    lead = ((1.0 - p11) * r0 + p01 * r1) / (det * h) if det != 0.0 else 0.5
    return lead if math.isfinite(lead) else 0.5


@dataclass(frozen=True)
class SensorModel:
    """A position sensor: first-order bandwidth, white noise and resolution, all off by
    default (then the reading is the true x).

    Attributes:
        noise_rms_m: Standard deviation of white noise on each reading [m]; 0 = none.
        resolution_m: Quantisation step of the reading [m]; 0 = none.
        bandwidth_hz: Corner frequency of a first-order lag [Hz]; 0 = none.
        seed: Seed of the noise (the same readings on every run).
    """

    noise_rms_m: float = 0.0
    resolution_m: float = 0.0
    bandwidth_hz: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ('noise_rms_m', 'resolution_m', 'bandwidth_hz'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and 0.0 <= value <= 1e6):
                raise ParameterError(f'{name} must be in [0, 1e6], got {value!r}')


class Sensor:
    """Readings of a SensorModel, one per step of dt_s, in order."""

    def __init__(self, model: SensorModel, joints: int, dt_s: float) -> None:
        self.model = model
        self._rng = np.random.default_rng(model.seed)
        self._lag = math.exp(-2.0 * math.pi * model.bandwidth_hz * dt_s) \
            if model.bandwidth_hz else 0.0
        self._filtered: np.ndarray | None = None
        self._joints = joints

    def read(self, x: np.ndarray) -> np.ndarray:
        """The reading of true positions x [m] (exact discretisation of the lag)."""
        m = self.model
        if self._filtered is None or not self._lag:
            self._filtered = np.array(x, float)
        else:
            self._filtered = self._lag * self._filtered + (1.0 - self._lag) * x
        reading = self._filtered
        if m.noise_rms_m:
            reading = reading + self._rng.normal(0.0, m.noise_rms_m, self._joints)
        if m.resolution_m:
            reading = np.round(reading / m.resolution_m) * m.resolution_m
        return reading

    def read_one(self, x: float) -> float:
        """`read` of one joint's position [m], on floats (the same arithmetic)."""
        m = self.model
        reading = x
        if self._lag:
            if self._filtered is not None:
                reading = self._lag * self._filtered.item() + (1.0 - self._lag) * x
            self._filtered = np.array([reading])
        if m.noise_rms_m:
            reading = reading + self._rng.normal(0.0, m.noise_rms_m)
        if m.resolution_m:
            reading = float(np.round(reading / m.resolution_m)) * m.resolution_m
        return reading


class Servo:
    """Position control of every joint at one step rate.

    Args:
        compensator: The controller's model of each joint (by default the plant's).
        gains: PID gains.
        voltage_min, voltage_max: The amplifier's limits, per joint.
        dt_s: The control period.
        feedforward: Add the inverse hysteresis's voltage for the target.
        sensor: The position sensor.
    """

    def __init__(self, compensator: Sequence[StageParams], gains: PidGains,
                 voltage_min: np.ndarray, voltage_max: np.ndarray, dt_s: float,
                 feedforward: bool = True, sensor: SensorModel = SensorModel()) -> None:
        self.compensator = tuple(compensator)
        # refuses a model without a unique inverse
        self.inverse = inverse_of(self.compensator, dt_s, voltage_min, voltage_max)
        self.pid = Pid(gains, voltage_min, voltage_max)
        self.voltage_min = np.asarray(voltage_min, float)
        self.voltage_max = np.asarray(voltage_max, float)
        self.dt_s = dt_s
        self.feedforward = feedforward
        self.sensor = Sensor(sensor, len(self.compensator), dt_s)
        self.target = np.zeros(len(self.compensator))
        self.targets_clamped = 0  # steps at which a target was out of reach
        self.reading = np.zeros(len(self.compensator))
        # the quasi-static displacement is d u - z + f_ext / k
        self._offset = np.array([p.f_ext / p.k for p in self.compensator])
        # how far ahead of a target moving at its velocity the feedforward aims [s]
        self._lead_s = np.array([ramp_lead(p, dt_s) * dt_s + p.b / p.k
                                 for p in self.compensator])
        self._one = (self._offset.item(), self.voltage_min.item(), self.voltage_max.item(),
                     self._lead_s.item()) if self._offset.size == 1 else None

    def engage(self, u: np.ndarray, x: np.ndarray) -> None:
        """Take over from voltages u at true positions x, without a jump: the compensator
        starts from u and the integrator takes up the rest. The target stays where it is."""
        self.inverse.reset()
        self.inverse.apply(u)
        reading = self.sensor.read(x)
        ff = self._feedforward(self.target) if self.feedforward else 0.0
        self.pid.track(u, ff, self.target - reading)

    def step(self, x: np.ndarray, dt_s: float | None = None,
             velocity: np.ndarray | None = None) -> np.ndarray:
        """The voltages for the next step, from the true positions x now (dt_s: the time
        since the last step, when it is not the servo's period; velocity: the targets'
        [m/s], where they are known to move so).

        Raises:
            ParameterError: If a position is NaN or infinite (nothing changes: it would stay
                in the sensor's lag and the integrator for good).
        """
        h = self.dt_s if dt_s is None else dt_s
        if self._one is not None:
            return np.array([self._step_one(x, h, 0.0 if velocity is None else velocity.item())])
        x = np.asarray(x, float)
        if not np.isfinite(x).all():
            raise ParameterError(f'positions must be finite, got {x.tolist()}')
        self.reading = self.sensor.read(x)
        lo = self.inverse.output(self.voltage_min)
        lo += self._offset
        hi = self.inverse.output(self.voltage_max)
        hi += self._offset
        # the targets, clamped to the positions the voltage limits give from here
        target = np.minimum(np.maximum(self.target, lo), hi)  # cheaper than np.clip
        if (target != self.target).any():
            self.targets_clamped += 1
        aim = target if velocity is None else np.minimum(np.maximum(
            self.target + velocity * self._lead_s, lo), hi)
        ff = self._feedforward(aim) if self.feedforward else 0.0
        u = self.pid.update(target, self.reading, h, ff)
        self.inverse.apply(u)
        return u

    def step_ramped(self, x: np.ndarray, ramp: TargetRamp, t_ns: int,
                    dt_s: float | None = None) -> np.ndarray:
        """`step` with the ramp's targets at t_ns and, while they move, their velocity
        (before the ramp's first target: `step` on the targets held)."""
        if self._one is not None:  # floats throughout, as `step`
            now = ramp.at_one(t_ns)
            if now is None:
                return self.step(x, dt_s)
            self.target[0] = now[0]
            return np.array([self._step_one(x, self.dt_s if dt_s is None else dt_s, now[1])])
        now = ramp.at(t_ns)
        if now is None:
            return self.step(x, dt_s)
        self.target[:] = now
        return self.step(x, dt_s, ramp.velocity(t_ns))

    def _step_one(self, x: np.ndarray | float, dt_s: float, velocity: float) -> float:
        """`step` of a one-joint servo on floats: the same arithmetic as the arrays' path,
        in the same order, at a fraction of the cost."""
        position = x if type(x) is float else float(np.asarray(x).item())
        if not math.isfinite(position):
            raise ParameterError(f'positions must be finite, got {[position]}')
        reading = self.sensor.read_one(position)
        self.reading[0] = reading
        offset, voltage_min, voltage_max, lead_s = self._one
        inverse = self.inverse
        target = self.target.item()
        reachable = target
        aim = target + velocity * lead_s if velocity else target
        if not (inverse.reaches_one(target - offset, voltage_min, voltage_max) and (
                aim == target or inverse.reaches_one(aim - offset, voltage_min, voltage_max))):
            lo = inverse.output_one(voltage_min) + offset
            hi = inverse.output_one(voltage_max) + offset
            reachable = min(max(target, lo), hi)
            aim = min(max(aim, lo), hi)
            if reachable != target:
                self.targets_clamped += 1
        ff = min(max(inverse.solve_one(aim - offset), voltage_min), voltage_max) \
            if self.feedforward else 0.0
        u = self.pid.update_one(reachable, reading, dt_s, ff)
        inverse.apply_one(u)
        return u

    def _feedforward(self, target: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(self.inverse.solve(target - self._offset),
                                     self.voltage_min), self.voltage_max)


TARGET_PREDICTIONS = ('hold', 'ramp', 'parabola')
# a parabola only through targets that came at like intervals (a trajectory sent sample by
# sample): its bend then moves the target by at most the difference of the last two steps
PARABOLA_SPAN_RATIO = 1.5


class TargetRamp:
    """Targets between a host's samples for a servo that runs faster than they come: each
    joint's last target continued along the slope from the one before (or, with parabola,
    along the parabola through the last three, where they came at like intervals), for at
    most the interval between the last two (a trajectory sent sample by sample is then
    followed between its samples; a target that stops coming is held)."""

    def __init__(self, joints: int, parabola: bool = False) -> None:
        self._value = None
        self._parabola = parabola
        self._t_ns = np.zeros(joints, np.int64)
        self._slope = np.zeros(joints)  # [m/ns]
        self._span_ns = np.zeros(joints, np.int64)
        # the parabola's second divided difference [m/ns^2]; 0: a ramp
        self._bend = np.zeros(joints)

    def set(self, t_ns: int, values: np.ndarray, joints: np.ndarray | None,
            held: np.ndarray) -> None:
        """Targets of every joint (or of those indexed by joints) given at t_ns; held: the
        servo's targets until then."""
        index = slice(None) if joints is None else joints
        values = np.broadcast_to(np.asarray(values, float), self._slope[index].shape)
        if self._value is None:  # the first: held, the joints not given at the servo's
            self._value = np.array(held, float)
            self._value[index] = values
            self._t_ns[:] = t_ns
            return
        span = t_ns - self._t_ns[index]
        step = values - self._value[index]
        slope = np.where(span > 0, step / np.maximum(span, 1), 0.0)
        if self._parabola:
            before = self._span_ns[index]  # 0 until a joint has had a slope
            alike = (before > 0) & (span > 0) & (span <= PARABOLA_SPAN_RATIO * before) & (
                before <= PARABOLA_SPAN_RATIO * span)
            self._bend[index] = np.where(alike, (slope - self._slope[index]) / np.maximum(
                span + before, 1), 0.0)
        self._slope[index] = slope
        self._span_ns[index] = span
        self._value[index] = values
        self._t_ns[index] = t_ns

    def at(self, t_ns: int) -> np.ndarray | None:
        """The targets at t_ns (None before the first is given)."""
        if self._value is None:
            return None
        ahead = np.maximum(np.minimum(t_ns - self._t_ns, self._span_ns), 0)
        # Newton's form through the last two targets (and the one before, by the bend)
        return self._value + ahead * (self._slope + self._bend * (ahead + self._span_ns))

    def velocity(self, t_ns: int) -> np.ndarray:
        """The targets' velocity [m/s] at t_ns: each joint's slope (the parabola's there)
        while it goes on, its end included (where a servo one interval behind the targets
        takes them: the next one is due), 0 once it is held (after its end, or before the
        second target)."""
        since = t_ns - self._t_ns
        return np.where((since >= 0) & (since <= self._span_ns), (
            self._slope + self._bend * (2 * since + self._span_ns)) * 1e9, 0.0)

    def at_one(self, t_ns: int) -> tuple[float, float] | None:
        """`at` and `velocity` of a one-joint ramp, on floats (the same arithmetic)."""
        if self._value is None:
            return None
        since, span, slope = t_ns - self._t_ns.item(), self._span_ns.item(), self._slope.item()
        bend = self._bend.item()
        ahead = max(min(since, span), 0)
        return (self._value.item() + ahead * (slope + bend * (ahead + span)),
                (slope + bend * (2 * since + span)) * 1e9 if 0 <= since <= span else 0.0)


def target_ramp(prediction: str, joints: int) -> TargetRamp | None:
    """The TargetRamp of a target_prediction (None for hold: the targets as given)."""
    return None if prediction == 'hold' else TargetRamp(joints, prediction == 'parabola')


SLEW_NONE_V_PER_S = 1.0e12  # a parameter value meaning no slew limit (ROS has no inf default)


TARGET_PREDICTION = (
    'target_prediction', TARGET_PREDICTIONS[0],
    'between targets, hold the last (hold), continue it along the slope from the one before '
    '(ramp) or along the parabola through the last three where they came at like intervals '
    '(parabola), for at most their interval, its end included: a faster servo then follows '
    'a trajectory sent sample by sample, and the feedforward aims ahead by its slope')
COMPENSATOR_FILE = (
    'compensator_params_file', '',
    "a piezo_stage parameter file (piezo_identify's output) whose model the compensator "
    "takes, by joint name (a file of one joint: for every joint); '' = the compensator_* "
    'values')


def servo_settings(values: dict, joint_names: Sequence[str]
                   ) -> tuple[tuple[StageParams, ...], PidGains]:
    """The compensator (from compensator_params_file, or the compensator_<name> values,
    numbers or per-joint lists) and the gains of a servo, as nodes declare them (their
    target_prediction checked too).

    Raises:
        ParameterError: If the compensator cannot be read, has no unique inverse (the
            classical model; check_compensator checks any model), a gain is invalid or the
            target_prediction unknown.
    """
    from piezo_ros.core.control.inverse import check_invertible
    from piezo_ros.core.model.params import PHYSICAL, joint_params
    from piezo_ros.core.paramfile import compensator_joints

    if values.get('compensator_params_file'):
        compensator = compensator_joints(values['compensator_params_file'], list(joint_names))
    else:
        compensator = joint_params({n: values[f'compensator_{n}'] for n in PHYSICAL},
                                   list(joint_names))
        check_invertible(compensator)
    if values['target_prediction'] not in TARGET_PREDICTIONS:
        raise ParameterError(f'target_prediction must be one of {", ".join(TARGET_PREDICTIONS)}'
                             f', got {values["target_prediction"]!r}')
    slew = values['slew_v_per_s']
    gains = PidGains(kp=values['kp'], ki=values['ki'], kd=values['kd'],
                     derivative_filter_s=values['derivative_filter_s'],
                     slew_v_per_s=math.inf if slew >= SLEW_NONE_V_PER_S else slew)
    return compensator, gains


def check_compensator(compensator: Sequence[StageParams], dt_s: float,
                      voltage_min: Sequence[float], voltage_max: Sequence[float]) -> None:
    """Refuse a compensator whose model has no unique inverse over the voltage range.

    Raises:
        ParameterError: With the reason.
    """
    inverse_of(compensator, dt_s, np.asarray(voltage_min, float),
               np.asarray(voltage_max, float))
