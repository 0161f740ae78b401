"""High-precision reference solutions built with scipy, independent of the core's closed forms."""
from __future__ import annotations

import numpy as np
from scipy.integrate import odeint, solve_ivp

from piezo_ros.core import StageParams

RTOL = 1e-10


def _dz_du(p: StageParams, s: float):
    """Right-hand side of eq 12 divided by du/dt, for a path of direction s."""
    def rhs(_u, z):
        return [p.alpha * p.d - p.beta * s * z[0] - p.gamma * abs(z[0])]
    return rhs


def reference_hysteresis(voltage: np.ndarray, p: StageParams, z0: float = 0.0,
                         u0: float = 0.0) -> np.ndarray:
    """z after each held sample, by integrating dz/du along the sampled voltage path."""
    path = np.concatenate([[u0], np.asarray(voltage, dtype=float)])
    z = np.empty(path.size)
    z[0] = z0
    i = 0
    while i < path.size - 1:
        du = path[i + 1] - path[i]
        if du == 0.0:
            z[i + 1] = z[i]
            i += 1
            continue
        s = np.sign(du)
        j = i + 1
        while j + 1 < path.size and (path[j + 1] - path[j]) * s >= 0.0:
            j += 1
        sol = solve_ivp(_dz_du(p, s), (path[i], path[j]), [z[i]], method='Radau',
                        rtol=RTOL, atol=1e-20, dense_output=True)
        z[i + 1:j + 1] = sol.sol(path[i + 1:j + 1])[0]
        z[j] = sol.y[0, -1]
        i = j
    return z[1:]


def reference_held(voltage: np.ndarray, dt: float, p: StageParams | None = None) -> np.ndarray:
    """Displacement at k dt for voltage[k] held on [k dt, (k+1) dt), from rest.

    The force on each interval is constant; the linear stage is integrated by
    LSODA (stiff BDF, rtol 1e-11) interval by interval, restarting at each jump.
    """
    p = p or StageParams()
    z = reference_hysteresis(voltage, p)
    force = p.k * (p.d * np.asarray(voltage) - z) + p.f_ext
    jac = np.array([[0.0, 1.0], [-p.k / p.m, -p.b / p.m]])
    x = np.empty(len(force))
    state = np.zeros(2)
    for i, f in enumerate(force):
        x[i] = state[0]
        state = odeint(lambda s, _t, f=f: [s[1], (f - p.b * s[1] - p.k * s[0]) / p.m],
                       state, [0.0, dt], Dfun=lambda _s, _t: jac,
                       rtol=RTOL / 10, atol=1e-17, mxstep=100000)[-1]
    return x


def reference_linear(t_knots: np.ndarray, u_knots: np.ndarray, t_eval: np.ndarray,
                     p: StageParams) -> np.ndarray:
    """Displacement at t_eval for a continuous voltage, linear between knots, from rest.

    Eqs 11-12 as one ODE in [x, v, z] (u' constant between knots), integrated by Radau
    knot to knot and restarted where z crosses zero (the kink of |z|).
    """
    def rhs(_t, s, rate):
        x, v, z = s
        force = p.k * (p.d * u_at(_t) - z) + p.f_ext
        return [v, (force - p.b * v - p.k * x) / p.m,
                p.alpha * p.d * rate - p.beta * abs(rate) * z - p.gamma * rate * abs(z)]

    def u_at(t):
        return np.interp(t, t_knots, u_knots)

    def crossing(_t, s, _rate):
        return s[2]

    state = np.array([p.f_ext / p.k, 0.0, 0.0])  # at rest at 0 V before the first knot
    out = np.full(len(t_eval), np.nan)
    t_eval = np.asarray(t_eval, float)
    for a, b, ua, ub in zip(t_knots[:-1], t_knots[1:], u_knots[:-1], u_knots[1:]):
        rate = (ub - ua) / (b - a)
        t = a
        while t < b:
            inside = (t_eval >= t) & (t_eval <= b)
            sol = solve_ivp(rhs, (t, b), state, method='Radau', args=(rate,), rtol=RTOL,
                            atol=[1e-17, 1e-14, 1e-17], events=crossing,
                            t_eval=t_eval[inside], dense_output=False)
            if sol.t_events[0].size and sol.t_events[0][-1] > t + 1e-12:
                t_cross = sol.t_events[0][-1]
                keep = sol.t <= t_cross
                out[np.flatnonzero(inside)[:keep.sum()]] = sol.y[0, keep]
                state = sol.y_events[0][-1].copy()
                state[2] = 0.0
                t = t_cross
                continue
            out[inside] = sol.y[0]
            state, t = sol.y[:, -1], b
    return out


def triangles_recorded(p: StageParams, rate_hz: float,
                       amplitudes=(60.0, 100.0, 80.0, 70.0, 90.0), noise_m: float = 0.0,
                       seed: int = 0, tail_s: float = 0.2):
    """What a data recorder sampling a continuous drive would export: 1 Hz triangles, one
    per amplitude, then a rest; the displacement from `reference_linear`, plus seeded white
    noise. Returns (t, u, x)."""
    t_knots, u_knots = [0.0], [0.0]
    for i, a in enumerate(amplitudes):
        t_knots += [i + 0.5, i + 1.0]
        u_knots += [a, 0.0]
    t_knots.append(len(amplitudes) + tail_s)
    u_knots.append(0.0)
    t = np.arange(int(round(t_knots[-1] * rate_hz)) + 1) / rate_hz
    x = reference_linear(np.array(t_knots), np.array(u_knots), t, p)
    x = x + noise_m * np.random.default_rng(seed).standard_normal(t.size)
    return t, np.interp(t, t_knots, u_knots), x


# numpy dispatches exp and expm1 to SIMD kernels (AVX-512 where the CPU has it) that may
# differ from math's, and from each other at other array sizes, in the last bit: two code
# paths are held together to a few units in the last place of the quantity's scale, never
# to the bit (that only a rerun of the same path guarantees). On an AVX-512 CPU,
# NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL" puts numpy on its AVX2 kernels, which agree
# with math's there: run the suite both ways to see a test that leans on the bit.
ULPS = 8


def assert_round_off(got, want, ulps: int = ULPS, scale: float | None = None) -> None:
    """|got - want| within `ulps` units in the last place of scale (default: max |want|)."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape, (got.shape, want.shape)
    scale = float(np.max(np.abs(want), initial=0.0)) if scale is None else scale
    limit = ulps * np.spacing(scale) if scale > 0.0 else 0.0
    worst = float(np.max(np.abs(got - want), initial=0.0))
    assert worst <= limit, f'differs by {worst:.3g}, over {ulps} ulp of {scale:.3g} ({limit:.3g})'


def reference_model(t_knots: np.ndarray, u_knots: np.ndarray, t_eval: np.ndarray,
                    p: StageParams) -> np.ndarray:
    """The measured position at t_eval of any model of StageParams, for a voltage linear
    between knots, from rest at 0 V: one ODE in [x, v, z, creep...] integrated by Radau knot
    to knot (restarted where a Bouc-Wen z crosses zero), with the Prandtl-Ishlinskii stops
    by their definition (each stop follows u within [-r, r], along a monotone interval)."""
    gains = np.array(p.creep_gains)
    taus = np.array(p.creep_time_constants_s)
    r = np.array(p.pi_thresholds)
    w = np.array(p.pi_weights)
    pi = p.hysteresis == 'prandtl_ishlinskii'

    def rhs(t, s, rate, u_a, t_a, stops_a):
        x, v, z = s[:3]
        u = u_a + rate * (t - t_a)
        if pi:
            z = float(np.dot(w, np.clip(stops_a + (u - u_a), -r, r)))
            dz = 0.0
        else:
            dz = p.alpha * p.d * rate - p.beta * abs(rate) * z - p.gamma * rate * abs(z)
        force = p.k * (p.d * u + p.d_quadratic * u * u - z) + p.f_ext
        return [v, (force - p.b * v - p.k * x) / p.m, dz, *((gains * u - s[3:]) / taus)]

    def crossing(_t, s, *_):
        return 1.0 if pi else s[2]

    state = np.concatenate([[p.f_ext / p.k, 0.0, 0.0], np.zeros(gains.size)])
    stops = np.zeros(r.size)
    out = np.full(len(t_eval), np.nan)
    t_eval = np.asarray(t_eval, float)
    for a, b, ua, ub in zip(t_knots[:-1], t_knots[1:], u_knots[:-1], u_knots[1:]):
        rate = (ub - ua) / (b - a)
        t, u_t = a, ua
        while t < b:
            inside = (t_eval >= t) & (t_eval <= b)
            sol = solve_ivp(rhs, (t, b), state, method='Radau', args=(rate, u_t, t, stops),
                            rtol=RTOL, atol=1e-17, events=crossing, dense_output=True)
            end = sol.t_events[0][-1] if sol.t_events[0].size else b
            if end - t <= 1e-9 * (b - t):  # the crossing it restarted from
                end = b
            inside &= t_eval <= end
            if inside.any():
                y = sol.sol(t_eval[inside])
                out[inside] = y[0] + y[3:].sum(axis=0) + p.sensor_offset
            if end < b:
                state = sol.y_events[0][-1].copy()
                state[2] = 0.0
                t, u_t = end, ua + rate * (end - a)
                continue
            state, t = sol.y[:, -1], b
        stops = np.clip(stops + (ub - ua), -r, r)
    return out


def reference_held_model(voltage: np.ndarray, dt: float, p: StageParams) -> np.ndarray:
    """The measured position at k dt for voltage[k] held on [k dt, (k+1) dt), from rest, of
    any model: z after each jump along the voltage path (eq 12 by Radau in u, or the stops
    by their definition), then [x, v, creep...] by LSODA interval by interval."""
    voltage = np.asarray(voltage, float)
    if p.hysteresis == 'prandtl_ishlinskii':
        r, w = np.array(p.pi_thresholds), np.array(p.pi_weights)
        stops, before, z = np.zeros(r.size), 0.0, []
        for u in voltage:
            stops = np.clip(stops + (u - before), -r, r)
            before = u
            z.append(float(np.dot(w, stops)))
        z = np.array(z)
    else:
        z = reference_hysteresis(voltage, p)
    gains = np.array(p.creep_gains)
    taus = np.array(p.creep_time_constants_s)
    state = np.concatenate([[0.0, 0.0], np.zeros(gains.size)])
    out = np.empty(voltage.size)
    for i, (u, zi) in enumerate(zip(voltage, z)):
        out[i] = state[0] + state[2:].sum() + p.sensor_offset
        force = p.k * (p.d * u + p.d_quadratic * u * u - zi) + p.f_ext

        def rhs(s, _t, force=force, u=u):
            return [s[1], (force - p.b * s[1] - p.k * s[0]) / p.m, *((gains * u - s[2:]) / taus)]
        state = odeint(rhs, state, [0.0, dt], rtol=RTOL / 10, atol=1e-17, mxstep=100000)[-1]
    return out
