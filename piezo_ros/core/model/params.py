"""Stage parameters (paper Table 1) and their validation."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

RATE_HZ_MIN = 1.0
RATE_HZ_MAX = 20000.0
VOLTAGE_MIN_V, VOLTAGE_MAX_V = -30.0, 150.0  # the amplifier's range, unless set
STROKE_MAX_M = 1.0  # no piezo stage moves further: a position beyond is refused, not clamped


class ParameterError(ValueError):
    """A parameter value or combination that the stage cannot accept."""


@dataclass(frozen=True)
class StageParams:
    """Physical parameters of eqs 11-12, in SI units; defaults are the paper's Table 1.

    Attributes:
        m: Moving mass [kg].
        b: Damping coefficient [N s/m].
        k: Stiffness [N/m].
        d: Piezoelectric constant [m/V].
        alpha: Bouc-Wen gain (dimensionless).
        beta: Bouc-Wen shape parameter [1/V].
        gamma: Bouc-Wen shape parameter [1/V].
        f_ext: External force [N].
    """

    m: float = 2.17
    b: float = 4378.67
    k: float = 3.0e5
    d: float = 9.013e-7
    alpha: float = 0.38
    beta: float = 0.0335
    gamma: float = 0.0295
    f_ext: float = 0.0

    def __post_init__(self) -> None:
        """Reject invalid values at construction, so no invalid instance ever exists."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f'{f.name} must be a number, got {value!r}')
            if not math.isfinite(value):
                raise ParameterError(f'{f.name} must be finite, got {value}')
        for name in ('m', 'k', 'd'):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f'{name} must be > 0, got {getattr(self, name)}')
        if self.b < 0.0:
            raise ParameterError(f'b must be >= 0, got {self.b}')
        if self.alpha < 0.0:
            raise ParameterError(f'alpha must be >= 0, got {self.alpha}')
        if self.beta < abs(self.gamma):
            raise ParameterError(
                f'beta must be >= |gamma| (bounded hysteresis), got beta={self.beta}, '
                f'gamma={self.gamma}')

    @property
    def hysteresis_bound(self) -> float:
        """Largest |z| reachable from rest: alpha d / (beta + gamma), or inf if that is 0."""
        c = self.beta + self.gamma
        return math.inf if c == 0.0 else self.alpha * self.d / c

    def with_values(self, **values: Any) -> StageParams:
        """Return a copy with some values replaced (validated as a whole).

        Raises:
            ParameterError: If a name is unknown or the result is invalid.
        """
        unknown = set(values) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError(f'unknown stage parameter(s): {", ".join(sorted(unknown))}')
        return replace(self, **{k: float(v) if isinstance(v, int) and not isinstance(v, bool)
                                else v for k, v in values.items()})

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as a plain dict."""
        return asdict(self)


def finite(value: float, what: str) -> float:
    """value, if it is a finite number; else ParameterError naming what it is."""
    if not math.isfinite(value):
        raise ParameterError(f'{what} must be finite, got {value}')
    return value


def validate_rate(rate_hz: float) -> float:
    """Check a stage or publish rate.

    Raises:
        ParameterError: If rate_hz is not finite or outside [RATE_HZ_MIN, RATE_HZ_MAX].
    """
    if not math.isfinite(rate_hz) or not RATE_HZ_MIN <= rate_hz <= RATE_HZ_MAX:
        raise ParameterError(
            f'rate_hz must be in [{RATE_HZ_MIN:g}, {RATE_HZ_MAX:g}], got {rate_hz}')
    return float(rate_hz)


def validate_voltage_range(voltage_min: float, voltage_max: float) -> tuple[float, float]:
    """Check the amplifier's voltage range.

    Raises:
        ParameterError: If either bound is not finite or voltage_min >= voltage_max.
    """
    if not (math.isfinite(voltage_min) and math.isfinite(voltage_max)):
        raise ParameterError(
            f'voltage limits must be finite, got [{voltage_min}, {voltage_max}]')
    if voltage_min >= voltage_max:
        raise ParameterError(
            f'voltage_min must be < voltage_max, got {voltage_min} >= {voltage_max}')
    return float(voltage_min), float(voltage_max)


PHYSICAL = ('m', 'b', 'k', 'd', 'alpha', 'beta', 'gamma', 'f_ext')


def yaml_float_hint(name: str, value: Any) -> str | None:
    """Why a number meant for `name` arrived as a string, and how to write it, or None.

    ROS parameters are YAML 1.1, where a float needs a dot and a signed exponent:
    `ros2 param set ... b 1e308` sends the string '1e308'.
    """
    if not isinstance(value, str):
        return None
    try:
        number = float(value)
    except ValueError:
        return None
    if not math.isfinite(number):
        return None
    mantissa, e, exponent = repr(number).partition('e')
    written = (mantissa if '.' in mantissa else mantissa + '.0') \
        + (e + exponent if exponent.startswith(('+', '-')) else e and e + '+' + exponent)
    return (f'{name} arrived as the string {value!r}: ROS reads parameters as YAML 1.1, where '
            f'a float needs a dot (write {written})')


def per_joint(name: str, value: Any, joints: int) -> list[float]:
    """A parameter's value for each joint: a number for all of them, or one per joint.

    Raises:
        ParameterError: If it is neither, or the list has the wrong length.
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [float(value)] * joints
    if isinstance(value, (str, bytes, bool)) or not hasattr(value, '__len__'):
        raise ParameterError(yaml_float_hint(name, value) or f'{name} must be a number or '
                             f'{joints} numbers (one per joint), got {value!r}')
    values = list(value)
    if len(values) != joints:
        raise ParameterError(f'{name} has {len(values)} values for {joints} joint(s)')
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise ParameterError(f'{name} must hold numbers, got {values!r}')
    return [float(v) for v in values]


def joint_params(values: dict[str, Any], joint_names: list[str]) -> tuple[StageParams, ...]:
    """StageParams of each joint from values that are numbers or per-joint lists.

    Raises:
        ParameterError: Naming the joint, if one joint's set is invalid.
    """
    names = list(joint_names)
    columns = {f: per_joint(f, values[f], len(names)) for f in PHYSICAL}
    joints = []
    for i, joint in enumerate(names):
        try:
            joints.append(StageParams(**{f: columns[f][i] for f in PHYSICAL}))
        except ParameterError as exc:
            raise ParameterError(f'joint {joint!r}: {exc}') from None
    return tuple(joints)


def joint_limits(values: dict[str, Any], joints: int) -> tuple[list[float], list[float]]:
    """voltage_min and voltage_max of each joint, from numbers or per-joint lists.

    Raises:
        ParameterError: If a joint's range is invalid.
    """
    low, high = (per_joint(k, values[k], joints) for k in ('voltage_min', 'voltage_max'))
    for lo, hi in zip(low, high):
        validate_voltage_range(lo, hi)
    return low, high


def validate_joint_names(names: Any) -> list[str]:
    """Check joint names: one or more distinct, non-empty strings.

    Raises:
        ParameterError: If not.
    """
    if isinstance(names, str) or not hasattr(names, '__len__') or not names:
        raise ParameterError(f'joint_names must be a non-empty list of strings, got {names!r}')
    names = list(names)
    if not all(isinstance(n, str) and n for n in names):
        raise ParameterError(f'joint_names must be non-empty strings, got {names!r}')
    if len(set(names)) != len(names):
        raise ParameterError(f'joint_names must be distinct, got {names!r}')
    return names


def check_finite_model(joints: tuple[StageParams, ...], joint_names: list[str],
                       voltage_min: list[float], voltage_max: list[float], dt_s: float) -> None:
    """Check that these parameters keep the model finite, not only valid in sign.

    Finite but absurd values (b = 1e308, m = 1e-310, alpha = 1e308) overflow the
    discretisation or the hysteresis; so every intermediate of the closed forms must stay
    finite: the poles, the ZOH coefficients for a step of 1 ns, of dt_s and of an hour, the
    hysteresis asymptotes alpha d / (beta +- gamma) and the largest forces.

    Raises:
        ParameterError: Naming the joint and what would overflow.
    """
    from piezo_ros.core.model.discretize import zoh

    for name, p, lo, hi in zip(joint_names, joints, voltage_min, voltage_max):
        u = max(abs(lo), abs(hi))
        s, w2 = p.b / (2.0 * p.m), p.k / p.m
        checks = {'b / (2 m) squared': s * s, 'k / m': w2, 'k d u at the voltage limits':
                  p.k * p.d * u, 'alpha d': p.alpha * p.d, 'f_ext / k': p.f_ext / p.k}
        for c in (p.beta + p.gamma, p.beta - p.gamma):
            if c > 0.0:
                checks['k alpha d / (beta +- gamma)'] = p.k * p.alpha * p.d / c
        for duration in (1e-9, dt_s, 3600.0):
            try:
                total = sum(abs(x) for x in zoh(p.m, p.b, p.k, duration))
            except (ValueError, OverflowError):  # math.sqrt(nan), math.exp(huge)
                total = math.inf
            checks[f'the ZOH coefficients for {duration:g} s'] = total
        bad = [what for what, value in checks.items() if not math.isfinite(value)]
        if bad:
            raise ParameterError(f'joint {name!r}: {", ".join(bad)} would overflow with '
                                 f'm={p.m:g}, b={p.b:g}, k={p.k:g}, d={p.d:g}, '
                                 f'alpha={p.alpha:g}')
