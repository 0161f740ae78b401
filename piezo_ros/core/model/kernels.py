"""Compiled loops of the offline paths: whole traces, replays and the identification
simulator, one joint after another, each sample in sequence.

numba is imported here and nowhere else. The nodes import this module only for a stage of
COMPILED_FROM joints or more (`stage.PiezoStage`, `hysteresis.BoucWen.update`), which step
in `bouc_wen_update` and `held_step`; fewer joints tick on floats, and their start does not
pay numba's import. The kernels compile once per install and are cached; where numba finds
no writable place for the cache they compile in each process instead (see `_jit`).

The laws are the closed forms of `hysteresis` and `discretize`, exact at any step: the
Bouc-Wen increment is y + (y - y_inf) expm1(-c w) with its zero crossing solved in
closed form, and the linear stage is its exact zero-order-hold recurrence.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from piezo_ros.core.model.discretize import zoh as _zoh_python
from piezo_ros.core.model.hysteresis import SERIES_BELOW
from piezo_ros.core.model.hysteresis import crossing as _crossing_python
from piezo_ros.core.model.hysteresis import relaxed_series as _relaxed_series_python

# expm1(x) as its Taylor polynomial where |x| is small: to x^6 / 6! below 2^-7, to
# x^10 / 10! below 2^-3 (the first term left out is under 2^-53 of the sum); beyond, libm's
# expm1. Polynomials the compiler can pipeline, where a libm call is the loops' bottleneck
TAYLOR_SHORT_BELOW = 2.0 ** -7
TAYLOR_BELOW = 2.0 ** -3

# IEEE results for a division by 0 (inf, not an exception), multiply-adds fused
OPTIONS = {'error_model': 'numpy', 'fastmath': {'contract'}}


def _jit(**options):
    """njit with the cache where numba finds a writable place for it (beside this file, or
    the user's cache directory, or NUMBA_CACHE_DIR); else compiled in each process."""
    def decorate(function):
        try:
            return njit(cache=True, **OPTIONS, **options)(function)
        except RuntimeError:  # 'cannot cache function ...: no locator available'
            return njit(**OPTIONS, **options)(function)
    return decorate


_compiled = _jit(nogil=True)  # the GIL released: the fit's simulations run in threads
_inline = _jit(inline='always')

zoh = _inline(_zoh_python)
crossing = _inline(_crossing_python)  # the travel to z = 0, its series where c q is tiny
relaxed_series = _inline(_relaxed_series_python)  # a branch's relaxation where c w is tiny


@_inline
def expm1(x: float) -> float:
    """exp(x) - 1 to a few ulp, exactly x for tiny x (and 0 at 0)."""
    a = abs(x)
    if a < TAYLOR_SHORT_BELOW:
        return x * (1.0 + x * (1.0 / 2.0 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (
            1.0 / 120.0 + x * (1.0 / 720.0))))))
    if a < TAYLOR_BELOW:
        return x * (1.0 + x * (1.0 / 2.0 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (
            1.0 / 120.0 + x * (1.0 / 720.0 + x * (1.0 / 5040.0 + x * (1.0 / 40320.0 + x * (
                1.0 / 362880.0 + x * (1.0 / 3628800.0))))))))))
    return math.expm1(x)


@_inline
def _relax(z: float, s: float, w: float, alpha_d: float, c: float, y_inf: float) -> float:
    """z after a travel w in direction s on one branch: y = s z relaxes towards
    y_inf = alpha d / c, y + (y - y_inf) e with e = expm1(-c w); where c w is tiny (c = 0,
    or so small that y_inf overflows, or a product in the denormals that keeps few
    digits) the float form's series."""
    x = c * w
    if math.isinf(y_inf) or abs(x) < SERIES_BELOW:
        return relaxed_series(z, s, x, alpha_d, w)
    return _relaxed(z, s, y_inf, expm1(-x))


@_inline
def _relaxed(z: float, s: float, y_inf: float, e: float) -> float:
    """`_relax` given e = expm1(-c w): z + (z - s y_inf) e."""
    return z + (z - s * y_inf) * e


@_inline
def bouc_wen_step(z: float, du: float, alpha_d: float, c_towards: float, c_away: float,
                  y_towards: float, y_away: float) -> float:
    """z after the voltage changes by du along a monotone path (eq 12 in closed form).

    c_towards = beta - gamma (z moving towards zero), c_away = beta + gamma, and
    y_towards, y_away = alpha d over each. z crosses zero at most once per increment:
    there the travel left goes on from z = 0 at the other rate."""
    if not (du > 0.0 or du < 0.0):  # held (or NaN): z stays
        return z
    s = 1.0 if du > 0.0 else -1.0
    w = abs(du)
    if s * z < 0.0:
        z_new = _relax(z, s, w, alpha_d, c_towards, y_towards)
        if s * z_new <= 0.0:
            return z_new
        w = max(w - crossing(c_towards, -s * z / alpha_d), 0.0)
        z = 0.0
    return _relax(z, s, w, alpha_d, c_away, y_away)


@_inline
def bouc_wen_half_and_whole(z: float, du: float, alpha_d: float, c_towards: float,
                            c_away: float, y_towards: float,
                            y_away: float) -> tuple[float, float]:
    """`bouc_wen_step` of du / 2 and of du, from one exponential where both stay on one
    branch: expm1(2 a) = expm1(a) (expm1(a) + 2)."""
    if du > 0.0 or du < 0.0:
        s = 1.0 if du > 0.0 else -1.0
        towards = s * z < 0.0
        c, y_inf = (c_towards, y_towards) if towards else (c_away, y_away)
        if not (math.isinf(y_inf) or abs(c * du) < 2.0 * SERIES_BELOW):
            e_half = expm1(-0.5 * c * abs(du))
            z_whole = _relaxed(z, s, y_inf, e_half * (e_half + 2.0))
            if not towards or s * z_whole <= 0.0:
                return _relaxed(z, s, y_inf, e_half), z_whole
    return (bouc_wen_step(z, 0.5 * du, alpha_d, c_towards, c_away, y_towards, y_away),
            bouc_wen_step(z, du, alpha_d, c_towards, c_away, y_towards, y_away))


@_compiled
def bouc_wen_update(z: np.ndarray, du: np.ndarray, alpha_d: np.ndarray,
                    c_towards: np.ndarray, c_away: np.ndarray, y_towards: np.ndarray,
                    y_away: np.ndarray) -> None:
    """z of each joint, in place, after its voltage changes by du (a stage of many joints:
    one call for all, where numpy would make a dozen passes)."""
    for j in range(z.size):
        z[j] = bouc_wen_step(z[j], du[j], alpha_d[j], c_towards[j], c_away[j], y_towards[j],
                             y_away[j])


@_compiled
def held_step(x: np.ndarray, v: np.ndarray, u: np.ndarray, z: np.ndarray, kd: np.ndarray,
              kq: np.ndarray, k: np.ndarray, f_ext: np.ndarray,
              coefficients: np.ndarray) -> None:
    """x, v of each joint, in place, after one step with u and z held (coefficients: each
    joint's (Phi, Gamma) row; kq = k d_quadratic)."""
    for j in range(x.size):
        p00, p01, p10, p11, g0, g1 = coefficients[j]
        f = kd[j] * u[j] + kq[j] * u[j] * u[j] - k[j] * z[j] + f_ext[j]
        x[j], v[j] = p00 * x[j] + p01 * v[j] + g0 * f, p10 * x[j] + p11 * v[j] + g1 * f


@_compiled
def bouc_wen_path(u: np.ndarray, u0: np.ndarray, z0: np.ndarray, alpha_d: np.ndarray,
                  c_towards: np.ndarray, c_away: np.ndarray, z: np.ndarray) -> None:
    """z (joints x samples) after each voltage of u (joints x samples), from (u0, z0)."""
    joints, n = u.shape
    for j in range(joints):
        ad, ct, ca = alpha_d[j], c_towards[j], c_away[j]
        yt, ya = ad / ct, ad / ca
        zj, before = z0[j], u0[j]
        for i in range(n):
            ui = u[j, i]
            zj = bouc_wen_step(zj, ui - before, ad, ct, ca, yt, ya)
            before = ui
            z[j, i] = zj


@_compiled
def bouc_wen_trace(u: np.ndarray, u0: np.ndarray, z0: np.ndarray, x0: np.ndarray,
                   v0: np.ndarray, alpha_d: np.ndarray, c_towards: np.ndarray,
                   c_away: np.ndarray, kd: np.ndarray, kq: np.ndarray, k: np.ndarray,
                   f_ext: np.ndarray, coefficients: np.ndarray, x: np.ndarray, v: np.ndarray,
                   z: np.ndarray) -> None:
    """x, v, z (joints x samples) of the stage driven by u (joints x samples), each sample
    held for a step, from (u0, z0, x0, v0): sample i just after u_i is applied, before the
    step that the force k (d u_i + d_quadratic u_i^2 - z_i) + f_ext drives; coefficients:
    each joint's (Phi, Gamma) row."""
    joints, n = u.shape
    for j in range(joints):
        ad, ct, ca = alpha_d[j], c_towards[j], c_away[j]
        yt, ya = ad / ct, ad / ca
        p00, p01, p10, p11, g0, g1 = coefficients[j]
        kdj, kqj, kj, fj = kd[j], kq[j], k[j], f_ext[j]
        zj, before, xj, vj = z0[j], u0[j], x0[j], v0[j]
        for i in range(n):
            ui = u[j, i]
            zj = bouc_wen_step(zj, ui - before, ad, ct, ca, yt, ya)
            before = ui
            x[j, i], v[j, i], z[j, i] = xj, vj, zj
            f = kdj * ui + kqj * ui * ui - kj * zj + fj
            xj, vj = p00 * xj + p01 * vj + g0 * f, p10 * xj + p11 * vj + g1 * f


@_inline
def _stops_step(e: np.ndarray, du: float, thresholds: np.ndarray,
                weights: np.ndarray) -> float:
    """The stops e, in place, after an increment du (clip(e + du, -r, r)); returns
    sum w e."""
    out = 0.0
    for q in range(thresholds.size):
        r = thresholds[q]
        eq = min(max(e[q] + du, -r), r)
        e[q] = eq
        out += weights[q] * eq
    return out


@_compiled
def stops_trace(u: np.ndarray, u0: np.ndarray, e: np.ndarray, x0: np.ndarray, v0: np.ndarray,
                thresholds: np.ndarray, weights: np.ndarray, kd: np.ndarray, kq: np.ndarray,
                k: np.ndarray, f_ext: np.ndarray, coefficients: np.ndarray, x: np.ndarray,
                v: np.ndarray, z: np.ndarray) -> None:
    """`bouc_wen_trace` with Prandtl-Ishlinskii stops: z = sum w E; e (joints x stops) is
    the stops' state, in place."""
    joints, n = u.shape
    for j in range(joints):
        p00, p01, p10, p11, g0, g1 = coefficients[j]
        kdj, kqj, kj, fj = kd[j], kq[j], k[j], f_ext[j]
        before, xj, vj = u0[j], x0[j], v0[j]
        ej, wj = e[j], weights[j]
        for i in range(n):
            ui = u[j, i]
            zj = _stops_step(ej, ui - before, thresholds, wj)
            before = ui
            x[j, i], v[j, i], z[j, i] = xj, vj, zj
            f = kdj * ui + kqj * ui * ui - kj * zj + fj
            xj, vj = p00 * xj + p01 * vj + g0 * f, p10 * xj + p11 * vj + g1 * f


@_compiled
def creep_trace(u: np.ndarray, c: np.ndarray, gains: np.ndarray, decay: np.ndarray,
                inverse_tau: np.ndarray, out: np.ndarray, rate: np.ndarray) -> None:
    """The creep elements' sum and its rate (joints x samples) at each sample, before the
    step that u_i (held) drives; c (joints x elements) in place; decay = exp(-dt / tau)."""
    joints, n = u.shape
    for j in range(joints):
        for i in range(n):
            total = slope = 0.0
            for q in range(c.shape[1]):
                target = gains[j, q] * u[j, i]
                total += c[j, q]
                slope += (target - c[j, q]) * inverse_tau[j, q]
                c[j, q] = target + (c[j, q] - target) * decay[j, q]
            out[j, i], rate[j, i] = total, slope


@_compiled
def creep_samples(u: np.ndarray, gains: np.ndarray, time_constants_s: np.ndarray, dt: float,
                  linear: bool, out: np.ndarray) -> None:
    """out += the creep elements' sum at each sample of a voltage sampled every dt, from
    the equilibrium under the first sample; linear: u linear between samples (the ramp's
    exact response), else each sample held."""
    for q in range(gains.size):
        g, tau = gains[q], time_constants_s[q]
        a = math.exp(-dt / tau)
        ramp = 1.0 + tau / dt * expm1(-dt / tau) if linear else 0.0  # of the step's du
        c = g * u[0]
        out[0] += c
        for i in range(u.size - 1):
            c = g * u[i] + (c - g * u[i]) * a + g * (u[i + 1] - u[i]) * ramp
            out[i + 1] += c


@_compiled
def bouc_wen_samples(u: np.ndarray, alpha_d: float, c_towards: float, c_away: float,
                     linear: bool, z: np.ndarray, z_mid: np.ndarray) -> None:
    """z at each sample of a voltage sampled on a grid, reached from 0 V at rest, and
    (linear) at each mid-step of u linear between samples."""
    yt, ya = alpha_d / c_towards, alpha_d / c_away
    zi = bouc_wen_step(0.0, u[0], alpha_d, c_towards, c_away, yt, ya)
    z[0] = zi
    for i in range(u.size - 1):
        du = u[i + 1] - u[i]
        if linear:
            z_mid[i], zi = bouc_wen_half_and_whole(zi, du, alpha_d, c_towards, c_away, yt, ya)
        else:
            zi = bouc_wen_step(zi, du, alpha_d, c_towards, c_away, yt, ya)
        z[i + 1] = zi


@_compiled
def stops_samples(u: np.ndarray, thresholds: np.ndarray, weights: np.ndarray, linear: bool,
                  z: np.ndarray, z_mid: np.ndarray) -> None:
    """`bouc_wen_samples` of Prandtl-Ishlinskii stops (z = sum w E)."""
    e = np.zeros(thresholds.size)
    z[0] = _stops_step(e, u[0], thresholds, weights)
    for i in range(u.size - 1):
        du = u[i + 1] - u[i]
        if linear:
            mid = e.copy()
            z_mid[i] = _stops_step(mid, 0.5 * du, thresholds, weights)
        z[i + 1] = _stops_step(e, du, thresholds, weights)


@_compiled
def sampled_response(u: np.ndarray, z: np.ndarray, z_mid: np.ndarray, kd: float, kq: float,
                     k: float, f_ext: float, phi: np.ndarray, held: np.ndarray,
                     ramp: np.ndarray, bump: np.ndarray, linear: bool,
                     x: np.ndarray) -> None:
    """x at each sample of a voltage sampled on a grid, from rest in the equilibrium
    under its first sample, given z at the samples (and mid-step, linear).

    Held ('zoh'): the force of sample i acts over step i (held = Gamma). Linear: the
    voltage is linear within a step, z exact at both ends and at mid-step, and the force
    the parabola through them (for the quadratic term exactly): its response is held, ramp
    and bump (the responses over a step to a unit force, a ramp 0 -> 1 and the bump
    4 s (1 - s))."""
    p00, p01, p10, p11 = phi[0], phi[1], phi[2], phi[3]
    f_first = kd * u[0] + kq * u[0] * u[0] - k * z[0]
    x_first = (f_first + f_ext) / k
    g = 0.0  # the force of the sample, from the first one's
    xn, vn = 0.0, 0.0
    x[0] = x_first
    for i in range(u.size - 1):
        u_next, z_next = u[i + 1], z[i + 1]
        g_next = kd * u_next + kq * u_next * u_next - k * z_next - f_first
        if linear:
            du = u_next - u[i]
            bow = -k * (z_mid[i] - 0.5 * (z[i] + z_next)) - 0.25 * kq * du * du
            w0 = (held[0] - ramp[0]) * g + ramp[0] * g_next + bump[0] * bow
            w1 = (held[1] - ramp[1]) * g + ramp[1] * g_next + bump[1] * bow
        else:
            w0, w1 = held[0] * g, held[1] * g
        xn, vn = p00 * xn + p01 * vn + w0, p10 * xn + p11 * vn + w1
        x[i + 1] = x_first + xn
        g = g_next


@_compiled
def events_response(position: np.ndarray, voltage: np.ndarray, dt: float, m: float,
                    b: float, k: float, kd: float, f_ext: float, alpha_d: float,
                    c_towards: float, c_away: float, x: np.ndarray) -> None:
    """x at each point of a grid of period dt, from rest at the first event, of voltages
    applied at positions (in periods from the grid's point 0, non-decreasing) and held.

    An event at a grid instant acts after that point: it starts the step there. A force
    jump acts on its step for the time h left to the step's end, through Gamma(h); the
    force held from the steps before, through Gamma(dt)."""
    yt, ya = alpha_d / c_towards, alpha_d / c_away
    c = zoh(m, b, k, dt)
    part, last_h = c, dt
    xn = vn = held = z = u_before = f_before = 0.0  # before the rest: no force
    e = 0
    x[0] = 0.0
    for step in range(x.size - 1):
        w0, w1 = c.g0 * held, c.g1 * held
        while e < position.size and math.floor(position[e] + 1e-9) <= step:
            z = bouc_wen_step(z, voltage[e] - u_before, alpha_d, c_towards, c_away, yt, ya)
            u_before = voltage[e]
            f = kd * u_before - k * z + f_ext
            jump, f_before = f - f_before, f
            h = min(max((step + 1 - position[e]) * dt, 0.0), dt)
            if h != last_h:
                part, last_h = zoh(m, b, k, h), h
            w0 += part.g0 * jump
            w1 += part.g1 * jump
            held += jump
            e += 1
        xn, vn = c.p00 * xn + c.p01 * vn + w0, c.p10 * xn + c.p11 * vn + w1
        x[step + 1] = xn


@_compiled
def replay(event_ns: np.ndarray, event_u: np.ndarray, rest: np.ndarray, times_ns: np.ndarray,
           m: np.ndarray, b: np.ndarray, k: np.ndarray, kd: np.ndarray, f_ext: np.ndarray,
           alpha_d: np.ndarray, c_towards: np.ndarray, c_away: np.ndarray,
           x: np.ndarray, v: np.ndarray, z: np.ndarray, u: np.ndarray) -> None:
    """The state (samples x joints) at each of times_ns, before what is stamped at the same
    instant, of the joints driven by the voltages applied at event_ns (event 0 a rest)."""
    joints = event_u.shape[1]
    for j in range(joints):
        ad, ct, ca = alpha_d[j], c_towards[j], c_away[j]
        yt, ya = ad / ct, ad / ca
        kj, kdj, fj = k[j], kd[j], f_ext[j]
        t = event_ns[0]
        xj = vj = zj = uj = 0.0
        last_h, c = -1.0, zoh(m[j], b[j], kj, 1.0)
        e = 0
        for i in range(times_ns.size):
            while True:
                stop = times_ns[i]
                if e < event_ns.size and event_ns[e] < stop:
                    stop = event_ns[e]
                h = (stop - t) * 1e-9
                if h > 0.0:
                    if h != last_h:
                        c, last_h = zoh(m[j], b[j], kj, h), h
                    f = kdj * uj - kj * zj + fj
                    xj, vj = (c.p00 * xj + c.p01 * vj + c.g0 * f,
                              c.p10 * xj + c.p11 * vj + c.g1 * f)
                t = stop
                if e == event_ns.size or event_ns[e] >= times_ns[i]:
                    break
                if rest[e]:
                    xj = vj = zj = uj = 0.0
                zj = bouc_wen_step(zj, event_u[e, j] - uj, ad, ct, ca, yt, ya)
                uj = event_u[e, j]
                e += 1
            x[i, j], v[i, j], z[i, j], u[i, j] = xj, vj, zj, uj


@_compiled
def expm(a: np.ndarray) -> np.ndarray:
    """exp(a) of a small square matrix: its Taylor series, summed until the next term is
    below round-off of the sum, on a / 2^s with norm <= 1/2, squared s times."""
    n = a.shape[0]
    if not np.all(np.isfinite(a)):
        raise ValueError('expm: the matrix is not finite')
    norm = np.abs(a).sum(axis=0).max()
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.0 else 0
    scaled = a / 2.0 ** squarings
    out = np.eye(n)
    term = np.eye(n)
    order = 0
    while True:  # the norm of term k is below 2^-k / k!: ends within 20 terms
        order += 1
        term = term @ scaled / order
        out += term
        if np.abs(term).max() <= 1e-17 * np.abs(out).max():
            break
    for _ in range(squarings):
        out = out @ out
    return out
