"""Fit the stage's parameters to recorded displacement: nonlinear least squares on the
exact simulator, from a linear least-squares seed, converged or refused.

From voltage to displacement alone, x'' + (b/m) x' + (k/m) x = (k/m)(d u - z): only b/m
and k/m are seen, so the mass is given and b, k follow from it. The fit works in
coordinates in which the valley of the slow triangles is axis-aligned: ln(k/b) (about
the slow pole, which the triangles pin down) and ln(b/m) (about the fast pole, which only
fast content such as steps shows), then ln d, alpha, ln beta, gamma/beta (so that
|gamma| <= beta holds at every step) and the offset f_ext/k.
"""
from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from piezo_ros.core.analysis.metrics import rms_percent as percent_of_range
from piezo_ros.core.identify.simulate import Events, Excitation, Sampled, displacement
from piezo_ros.core.identify.threads import one_blas_thread
from piezo_ros.core.model.hysteresis import BoucWen
from piezo_ros.core.model.params import ParameterError, StageParams

FITTED = ('b', 'k', 'd', 'alpha', 'beta', 'gamma', 'f_ext')
DERIVED = ('b/k',)
TOLERANCE = 1e-12  # relative, on the cost, the step and the gradient
MAX_EVALUATIONS = 2000
UM = 1e6  # residuals in micrometres: well scaled for the solver


class FitError(ValueError):
    """The data cannot be fitted, or the solver did not converge."""


@dataclass(frozen=True)
class Record:
    """One recording of one joint: the input and the displacement measured at its samples.

    Attributes:
        name: What the record is called in the report (file, and joint of a bag).
        excitation: The input, with its hold (`Events` or `Sampled`).
        displacement: Measured x at each sample [m].
        time_s: Time of each sample from the record's first [s] (for figures).
        voltage: The voltage at each sample [V] (for figures).
        joint: The joint it belongs to (records of one joint are fitted together).
    """

    name: str
    excitation: Excitation
    displacement: np.ndarray
    time_s: np.ndarray
    voltage: np.ndarray
    joint: str = 'piezo'

    @property
    def range_m(self) -> float:
        """Peak-to-peak displacement [m]: the scale of the RMS errors in % of range."""
        return float(np.ptp(self.displacement))


@dataclass(frozen=True)
class Fit:
    """Fitted parameters, their 1-sigma uncertainties and correlations, and how it went.

    Attributes:
        params: The stage parameters (m as given).
        sigma: 1-sigma uncertainty of each fitted (or derived) parameter, same units.
        correlation: Correlations between the free parameters of FITTED and DERIVED.
        free: The parameters that were fitted (the others held).
        rms: RMS error of each record, in % of its range.
        iterations: Jacobian evaluations (solver iterations).
        evaluations: Model evaluations of the residual.
        wall_s: Wall time of the fit, seed included.
        status: What stopped the solver (a convergence criterion).
        noise_m: RMS residual of all records [m] (the noise level the data show).
    """

    params: StageParams
    sigma: dict[str, float]
    correlation: dict[tuple[str, str], float]
    free: tuple[str, ...]
    rms: dict[str, float]
    iterations: int
    evaluations: int
    wall_s: float
    status: str
    noise_m: float
    seed: StageParams = field(repr=False, default_factory=StageParams)

    def value(self, name: str) -> float:
        """A fitted or derived parameter's value."""
        return self.params.b / self.params.k if name == 'b/k' else getattr(self.params, name)

    def strongest_correlations(self, count: int = 3) -> list[tuple[str, str, float]]:
        """The pairs with the largest |correlation|, strongest first."""
        pairs = sorted(self.correlation.items(), key=lambda item: -abs(item[1]))
        return [(a, b, c) for (a, b), c in pairs if 'b/k' not in (a, b)][:count]


class _Coordinates:
    """The solver's coordinates theta <-> the physical parameters, given what is held."""

    def __init__(self, mass: float, fixed: dict[str, float],
                 fast: float | None = None) -> None:
        self.mass, self.fixed, self.fast = mass, fixed, fast  # fast: ln(b/m) held, or None
        self.names = [n for n in ('k/b', 'b/m', 'd', 'alpha', 'beta', 'gamma/beta', 'offset')
                      if self._free(n)]

    def _free(self, name: str) -> bool:
        if name == 'k/b':
            return 'k' not in self.fixed or 'b' not in self.fixed
        if name == 'b/m':
            return not {'b', 'k'} & set(self.fixed) and self.fast is None
        return {'gamma/beta': 'gamma', 'offset': 'f_ext'}.get(name, name) not in self.fixed

    def physical(self, theta: np.ndarray) -> StageParams:
        t = dict(zip(self.names, theta))
        f = self.fixed
        if 'b' in f and 'k' in f:
            b, k = f['b'], f['k']
        elif 'b' in f:
            b, k = f['b'], f['b'] * math.exp(t['k/b'])
        elif 'k' in f:
            b, k = f['k'] / math.exp(t['k/b']), f['k']
        else:
            b = self.mass * math.exp(t.get('b/m', self.fast))
            k = b * math.exp(t['k/b'])
        beta = f['beta'] if 'beta' in f else math.exp(t['beta'])
        values = dict(
            m=self.mass, b=b, k=k, d=f.get('d', math.exp(t.get('d', 0.0))),
            alpha=f.get('alpha', t.get('alpha')), beta=beta,
            gamma=f['gamma'] if 'gamma' in f else beta * t['gamma/beta'],
            f_ext=f['f_ext'] if 'f_ext' in f else k * t['offset'] / UM)
        return StageParams(**values)

    def theta(self, p: StageParams) -> np.ndarray:
        values = {'k/b': math.log(p.k / p.b), 'b/m': math.log(p.b / p.m), 'd': math.log(p.d),
                  'alpha': p.alpha, 'beta': math.log(p.beta), 'gamma/beta': p.gamma / p.beta,
                  'offset': p.f_ext / p.k * UM}
        return np.array([values[n] for n in self.names])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = {'alpha': 0.0, 'gamma/beta': -1.0}
        high = {'gamma/beta': 1.0}
        return (np.array([low.get(n, -np.inf) for n in self.names]),
                np.array([high.get(n, np.inf) for n in self.names]))

    def free_physical(self) -> tuple[str, ...]:
        out = [n for n in FITTED if n not in self.fixed]
        if 'b' in self.fixed and 'k' in self.fixed:
            return tuple(out)
        return tuple(out) + DERIVED


def _vector(p: StageParams, names: Sequence[str]) -> np.ndarray:
    return np.array([p.b / p.k if n == 'b/k' else getattr(p, n) for n in names])


def seed(records: Sequence[Record], mass: float, fixed: dict[str, float]) -> StageParams:
    """A start for the solver from the data, in three moves.

    1. The linear dynamics of Table 1 scaled to the mass, or as held (`_table_dynamics`),
       and the samples where x has settled on its quasi-static map (`_settled`).
    2. A linear least squares of eq 12's increments along them (`_increments_start`).
    3. From that start and from Table 1's shape, a least squares of the quasi-static map
       y = d u - z(u) + f_ext / k in the fit's own coordinates with the dynamics held
       (`_quasi_static`): the better of the two is the seed. (The increments are crude
       across large steps; the closed form is not.)
    """
    table = StageParams()
    b, k = _table_dynamics(mass, fixed)
    settled = [_settled(r, b / k) for r in records]
    slope = max(abs(np.polyfit(r.voltage, r.displacement, 1)[0]) for r in records)
    slope = slope if slope > 0 else table.d
    starts = [_increments_start(settled, slope),
              (slope / (1.0 - 0.5 * table.alpha), table.alpha, table.beta, table.gamma)]
    coords = _Coordinates(mass, {**fixed, 'b': b, 'k': k})
    best = _quasi_static(coords, settled, starts, fixed.get('f_ext', 0.0))
    if best is not None:
        return best
    values = dict(m=mass, b=b, k=k, d=starts[1][0], alpha=table.alpha, beta=table.beta,
                  gamma=table.gamma, f_ext=0.0) | fixed
    values['beta'] = max(values['beta'], abs(values['gamma']))  # a held gamma Table 1's
    return StageParams(**values)                                 # beta cannot meet


def _table_dynamics(mass: float, fixed: dict[str, float]) -> tuple[float, float]:
    """(b, k): as held, else Table 1's scaled to the mass (or to the one held)."""
    table = StageParams()
    ratio = mass / table.m
    b, k = fixed.get('b', table.b * ratio), fixed.get('k', table.k * ratio)
    if 'b' in fixed and 'k' not in fixed:
        k = b * table.k / table.b
    elif 'k' in fixed and 'b' not in fixed:
        b = k * table.b / table.k
    return b, k


@dataclass(frozen=True)
class _Settled:
    """A record's voltage, its displacement a lag ahead (y(t) = x(t + b/k): without the
    slow pole's lag) and the samples where x has settled: not within 5 b/k after a voltage
    jump, nor b/k before one (at most about 4000 of them)."""

    voltage: np.ndarray
    ahead: np.ndarray
    keep: np.ndarray


def _settled(r: Record, lag: float) -> _Settled:
    t, u = r.time_s, r.voltage
    steps = np.abs(np.diff(u, prepend=u[0]))
    jumps = t[steps > max(10.0 * float(np.median(steps)), 0.01 * float(np.ptp(u)))]
    after = np.searchsorted(jumps, t, 'right')
    since = t - jumps[np.maximum(after - 1, 0)] if jumps.size else np.full(t.size, np.inf)
    until = (jumps[np.minimum(after, jumps.size - 1)] - t if jumps.size
             else np.full(t.size, np.inf))
    quiet = (((since >= 5.0 * lag) | (after == 0))
             & ((until > lag) | (after == jumps.size)))
    quiet = quiet if quiet.sum() >= 10 else np.ones(t.size, bool)
    return _Settled(u, np.interp(t + lag, t, r.displacement),
                    np.flatnonzero(quiet)[::max(1, int(quiet.sum()) // 4000)])


def _increments_start(settled: Sequence[_Settled], slope: float
                      ) -> tuple[float, float, float, float]:
    """(d, alpha, beta, gamma) from eq 12's increments: with z = d u - y,
    Delta z = alpha d Delta u - beta |Delta u| z - gamma Delta u |z| is linear in
    (alpha d, beta, gamma) for a given d, and d is the one-dimensional minimum."""
    from scipy.optimize import minimize_scalar

    def increments(ln_d: float) -> tuple[float, np.ndarray]:
        d = math.exp(ln_d)
        a_rows, rhs = [], []
        for s in settled:
            z = d * s.voltage[s.keep] - s.ahead[s.keep]
            du, zm = np.diff(s.voltage[s.keep]), 0.5 * (z[1:] + z[:-1])
            a_rows.append(np.stack([du, -np.abs(du) * zm, -du * np.abs(zm)], 1))
            rhs.append(np.diff(z))
        a, r = np.concatenate(a_rows), np.concatenate(rhs)
        coef, *_ = np.linalg.lstsq(a, r, rcond=None)
        return float(np.sum((a @ coef - r) ** 2)), coef

    best = minimize_scalar(lambda v: increments(v)[0], method='bounded',
                           bounds=(math.log(slope / 3), math.log(slope * 5)),
                           options={'xatol': 1e-6})
    alpha_d, beta, gamma = increments(best.x)[1]
    d = math.exp(best.x)
    return d, alpha_d / d, beta, gamma


def _quasi_static(coords: _Coordinates, settled: Sequence[_Settled],
                  starts: Sequence[tuple[float, float, float, float]],
                  f_ext: float) -> StageParams | None:
    """The best of least-squares fits of the quasi-static map from each usable start, in
    the fit's coordinates (coords holds the dynamics); None if none is usable. A start
    for the fit, which then converges or refuses: this one need not converge fully."""
    from scipy.optimize import least_squares

    measured = np.concatenate([s.ahead[s.keep] for s in settled]) * UM
    far = np.full(measured.size, 1e3)

    def residual(theta: np.ndarray) -> np.ndarray:
        try:
            p = coords.physical(theta)
        except (ParameterError, OverflowError):
            return far
        model = BoucWen([p.alpha * p.d], [p.beta], [p.gamma])
        with np.errstate(all='ignore'):
            x = np.concatenate([(p.d * s.voltage - model.path(
                s.voltage.reshape(-1, 1), 0.0, 0.0)[:, 0])[s.keep] for s in settled])
            e = (x + p.f_ext / p.k) * UM - measured
        return e if np.isfinite(e).all() else far

    results = []
    for d, alpha, beta, gamma in starts:
        try:
            start = StageParams(m=coords.mass, b=coords.fixed['b'], k=coords.fixed['k'],
                                d=d, alpha=alpha, beta=beta, gamma=gamma, f_ext=f_ext)
        except ParameterError:  # not a stage (the increments' start on poor data)
            continue
        if not (0.0 < alpha < 10.0 and beta > 0.0):
            continue
        low, high = coords.bounds()
        r = least_squares(residual, np.clip(coords.theta(start), low, high),
                          bounds=(low, high), method='trf', x_scale='jac')
        if np.isfinite(r.cost):
            results.append((r.cost, r.x))
    if not results:
        return None
    return coords.physical(min(results, key=lambda c: c[0])[1])


def fit(records: Sequence[Record], mass: float = StageParams().m,
        fixed: dict[str, float] | None = None,
        progress: Callable[[int, float], None] | None = None) -> Fit:
    """Fit the free parameters to all records jointly.

    Args:
        records: The recordings (several are fitted together).
        mass: The moving mass [kg]: not identifiable from voltage to displacement.
        fixed: Parameters held at a value (names of FITTED).
        progress: Called with (iteration, RMS residual [m]) at each solver iteration.

    Raises:
        FitError: If a name to hold is unknown, or the solver does not converge.
    """
    with one_blas_thread():
        return _fit(records, mass, fixed, progress)


@lru_cache(maxsize=1)
def _pool() -> ThreadPoolExecutor:
    """The threads that run a Jacobian's simulations, one per core, made once."""
    return ThreadPoolExecutor(os.cpu_count() or 1)


def _fit(records: Sequence[Record], mass: float, fixed: dict[str, float] | None,
         progress: Callable[[int, float], None] | None) -> Fit:
    started = time.perf_counter()
    fixed = dict(fixed or {})
    unknown = set(fixed) - set(FITTED)
    if unknown:
        raise FitError(f'cannot hold {", ".join(sorted(unknown))}: the parameters are '
                       f'{", ".join(FITTED)} (m is --mass)')
    coords = _Coordinates(mass, fixed)
    measured = np.concatenate([r.displacement for r in records]) * UM
    if not coords.names:
        raise FitError('every parameter is held: nothing to fit')

    def model(theta: np.ndarray) -> np.ndarray:
        far = np.full(measured.size, 1e3)  # outside the valid model: far off
        try:
            p = coords.physical(theta)
        except (ParameterError, OverflowError):
            return far
        with np.errstate(all='ignore'):
            out = np.concatenate([displacement(p, r.excitation) for r in records]) * UM
        return out if np.all(np.isfinite(out)) else far

    def residual(theta: np.ndarray) -> np.ndarray:
        return model(theta) - measured

    iteration = [0]

    def jacobian(theta: np.ndarray) -> np.ndarray:
        """Central differences (the model costs a millisecond): accurate to 1e-10. The
        simulations run on every core (the compiled simulator releases the GIL)."""
        iteration[0] += 1
        if progress:
            progress(iteration[0], float(np.sqrt(np.mean(residual(theta) ** 2))) / UM)
        low, high = coords.bounds()
        points = []
        for i in range(theta.size):
            h = 1e-6 * max(1.0, abs(theta[i]))
            up, down = theta.copy(), theta.copy()
            up[i] = min(theta[i] + h, high[i])
            down[i] = max(theta[i] - h, low[i])
            points += [up, down]
        x = list(_pool().map(model, points))
        return np.stack([(x[2 * i] - x[2 * i + 1]) / (points[2 * i][i] - points[2 * i + 1][i])
                         for i in range(theta.size)], 1)

    start = seed(records, mass, fixed)
    evaluations = 0
    if 'b/m' in coords.names:
        # first with the fast pole held at the seed's: slow data hardly see it, and from a
        # rough start the solver could trade it for the others and drift off to b/m -> inf
        coords = _Coordinates(mass, fixed, math.log(start.b / start.m))
        result = _solve(residual, jacobian, coords, coords.theta(start), 1e-8)
        evaluations += result.nfev
        start = coords.physical(result.x)
        coords = _Coordinates(mass, fixed)
    result = _solve(residual, jacobian, coords, coords.theta(start), TOLERANCE)
    evaluations += result.nfev
    best = coords.physical(result.x)
    dof = max(measured.size - result.x.size, 1)
    noise = math.sqrt(2.0 * result.cost / dof)
    jac = jacobian(result.x)
    iteration[0] -= 1
    try:
        cov_theta = np.linalg.inv(jac.T @ jac) * noise ** 2
    except np.linalg.LinAlgError as exc:
        raise FitError('the data do not determine the parameters (singular Jacobian): '
                       'hold some with --fix or excite more') from exc
    names = coords.free_physical()
    # the physical parameters' sensitivity to theta, by central differences of the map
    dp = np.empty((len(names), result.x.size))
    for i in range(result.x.size):
        h = 1e-7 * max(1.0, abs(result.x[i]))
        up, down = result.x.copy(), result.x.copy()
        up[i] += h
        down[i] -= h
        dp[:, i] = (_vector(coords.physical(up), names)
                    - _vector(coords.physical(down), names)) / (2 * h)
    cov = dp @ cov_theta @ dp.T
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(np.where(sigma > 0, sigma, 1.0), np.where(sigma > 0, sigma, 1.0))
    rms, offset = {}, 0
    final = (model(result.x) - measured) / UM
    for r in records:
        part = final[offset:offset + r.displacement.size]
        offset += r.displacement.size
        rms[r.name] = percent_of_range(part, r.range_m)
    return Fit(best, dict(zip(names, sigma.tolist())),
               {(a, b): float(corr[i, j]) for i, a in enumerate(names)
                for j, b in enumerate(names) if i < j},
               tuple(names), rms, iteration[0], int(evaluations),
               time.perf_counter() - started, result.message, noise / UM, start)


def _solve(residual, jacobian, coords: _Coordinates, theta0: np.ndarray, tolerance: float):
    """least_squares to the tolerance, or FitError: never a silent stop short."""
    from scipy.optimize import least_squares

    result = least_squares(residual, np.clip(theta0, *coords.bounds()), jac=jacobian,
                           bounds=coords.bounds(), method='trf', x_scale='jac',
                           ftol=tolerance, xtol=tolerance, gtol=tolerance,
                           max_nfev=MAX_EVALUATIONS)
    if result.status <= 0:
        raise FitError(f'the fit did not converge: {result.message} '
                       f'({result.nfev} evaluations)')
    return result


def predict(p: StageParams, record: Record) -> np.ndarray:
    """The model's displacement at the record's samples [m]."""
    return displacement(p, record.excitation)


def rms_percent(p: StageParams, record: Record) -> float:
    """RMS error of p's prediction of the record, in % of its range."""
    error = predict(p, record) - record.displacement
    return percent_of_range(error, record.range_m)


__all__ = ['Events', 'Fit', 'FitError', 'Record', 'Sampled', 'fit', 'predict', 'rms_percent']
