"""Stage parameters (paper Table 1) and their validation."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

RATE_HZ_MIN = 1.0
RATE_HZ_MAX = 20000.0
VOLTAGE_MIN_V, VOLTAGE_MAX_V = -30.0, 150.0  # the amplifier's range, unless set
STROKE_MAX_M = 1.0  # no piezo stage moves further: a position beyond is refused, not clamped
# no drive signal comes near this: a voltage beyond (1e308 V, which overflows sums and
# products) is an error of units, refused, not clamped
DRIVE_VOLTS_MAX = 1e6


class ParameterError(ValueError):
    """A parameter value or combination that the stage cannot accept."""


BOUC_WEN, PRANDTL_ISHLINSKII = 'bouc_wen', 'prandtl_ishlinskii'
HYSTERESIS_MODELS = (BOUC_WEN, PRANDTL_ISHLINSKII)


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
        d_quadratic: Quadratic input term [m/V^2]: the force is k (d u + d_quadratic u^2 - z)
            + f_ext, an asymmetric static map (0: eq 11).
        sensor_offset: The sensor's zero [m]: the measured position is the stage's plus it
            (moves no mass, unlike f_ext).
        creep_gains: Gain of each creep element [m/V].
        creep_time_constants_s: Time constant of each creep element [s]: element i follows
            c' = (g_i u - c) / tau_i and adds c to the measured position.
        hysteresis: 'bouc_wen' (eq 12, alpha, beta, gamma) or 'prandtl_ishlinskii'.
        pi_thresholds: Prandtl-Ishlinskii: each stop operator's threshold r_i > 0 [V],
            increasing.
        pi_weights: Prandtl-Ishlinskii: each stop's weight w_i >= 0 [m/V]; z = sum w_i
            E_i[u] with E_i = clip(E_i + du, -r_i, r_i), so d u - z is the play operators'
            sum with weight d - sum(w) at threshold 0 and w_i at r_i.
    """

    m: float = 2.17
    b: float = 4378.67
    k: float = 3.0e5
    d: float = 9.013e-7
    alpha: float = 0.38
    beta: float = 0.0335
    gamma: float = 0.0295
    f_ext: float = 0.0
    d_quadratic: float = 0.0
    sensor_offset: float = 0.0
    creep_gains: tuple[float, ...] = ()
    creep_time_constants_s: tuple[float, ...] = ()
    hysteresis: str = BOUC_WEN
    pi_thresholds: tuple[float, ...] = ()
    pi_weights: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        """Reject invalid values at construction, so no invalid instance ever exists."""
        for f in fields(self):
            if f.name in ELEMENTS:
                object.__setattr__(self, f.name, _numbers(f.name, getattr(self, f.name)))
                continue
            if f.name == 'hysteresis':
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f'{f.name} must be a number, got {value!r}')
            if not math.isfinite(value):
                raise ParameterError(f'{f.name} must be finite, got {value}')
        self._check_elements()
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

    def _check_elements(self) -> None:
        if self.hysteresis not in HYSTERESIS_MODELS:
            raise ParameterError(f'hysteresis must be one of {", ".join(HYSTERESIS_MODELS)}, '
                                 f'got {self.hysteresis!r}')
        if len(self.creep_gains) != len(self.creep_time_constants_s):
            raise ParameterError(f'{len(self.creep_gains)} creep_gains for '
                                 f'{len(self.creep_time_constants_s)} creep_time_constants_s')
        if any(tau <= 0.0 for tau in self.creep_time_constants_s):
            raise ParameterError(f'creep_time_constants_s must be > 0, got '
                                 f'{list(self.creep_time_constants_s)}')
        r, w = self.pi_thresholds, self.pi_weights
        if self.hysteresis != PRANDTL_ISHLINSKII:
            if r or w:
                raise ParameterError("pi_thresholds and pi_weights need hysteresis "
                                     "'prandtl_ishlinskii'")
            return
        if not r or len(r) != len(w):
            raise ParameterError(f'prandtl_ishlinskii needs as many pi_weights as '
                                 f'pi_thresholds (at least one), got {len(w)} and {len(r)}')
        if r[0] <= 0.0 or any(b <= a for a, b in zip(r, r[1:])):
            raise ParameterError(f'pi_thresholds must be > 0 and increasing, got {list(r)}')
        if min(w) < 0.0:
            raise ParameterError(f'pi_weights must be >= 0, got {list(w)}')
        if math.fsum(w) > self.d * (1.0 + 1e-12):  # round-off of a fit's sum allowed
            raise ParameterError(f'pi_weights must sum to d or less (the play of threshold 0 '
                                 f'weighs d - sum(w) >= 0), got {math.fsum(w):g} > '
                                 f'd = {self.d:g}')

    @property
    def hysteresis_bound(self) -> float:
        """Largest |z| reachable from rest: alpha d / (beta + gamma) (inf if that is 0), or
        sum w_i r_i of the stops."""
        if self.hysteresis == PRANDTL_ISHLINSKII:
            return math.fsum(w * r for w, r in zip(self.pi_weights, self.pi_thresholds))
        c = self.beta + self.gamma
        return math.inf if c == 0.0 else self.alpha * self.d / c

    @property
    def classical(self) -> bool:
        """The paper's model: Bouc-Wen, no quadratic term, creep or sensor offset."""
        return (self.hysteresis == BOUC_WEN and not self.creep_gains
                and self.d_quadratic == 0.0 and self.sensor_offset == 0.0)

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

    def as_dict(self) -> dict[str, Any]:
        """Return the parameters as a plain dict."""
        return asdict(self)


def _numbers(name: str, value: Any) -> tuple[float, ...]:
    """value as a tuple of finite floats (None: empty, as ROS gives an unset array)."""
    if value is None:
        return ()
    if isinstance(value, (str, bytes, bool)) or not hasattr(value, '__len__'):
        raise ParameterError(f'{name} must be a list of numbers, got {value!r}')
    values = list(value)
    if not all(isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
               for v in values):
        raise ParameterError(f'{name} must hold numbers, got {values!r}')
    if not all(math.isfinite(v) for v in values):
        raise ParameterError(f'{name} must be finite, got {values!r}')
    return tuple(float(v) for v in values)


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
# the real stage's additions: numbers per joint, and elements (a list shared by all joints,
# or for the gains and weights also one list per joint, one after another)
EXTENSIONS = ('d_quadratic', 'sensor_offset')
SHARED = {'creep_gains': 'creep_time_constants_s', 'pi_weights': 'pi_thresholds'}
ELEMENTS = ('creep_gains', 'creep_time_constants_s', 'pi_thresholds', 'pi_weights')
MODEL = PHYSICAL + EXTENSIONS + ELEMENTS + ('hysteresis',)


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


def per_joint_elements(name: str, value: Any, elements: int,
                       joints: int) -> list[tuple[float, ...]]:
    """A list parameter's elements for each joint: one list for all, or (joints > 1) the
    joints' lists one after another.

    Raises:
        ParameterError: If the length fits neither.
    """
    values = _numbers(name, value)
    if joints > 1 and len(values) == elements * joints and len(values) != elements:
        return [values[i * elements:(i + 1) * elements] for i in range(joints)]
    if len(values) != elements:
        raise ParameterError(f'{name} has {len(values)} values for {elements} element(s)'
                             + (f' ({elements} for every joint, or {elements * joints}: '
                                f'{elements} for each of {joints} joints)' if joints > 1
                                else ''))
    return [values] * joints


def joint_params(values: dict[str, Any], joint_names: list[str]) -> tuple[StageParams, ...]:
    """StageParams of each joint from values that are numbers or per-joint lists (the names
    of MODEL that values lack keep their defaults).

    Raises:
        ParameterError: Naming the joint, if one joint's set is invalid.
    """
    names = list(joint_names)
    defaults = StageParams()
    given = {f: values.get(f, getattr(defaults, f)) for f in MODEL}
    columns = {f: per_joint(f, given[f], len(names)) for f in PHYSICAL + EXTENSIONS}
    for gains, shared in SHARED.items():
        elements = _numbers(shared, given[shared])
        columns[shared] = [elements] * len(names)
        columns[gains] = per_joint_elements(gains, given[gains], len(elements), len(names))
    if not isinstance(given['hysteresis'], str):
        raise ParameterError(f'hysteresis must be one of {", ".join(HYSTERESIS_MODELS)}, got '
                             f'{given["hysteresis"]!r}')
    joints = []
    for i, joint in enumerate(names):
        try:
            joints.append(StageParams(hysteresis=given['hysteresis'],
                                      **{f: c[i] for f, c in columns.items()}))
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
        checks['k d_quadratic u^2 at the voltage limits'] = p.k * p.d_quadratic * u * u
        checks['the creep at the voltage limits'] = sum(abs(g) * u for g in p.creep_gains)
        checks['k sum(w r) of the stops'] = p.k * p.hysteresis_bound \
            if p.hysteresis == PRANDTL_ISHLINSKII else 0.0
        checks['the sensor offset'] = p.sensor_offset
        # the state's scale: the equilibria the limits give (z within its reach), doubled
        # for a transient between two of them, and the speed the fastest pole gives it
        reach = min(p.hysteresis_bound, p.alpha * p.d * 2.0 * u)
        travel = 4.0 * (abs(p.d) * u + abs(p.d_quadratic) * u * u + reach + abs(p.f_ext / p.k))
        speed = travel * (2.0 * s + math.sqrt(w2))
        checks['the largest travel'], checks['the largest speed'] = travel, speed
        for duration in (1e-9, dt_s, 3600.0):
            try:
                total = sum(abs(x) for x in zoh(p.m, p.b, p.k, duration))
            except (ValueError, OverflowError):  # math.sqrt(nan), math.exp(huge)
                total = math.inf
            checks[f'the ZOH coefficients for {duration:g} s'] = total
            # a step multiplies the state and the force by them
            checks[f'a step of {duration:g} s'] = total * max(travel, speed, p.k * travel)
        bad = [what for what, value in checks.items() if not math.isfinite(value)]
        if bad:
            raise ParameterError(f'joint {name!r}: {", ".join(bad)} would overflow with '
                                 f'm={p.m:g}, b={p.b:g}, k={p.k:g}, d={p.d:g}, '
                                 f'alpha={p.alpha:g}')
