"""Identify a real stage: each candidate model fitted by variable projection, the best one
chosen by its error on data it was not fitted to.

Every model here is linear in most of its parameters. The displacement is

    x = G[d u + d_quadratic u^2 - z] + sum_i c_i + sensor_offset,

with G the linear stage (unit static gain), z = alpha d zhat(beta, gamma) for Bouc-Wen
(zhat: eq 12 with alpha d = 1) or z = sum w_i E_{r_i} for Prandtl-Ishlinskii stops, and
each creep element c_i a first-order lag of gain g_i of the voltage. For given shape
parameters theta (beta, gamma/beta, the slow pole k/b and the creep time constants) the
rest (d, alpha d, the weights, d_quadratic, the gains, the offset) is an exact bounded
linear least squares; the solver searches theta only, from several starts, so the fit does
not stop in the degenerate optimum of the full nonlinear problem (alpha -> 1, beta, gamma
-> 0, where z carries no hysteresis).

The fast pole b/m is not seen by slow drives: it is held at Table 1's ratio to the mass
and reported so. A shape parameter that ends on its search bound is reported as not
determined by the data.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from piezo_ros.core.analysis.metrics import rms_percent as percent_of_range
from piezo_ros.core.identify.fit import UM, FitError, Record, _pool
from piezo_ros.core.identify.simulate import Sampled, _polynomial_holds, displacement
from piezo_ros.core.model.discretize import zoh
from piezo_ros.core.model.params import (BOUC_WEN, PRANDTL_ISHLINSKII, ParameterError,
                                         StageParams)

CANDIDATES = ('bouc_wen', 'bouc_wen_creep', 'prandtl_ishlinskii')
AUTO = 'auto'
CREEP_ELEMENTS = 2  # first-order creep elements of the creep models
STOPS = 16  # Prandtl-Ishlinskii stops, thresholds spread over half the voltage span
HELD_BACK = 0.2  # the last part of each record that `auto` holds back to choose
PARSIMONY = 0.05  # how much better on the held-back part a richer candidate must be
# optima whose mean square residuals agree this well, the fit cannot tell apart: the one
# that follows the last HELD_BACK of the fitted samples best is kept (later cycles
# continue a recording's end, not its start)
NEAR_OPTIMA = 0.05
XTOL = 1e-5  # on theta (logarithms, ratios): a relative 1e-5
FTOL = 1e-9  # on the mean square residual, relative to the start's
COARSE_SAMPLES = 2500  # per record, of the global search
# (local searches from the start grid's best points, spread over its shapes; distinct
# optima of those refined on all samples): the plain model's basins are few and cheap to
# search, and a real stage's recording shows two; the richer models' searches cost more
SEARCHES = {BOUC_WEN: (5, 2)}
SEARCHES_OTHERWISE = (2, 1)
MAX_EVALUATIONS = 3000  # per search
BETA_V = (1e-4, 1.0)  # search range of beta [1/V]
GAMMA_RATIO = 0.95  # |gamma / beta| searched up to
SLOW_POLE = (1.0, 1e6)  # search range of k/b [1/s]


@dataclass(frozen=True)
class Candidate:
    """One model fitted to the records.

    Attributes:
        model: Its name (of CANDIDATES).
        params: The stage parameters (m as given).
        rms: RMS error of each record it was fitted to, in % of the record's range.
        held_back_rms: RMS error on the parts held back (auto's choice), or None.
        wall_s: Wall time of its fit.
        evaluations: Model evaluations of the search.
        notes: What the data did not determine (held, or on a bound).
    """

    model: str
    params: StageParams
    rms: dict[str, float]
    held_back_rms: float | None
    wall_s: float
    evaluations: int
    notes: tuple[str, ...] = field(default=())
    theta: np.ndarray = field(default=None, repr=False)


@dataclass(frozen=True)
class _Problem:
    """The records' inputs as the basis functions need them."""

    u: list[np.ndarray]
    dt: list[float]
    linear: list[bool]
    measured: np.ndarray  # um, all records joined
    mass: float
    span_v: float
    duration_s: float

    @classmethod
    def of(cls, records: Sequence[Record], mass: float) -> _Problem:
        for r in records:
            if not isinstance(r.excitation, Sampled):
                raise FitError(f'{r.name}: the real-stage models are fitted to sampled '
                               'recordings (CSV); a bag fits the classical model')
        u = [np.ascontiguousarray(r.excitation.voltage, float) for r in records]
        span = max(float(np.ptp(v)) for v in u)
        if span <= 0.0:
            raise FitError('the voltage does not move: nothing to identify')
        return cls(u, [r.excitation.dt_s for r in records],
                   [r.excitation.hold == 'linear' for r in records],
                   np.concatenate([r.displacement for r in records]) * UM, mass, span,
                   max(v.size * dt for v, dt in zip(u, (r.excitation.dt_s for r in records))))


def _dynamics(mass: float, slow_pole: float) -> StageParams:
    """The linear stage of this mass with b/m as Table 1's and k/b = slow_pole."""
    table = StageParams()
    b = mass * table.b / table.m
    return StageParams(m=mass, b=b, k=b * slow_pole)


class _Responses:
    """G[kd / k u + kq / k u^2 - z] at the samples of one record (the exact sampled
    simulator), for one linear stage."""

    def __init__(self, p: StageParams, u: np.ndarray, dt: float, linear: bool) -> None:
        c = np.array(zoh(p.m, p.b, p.k, dt))
        self.p, self.u, self.linear, self.phi = p, u, linear, c[:4]
        self.holds = _polynomial_holds(p, dt) if linear else (c[4:], np.zeros(2), np.zeros(2))
        self.nothing = np.zeros(u.size)

    def __call__(self, out: np.ndarray, kd: float, kq: float, z: np.ndarray | None = None,
                 z_mid: np.ndarray | None = None) -> np.ndarray:
        from piezo_ros.core.model import kernels  # numba: offline paths only

        z = self.nothing if z is None else z
        z_mid = self.nothing if z_mid is None else z_mid
        kernels.sampled_response(self.u, z, z_mid, kd, kq, self.p.k, 0.0, self.phi,
                                 *self.holds, self.linear, out)
        return out


class _Model:
    """A candidate's basis: columns for given theta, and its parameters from the solution."""

    def __init__(self, name: str, problem: _Problem, creep: int) -> None:
        self.name, self.problem, self.creep = name, problem, creep
        # denser near 0, where a reversal's first volts show the shape best
        self.stops = (problem.span_v / 2.0 * (np.arange(1, STOPS + 1) / (STOPS + 1)) ** 2
                      if name == PRANDTL_ISHLINSKII else np.zeros(0))
        self._stop_paths = [self._stop_columns(i) for i in range(len(problem.u))] \
            if self.stops.size else None
        tau = (max(5.0 * max(problem.dt), 1e-3), max(problem.duration_s, 1e-2))
        self.theta_names = ((['ln beta', 'gamma/beta'] if name != PRANDTL_ISHLINSKII else [])
                            + ['ln k/b'] + [f'ln tau{i + 1}' for i in range(creep)])
        low = {'ln beta': math.log(BETA_V[0]), 'gamma/beta': -GAMMA_RATIO,
               'ln k/b': math.log(SLOW_POLE[0])}
        high = {'ln beta': math.log(BETA_V[1]), 'gamma/beta': GAMMA_RATIO,
                'ln k/b': math.log(SLOW_POLE[1])}
        for i in range(creep):
            low[f'ln tau{i + 1}'], high[f'ln tau{i + 1}'] = math.log(tau[0]), math.log(tau[1])
        self.bounds = (np.array([low[n] for n in self.theta_names]),
                       np.array([high[n] for n in self.theta_names]))
        self.linear_names = (['d'] + (['alpha d'] if name != PRANDTL_ISHLINSKII else
                                      [f'w{i + 1}' for i in range(STOPS)])
                             + (['d_quadratic'] if name != BOUC_WEN else [])
                             + [f'g{i + 1}' for i in range(creep)] + ['sensor_offset'])
        # d, alpha d, the weights and the creep gains (creep follows the drive) are >= 0
        positive = [n in ('d', 'alpha d') or n[0] in 'wg' for n in self.linear_names]
        self._order = np.array([i for i, b in enumerate(positive) if not b]
                               + [i for i, b in enumerate(positive) if b])
        self._free = len(positive) - sum(positive)

    def _stop_columns(self, i: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Each stop's path along record i, at the samples and mid-step (unit weight)."""
        from piezo_ros.core.model import kernels  # numba: offline paths only

        u, linear = self.problem.u[i], self.problem.linear[i]
        ends, mids = [], []
        for r in self.stops:
            z, z_mid = np.empty(u.size), np.empty(u.size - 1 if linear else 0)
            kernels.stops_samples(u, np.array([r]), np.ones(1), linear, z, z_mid)
            ends.append(z)
            mids.append(z_mid)
        return ends, mids

    def shape(self, theta: np.ndarray) -> dict[str, float]:
        t = dict(zip(self.theta_names, theta))
        out = {'k/b': math.exp(t['ln k/b'])}
        if 'ln beta' in t:
            out['beta'] = math.exp(t['ln beta'])
            out['gamma'] = out['beta'] * t['gamma/beta']
        for i in range(self.creep):
            out[f'tau{i + 1}'] = math.exp(t[f'ln tau{i + 1}'])
        return out

    def columns(self, theta: np.ndarray) -> np.ndarray:
        """The basis (columns x samples of all records) [um per unit coefficient]."""
        from piezo_ros.core.model import kernels  # numba: offline paths only

        s = self.shape(theta)
        p = _dynamics(self.problem.mass, s['k/b'])
        out = np.empty((len(self.linear_names), self.problem.measured.size))
        start = 0
        for i, (u, dt, linear) in enumerate(zip(self.problem.u, self.problem.dt,
                                                self.problem.linear)):
            block = out[:, start:start + u.size]
            start += u.size
            response = _Responses(p, u, dt, linear)
            response(block[0], p.k, 0.0)
            row = 1
            if self._stop_paths is None:
                z, z_mid = np.empty(u.size), np.empty(u.size - 1 if linear else 0)
                beta, gamma = s['beta'], s['gamma']
                kernels.bouc_wen_samples(u, 1.0, beta - gamma, beta + gamma, linear, z, z_mid)
                response(block[row], 0.0, 0.0, z, z_mid)
                row += 1
            else:  # play operators G[u - E]: weights >= 0
                for z, z_mid in zip(*self._stop_paths[i]):
                    response(block[row], 0.0, 0.0, z, z_mid)
                    block[row] += block[0]
                    row += 1
            if self.name != BOUC_WEN:
                response(block[row], 0.0, p.k)
                row += 1
            for q in range(self.creep):
                block[row] = 0.0
                kernels.creep_samples(u, np.ones(1), np.array([s[f'tau{q + 1}']]), dt, linear,
                                      block[row])
                row += 1
            block[row] = 1.0
        out *= UM
        return out

    def solve(self, theta: np.ndarray, mask: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(coefficients, residual [um]) of the bounded linear least squares at theta, fitted
        on the samples where mask is 1 (all by default), the residual on all."""
        from scipy.optimize import nnls

        a = self.columns(theta)
        y = self.problem.measured
        weighted = a if mask is None else a * mask
        gram, moment = weighted @ a.T, weighted @ y
        scale = np.sqrt(np.diag(gram)).copy()
        scale[scale == 0.0] = 1.0
        gram /= np.outer(scale, scale)
        moment /= scale
        # the free coefficients first: R^T R = A^T A (a ridge at round-off keeps the Cholesky
        # of nearly collinear columns, two close stops), then for the bounded ones x_b >= 0
        # min |R_bb x_b - rhs_b| (nnls), and the free ones follow exactly
        order = self._order
        gram = gram[np.ix_(order, order)]
        gram[np.diag_indices_from(gram)] += 1e-13
        r = np.linalg.cholesky(gram).T
        rhs = np.linalg.solve(r.T, moment[order])
        f = self._free
        bounded, _ = nnls(r[f:, f:], rhs[f:], maxiter=50 * r.shape[0])
        free = np.linalg.solve(r[:f, :f], rhs[:f] - r[:f, f:] @ bounded)
        coef = np.empty(order.size)
        coef[order] = np.concatenate([free, bounded])
        coef /= scale
        return coef, coef @ a - y

    def params(self, theta: np.ndarray, coef: np.ndarray) -> StageParams:
        s, c = self.shape(theta), dict(zip(self.linear_names, coef))
        p = _dynamics(self.problem.mass, s['k/b'])
        d = c['d'] + sum(c[f'w{i + 1}'] for i in range(STOPS) if self.stops.size)
        # the elements are interchangeable (the grid starts them in either order, and
        # round-off picks one): written by time constant
        creep = sorted((s[f'tau{i + 1}'], c[f'g{i + 1}']) for i in self.creeping(coef))
        values = dict(m=p.m, b=p.b, k=p.k, d=d, sensor_offset=c['sensor_offset'],
                      d_quadratic=c.get('d_quadratic', 0.0),
                      creep_gains=tuple(g for _, g in creep),
                      creep_time_constants_s=tuple(tau for tau, _ in creep))
        if self.name == PRANDTL_ISHLINSKII:
            weights = tuple(c[f'w{i + 1}'] for i in range(STOPS))
            kept = [i for i, w in enumerate(weights) if w > 0.0]
            if not kept:  # no hysteresis at all: the linear model, as Bouc-Wen with alpha 0
                return StageParams(**values, alpha=0.0)
            values.update(hysteresis=PRANDTL_ISHLINSKII,
                          pi_thresholds=tuple(float(self.stops[i]) for i in kept),
                          pi_weights=tuple(weights[i] for i in kept))
        else:
            values.update(alpha=c['alpha d'] / d if d > 0.0 else 0.0, beta=s['beta'],
                          gamma=s['gamma'])
        return StageParams(**values)

    def creeping(self, coef: np.ndarray) -> list[int]:
        """The creep elements of non-zero gain (a gain held at 0 leaves its element out)."""
        c = dict(zip(self.linear_names, coef))
        return [i for i in range(self.creep) if c[f'g{i + 1}'] > 0.0]

    def starts(self) -> list[np.ndarray]:
        """A grid over the shape parameters: beta over decades with both signs of gamma,
        the creep time constants spread over their range, the slow pole at Table 1's."""
        low, high = (dict(zip(self.theta_names, b)) for b in self.bounds)
        taus = [np.linspace(low[f'ln tau{i + 1}'], high[f'ln tau{i + 1}'], 4)[1:3]
                for i in range(self.creep)]
        slow = [math.log(StageParams().k / StageParams().b)]
        shapes = [[]] if self.name == PRANDTL_ISHLINSKII else [
            [math.log(beta), ratio] for beta in (3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
            for ratio in (-0.6, 0.0, 0.6)]
        grid = [shape + slow for shape in shapes]
        for options in taus:
            grid = [g + [t] for g in grid for t in options]
        return [np.array(g) for g in grid]


def _moving(record: Record, rows: np.ndarray) -> np.ndarray:
    """rows without the record's leading rest (the samples before the voltage first moves,
    but the last): the model starts there in equilibrium anyway, and a long rest would
    otherwise weigh the offset against the cycles."""
    u = record.excitation.voltage
    moved = np.flatnonzero(u != u[0])
    first = max(int(moved[0]) - 1, 0) if moved.size else 0
    return rows[rows >= first]


def _coarse(records: Sequence[Record], rows: Sequence[np.ndarray],
            every: int) -> tuple[list[Record], list[np.ndarray]]:
    """Every every-th sample of each record (and of its rows): the global search's data."""
    out = []
    for r in records:
        e = r.excitation
        out.append(Record(r.name, Sampled(e.voltage[::every], e.dt_s * every, e.hold),
                          r.displacement[::every], r.time_s[::every], r.voltage[::every],
                          r.joint))
    return out, [np.asarray(k)[np.asarray(k) % every == 0] // every for k in rows]


def _search(basis: _Model, records: Sequence[Record], rows: Sequence[np.ndarray],
            starts: Sequence[np.ndarray], progress: Callable[[str], None] | None,
            label: str, searches: int):
    """The converged searches over theta from the starts (the grid's best `searches`
    points where there are more), best first, the evaluations and the rows' mask.

    Nelder-Mead within the bounds: the inner problem's bounds (a gain held at 0) put kinks
    in the cost, on which difference Jacobians mislead a gradient solver.
    """
    from scipy.optimize import minimize

    offsets = np.cumsum([0] + [r.displacement.size for r in records])[:-1]
    chosen = np.concatenate([o + _moving(r, np.asarray(k))
                             for o, k, r in zip(offsets, rows, records)])
    mask = np.zeros(basis.problem.measured.size)
    mask[chosen] = 1.0

    def cost(theta: np.ndarray) -> float:
        with np.errstate(all='ignore'):
            error = basis.solve(theta, mask)[1] * mask
        value = float(np.dot(error, error)) / chosen.size
        return value if math.isfinite(value) else 1e300

    evaluations, found = 0, []
    if len(starts) > searches:  # the grid's best points only
        costs = list(_pool().map(cost, starts))
        evaluations += len(starts)
        starts = _spread_starts(starts, costs, searches)
    bounds = list(zip(*basis.bounds))
    for n, start in enumerate(starts):
        floor = cost(start)
        result = minimize(cost, np.clip(start, *basis.bounds), method='Nelder-Mead',
                          bounds=bounds, options={'xatol': XTOL, 'fatol': FTOL * floor,
                                                  'maxfev': MAX_EVALUATIONS,
                                                  'adaptive': True})
        evaluations += result.nfev + 1
        if progress:
            progress(f'{basis.name}: {label} {n + 1} of {len(starts)}: RMS residual '
                     f'{1e3 * math.sqrt(result.fun):.4g} nm, {result.nfev} evaluations')
        if result.success:
            found.append(result)
    if not found:
        raise FitError(f'{basis.name}: no search converged within {MAX_EVALUATIONS} '
                       'evaluations')
    return sorted(found, key=lambda r: r.fun), evaluations, mask


def _spread_starts(starts: Sequence[np.ndarray], costs: Sequence[float],
                   count: int) -> list[np.ndarray]:
    """count of the starts to search from: the best of each value of the first coordinate
    (the grid's shape parameter: each decade of beta may hold a basin of its own), then
    the best of the rest."""
    order = [int(i) for i in np.argsort(costs)]
    chosen, seen = [], set()
    for i in order:
        if float(starts[i][0]) not in seen:
            seen.add(float(starts[i][0]))
            chosen.append(i)
    chosen = chosen[:count]
    chosen += [i for i in order if i not in chosen][:count - len(chosen)]
    return [starts[i] for i in chosen]


def _following_the_end(basis: _Model, found: Sequence, mask: np.ndarray,
                       records: Sequence[Record]) -> tuple:
    """Of the distinct optima found (best first) within NEAR_OPTIMA of the best's mean
    square, the one whose residual over the last HELD_BACK of each record's fitted samples
    (a constant offset removed per record) is least; and (mean square, that end's mean
    square) of each such optimum."""
    kept = [r for r in _basins(found) if r.fun <= (1.0 + NEAR_OPTIMA) * found[0].fun]
    if len(kept) == 1:
        return kept[0], []
    ends, offset = [], 0
    for r in records:
        fitted = offset + np.flatnonzero(mask[offset:offset + r.displacement.size])
        first = int(round((1.0 - HELD_BACK) * fitted.size))
        ends.append(fitted[min(first, fitted.size - 1):] if fitted.size else fitted)
        offset += r.displacement.size
    near = []
    for r in kept:
        error = basis.solve(r.x, mask)[1]
        parts = [error[e] - error[e].mean() for e in ends if e.size]
        end = np.concatenate(parts)
        near.append((r.fun, float(np.dot(end, end)) / max(end.size, 1)))
    choice = min(range(len(kept)), key=lambda i: near[i][1])
    return kept[choice], near


def _basins(results: Sequence) -> list:
    """The results (sorted best first), one per basin: two whose costs agree to 1e-4 are
    taken for the same."""
    kept: list = []
    for r in results:
        if all(abs(r.fun - k.fun) > 1e-4 * k.fun for k in kept):
            kept.append(r)
    return kept


def _distinct(results: Sequence, count: int) -> list[np.ndarray]:
    """The best `count` optima of results (sorted best first), one per basin."""
    return [r.x for r in _basins(results)[:count]]


def fit_candidate(records: Sequence[Record], model: str, mass: float = StageParams().m,
                  creep: int = CREEP_ELEMENTS, rows: Sequence[np.ndarray] | None = None,
                  progress: Callable[[str], None] | None = None,
                  start: np.ndarray | None = None) -> Candidate:
    """Fit one candidate model to the records (to the given rows of each, if any): the
    search from several starts on every few samples (COARSE_SAMPLES per record), then from
    its best on all of them (from start alone, if given: a refit).

    Raises:
        FitError: If the model is unknown, the records are not sampled, or no start
            converges.
    """
    if model not in CANDIDATES:
        raise FitError(f'model must be one of {", ".join(CANDIDATES + (AUTO,))}, got {model!r}')
    started = time.perf_counter()
    elements = 0 if model == BOUC_WEN else creep
    rows = [np.arange(r.displacement.size) for r in records] if rows is None else rows
    basis = _Model(model, _Problem.of(records, mass), elements)
    starts = basis.starts() if start is None else [start]
    evaluations = 0
    searches, refined = SEARCHES.get(model, SEARCHES_OTHERWISE)
    every = max(1, max(r.displacement.size for r in records) // COARSE_SAMPLES)
    if every > 1 and start is None:
        coarse, coarse_rows = _coarse(records, rows, every)
        found, evaluations, _ = _search(_Model(model, _Problem.of(coarse, mass), elements),
                                        coarse, coarse_rows, starts, progress,
                                        f'start (every {every}th sample)', searches)
        # the coarse samples can rank two near optima the other way round: each refined
        starts = _distinct(found, refined)
    found, more, mask = _search(basis, records, rows, starts, progress, 'all samples, start',
                                searches)
    evaluations += more
    best, near = _following_the_end(basis, found, mask, records)
    coef, error = basis.solve(best.x, mask)
    try:
        params = basis.params(best.x, coef)
    except ParameterError as exc:
        raise FitError(f'{model}: the solution is not a valid stage ({exc})') from None
    notes = [f'- b/m is held at Table 1\'s ({params.b / params.m:.6g} 1/s): the records do '
             'not show the fast pole.']
    if len(near) > 1:
        notes.append(f'- {len(near)} optima fit within {100 * NEAR_OPTIMA:g} % of each other '
                     f'(RMS {", ".join(f"{1e3 * math.sqrt(f):.4g}" for f, _ in near)} nm); '
                     'kept the one that follows the last '
                     f'{100 * HELD_BACK:g} % of the fitted samples best (RMS '
                     f'{", ".join(f"{1e3 * math.sqrt(e):.4g}" for _, e in near)} nm there).')
    unused = {f'ln tau{i + 1}' for i in range(elements)} - {
        f'ln tau{i + 1}' for i in basis.creeping(coef)}
    if unused:
        notes.append(f'- {len(unused)} of {elements} creep elements got gain 0 and are left '
                     'out.')
    for name, value, low, high in zip(basis.theta_names, best.x, *basis.bounds):
        if name in unused:
            continue
        if min(value - low, high - value) <= 1e-6 * max(1.0, abs(value)):
            notes.append(f'- {name.replace("ln ", "")} ended on its search bound: not '
                         'determined by these data.')
    if model == PRANDTL_ISHLINSKII:
        dropped = STOPS - len(params.pi_weights)
        if dropped:
            notes.append(f'- {dropped} of {STOPS} stops got weight 0 and are left out.')
    rms, offset = {}, 0
    for r in records:  # over the samples fitted
        part = (error * mask)[offset:offset + r.displacement.size] / UM
        fitted = max(int(mask[offset:offset + r.displacement.size].sum()), 1)
        offset += r.displacement.size
        rms[r.name] = 100.0 * math.sqrt(float(np.dot(part, part)) / fitted) / max(
            r.range_m, 1e-300)
    return Candidate(model, params, rms, None, time.perf_counter() - started, evaluations,
                     tuple(notes), best.x)


def held_back_rms(params: StageParams, records: Sequence[Record],
                  rows: Sequence[np.ndarray]) -> float:
    """RMS error on the rows of each record not fitted, in % of the records' range, after
    a constant offset (what a later part of a recording is judged by)."""
    errors, ranges = [], []
    for r, fitted in zip(records, rows):
        rest = np.setdiff1d(np.arange(r.displacement.size), fitted)
        error = (displacement(params, r.excitation) - r.displacement)[rest]
        errors.append(error - error.mean())
        ranges.append(r.range_m)
    return percent_of_range(np.concatenate(errors), max(ranges))


def identify(records: Sequence[Record], model: str = AUTO, mass: float = StageParams().m,
             creep: int = CREEP_ELEMENTS, held_back: float = HELD_BACK,
             progress: Callable[[str], None] | None = None) -> tuple[Candidate, list[Candidate]]:
    """Fit a model, or (auto) every candidate on all but the last part of each record, keep
    the one that predicts that part best and refit it on all of it.

    Returns:
        (the chosen candidate fitted on all rows, the candidates as compared).

    Raises:
        FitError: As fit_candidate, or if held_back leaves too little to fit.
    """
    if model != AUTO:
        return (chosen := fit_candidate(records, model, mass, creep, progress=progress)), [chosen]
    if not 0.0 < held_back < 1.0:
        raise FitError(f'the part held back must be between 0 and 1, got {held_back}')
    rows = [np.arange(int(round((1.0 - held_back) * r.displacement.size))) for r in records]
    if min(k.size for k in rows) < 100:
        raise FitError('too few samples to hold a part back: fit one --model')
    compared = []
    for name in CANDIDATES:
        try:
            c = fit_candidate(records, name, mass, creep, rows, progress)
        except FitError as exc:
            if progress:
                progress(f'{name}: {exc}')
            continue
        compared.append(replace(c, held_back_rms=held_back_rms(c.params, records, rows)))
    if not compared:
        raise FitError('no candidate model could be fitted')
    # the simplest candidate within PARSIMONY of the best: a richer model must earn its place
    lowest = min(c.held_back_rms for c in compared)
    best = next(c for c in compared if c.held_back_rms <= lowest * (1.0 + PARSIMONY))
    if progress:
        progress(f'auto: {best.model} predicts the held-back part best '
                 f'({best.held_back_rms:.4g} % of range); refitting it on all samples')
    return fit_candidate(records, best.model, mass, creep, progress=progress,
                         start=best.theta), compared


def fitted_names(candidate: Candidate) -> list[str]:
    """The parameters the candidate's fit determined (b/m and f_ext held), as names of
    StageParams, an element's as name[i]."""
    p = candidate.params
    names = ['k', 'd', 'sensor_offset']
    if p.hysteresis == PRANDTL_ISHLINSKII:
        names += [f'pi_weights[{i}]' for i in range(len(p.pi_weights))]
    elif p.alpha > 0.0:
        names += ['alpha', 'beta', 'gamma']
    if candidate.model != BOUC_WEN:
        names.append('d_quadratic')
    for i in range(len(p.creep_gains)):
        names += [f'creep_gains[{i}]', f'creep_time_constants_s[{i}]']
    return names


def value_of(p: StageParams, name: str) -> float:
    """A parameter's value by a name of `fitted_names`."""
    field_name, _, index = name.partition('[')
    value = getattr(p, field_name)
    return float(value[int(index[:-1])]) if index else float(value)


def _with(p: StageParams, name: str, value: float) -> StageParams:
    field_name, _, index = name.partition('[')
    if not index:
        return replace(p, **{field_name: value})
    values = list(getattr(p, field_name))
    values[int(index[:-1])] = value
    return replace(p, **{field_name: tuple(values)})


def uncertainties(candidate: Candidate, records: Sequence[Record]) -> dict[str, float]:
    """1-sigma of each fitted parameter from the Jacobian of the whole simulation (central
    differences) and the residual's RMS, assuming it white; inf where the Jacobian does not
    determine a parameter."""
    p = candidate.params
    names = fitted_names(candidate)
    measured = np.concatenate([r.displacement for r in records])

    def predicted(q: StageParams) -> np.ndarray:
        return np.concatenate([displacement(q, r.excitation) for r in records])

    residual = predicted(p) - measured
    columns = []
    for name in names:
        value = value_of(p, name)
        h = 1e-6 * abs(value) if value else 1e-12
        try:
            up, down = _with(p, name, value + h), _with(p, name, value - h)
        except ParameterError:  # on a validity bound: one-sided
            up, down, h = _with(p, name, value + h), p, h / 2.0
        columns.append((predicted(up) - predicted(down)) / (2.0 * h))
    jac = np.stack(columns, axis=1)
    noise2 = float(np.sum(residual ** 2)) / max(residual.size - len(names), 1)
    scale = np.sqrt(np.sum(jac * jac, axis=0))
    scale[scale == 0.0] = 1.0
    normal = (jac / scale).T @ (jac / scale)
    try:
        cov = np.linalg.inv(normal) * noise2 / np.outer(scale, scale)
        sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sigma = np.full(len(names), np.inf)
    if np.linalg.cond(normal) > 1e14:
        sigma = np.full(len(names), np.inf)
    return dict(zip(names, sigma.tolist()))
