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
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from piezo_ros.core.identify.simulate import Events, Excitation, Sampled, displacement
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
    """

    name: str
    excitation: Excitation
    displacement: np.ndarray
    time_s: np.ndarray
    voltage: np.ndarray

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
    """A start for the solver from the data: the linear dynamics of Table 1 scaled to the
    mass (or as held), and d, alpha, beta, gamma by linear least squares on the sampled
    Bouc-Wen law with the stage's lag taken out.

    With y(t) = x(t + b/k) (the displacement without the slow pole's lag), z = d u - y
    and eq 12 along the path, Delta z = alpha d Delta u - beta |Delta u| z
    - gamma Delta u |z|, is linear in (alpha d, beta, gamma) for a given d; d is the
    one-dimensional minimum of that fit's residual.
    """
    from scipy.optimize import minimize_scalar

    table = StageParams()
    ratio = mass / table.m
    b, k = fixed.get('b', table.b * ratio), fixed.get('k', table.k * ratio)
    if 'b' in fixed and 'k' not in fixed:
        k = b * table.k / table.b
    elif 'k' in fixed and 'b' not in fixed:
        b = k * table.b / table.k
    lag = b / k
    rows: list[tuple[np.ndarray, np.ndarray]] = []
    for r in records:
        t, u, x = r.time_s, r.voltage, r.displacement
        y = np.interp(t + lag, t, x)
        stride = max(1, t.size // 4000)  # increments of a few tenths of a volt: noise averages
        rows.append((u[::stride], y[::stride]))

    def solve(ln_d: float) -> tuple[float, np.ndarray]:
        d = math.exp(ln_d)
        a_rows, rhs = [], []
        for u, y in rows:
            z = d * u - y
            du, zm = np.diff(u), 0.5 * (z[1:] + z[:-1])
            a_rows.append(np.stack([du, -np.abs(du) * zm, -du * np.abs(zm)], 1))
            rhs.append(np.diff(z))
        a, r = np.concatenate(a_rows), np.concatenate(rhs)
        coef, *_ = np.linalg.lstsq(a, r, rcond=None)
        return float(np.sum((a @ coef - r) ** 2)), coef

    slope = max(abs(np.polyfit(r.voltage, r.displacement, 1)[0]) for r in records)
    slope = slope if slope > 0 else table.d
    best = minimize_scalar(lambda v: solve(v)[0], bounds=(math.log(slope / 3),
                                                          math.log(slope * 5)),
                           method='bounded', options={'xatol': 1e-6})
    d = fixed.get('d', math.exp(best.x))
    alpha_d, beta, gamma = solve(math.log(d))[1]
    values = dict(m=mass, b=b, k=k, d=d, alpha=fixed.get('alpha', alpha_d / d),
                  beta=fixed.get('beta', beta), gamma=fixed.get('gamma', gamma),
                  f_ext=fixed.get('f_ext', 0.0))
    try:
        start = StageParams(**values)
        if not 0.0 < start.alpha < 10.0 or start.beta <= 0.0:
            raise ParameterError('not physical')
        return start
    except ParameterError:  # noise or no excitation of some branch: Table 1's shape
        values.update({n: fixed.get(n, getattr(table, n)) for n in ('alpha', 'beta', 'gamma')})
        values['beta'] = max(values['beta'], abs(values['gamma']))
        return StageParams(**values)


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
        """Central differences (the model costs a millisecond): accurate to 1e-10."""
        iteration[0] += 1
        if progress:
            progress(iteration[0], float(np.sqrt(np.mean(residual(theta) ** 2))) / UM)
        low, high = coords.bounds()
        cols = []
        for i in range(theta.size):
            h = 1e-6 * max(1.0, abs(theta[i]))
            up, down = theta.copy(), theta.copy()
            up[i] = min(theta[i] + h, high[i])
            down[i] = max(theta[i] - h, low[i])
            cols.append((model(up) - model(down)) / (up[i] - down[i]))
        return np.stack(cols, 1)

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
        rms[r.name] = 100.0 * float(np.sqrt(np.mean(part ** 2))) / max(r.range_m, 1e-300)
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
    return 100.0 * float(np.sqrt(np.mean(error ** 2))) / max(record.range_m, 1e-300)


__all__ = ['Events', 'Fit', 'FitError', 'Record', 'Sampled', 'fit', 'predict', 'rms_percent']
