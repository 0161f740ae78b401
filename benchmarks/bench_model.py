"""Model accuracy and cost against the integrators a user would otherwise pick."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from reference import reference_held  # noqa: E402

from benchmarks.common import write_table  # noqa: E402
from piezo_ros.core import PiezoStage, StageParams, simulate  # noqa: E402
from piezo_ros.core.signals.waveforms import Waveform  # noqa: E402

P = StageParams()
T_END = 3.0


def rhs(p: StageParams, u: float, du_dt: float, s: np.ndarray) -> np.ndarray:
    """Eqs 11-12 as an ODE in time, for a derivative-based integrator."""
    x, v, z = s
    dz = p.alpha * p.d * du_dt - p.beta * abs(du_dt) * z - p.gamma * du_dt * abs(z)
    return np.array([v, (p.k * (p.d * u - z) + p.f_ext - p.b * v - p.k * x) / p.m, dz])


def fixed_step(u: np.ndarray, dt: float, method: str) -> np.ndarray:
    """Explicit Euler or RK4 at dt; a sample-to-sample change is a ramp over the step."""
    s, out = np.zeros(3), np.empty(u.size)
    for i in range(u.size):
        out[i] = s[0]
        u0, u1 = u[i], u[i + 1] if i + 1 < u.size else u[i]
        rate = (u1 - u0) / dt
        if method == 'euler':
            s = s + dt * rhs(P, u0, rate, s)
        else:
            k1 = rhs(P, u0, rate, s)
            k2 = rhs(P, u0 + rate * dt / 2, rate, s + dt / 2 * k1)
            k3 = rhs(P, u0 + rate * dt / 2, rate, s + dt / 2 * k2)
            k4 = rhs(P, u1, rate, s + dt * k3)
            s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(s)):
            out[i:] = np.nan
            break
    return out


def adaptive(u: np.ndarray, dt: float, method: str, rtol: float | None = None) -> np.ndarray:
    """solve_ivp on the samples joined linearly (what a user hands an adaptive solver)."""
    t = np.arange(u.size) * dt
    slope = np.append(np.diff(u) / dt, 0.0)

    def f(tt, s):
        i = min(int(tt / dt), u.size - 1)
        return rhs(P, u[i] + slope[i] * (tt - t[i]), slope[i], s)

    kwargs = {} if rtol is None else {'rtol': rtol, 'atol': 1e-14}
    sol = solve_ivp(f, (0.0, t[-1]), np.zeros(3), method=method, t_eval=t, **kwargs)
    return sol.y[0] if sol.success else np.full(u.size, np.nan)


def timed(fn, *args) -> tuple[np.ndarray, float]:
    """Result and best wall time of up to 200 runs, fewer once 0.5 s have been spent."""
    best, spent = float('inf'), 0.0
    for _ in range(200):
        start = time.perf_counter()
        result = fn(*args)
        elapsed = time.perf_counter() - start
        best, spent = min(best, elapsed), spent + elapsed
        if spent > 0.5:
            break
    return result, best


def accuracy() -> None:
    rows = []
    for amplitude in (80.0, 100.0):
        for dt in (1e-4, 1e-3, 5e-3, 1e-2):
            u = Waveform(amplitude=amplitude).sample(np.arange(int(round(T_END / dt)) + 1) * dt)
            ref = reference_held(u, dt)
            peak = np.max(np.abs(ref))
            exact, t_exact = timed(lambda: simulate(u, dt).displacement)
            candidates = {'this model (exact update)': (exact, t_exact),
                          'explicit Euler': timed(fixed_step, u, dt, 'euler'),
                          'RK4': timed(fixed_step, u, dt, 'rk4'),
                          'solve_ivp RK45 (default tol)': timed(adaptive, u, dt, 'RK45'),
                          'solve_ivp LSODA (default tol)': timed(adaptive, u, dt, 'LSODA')}
            if dt == 1e-3:
                candidates['solve_ivp Radau rtol 1e-8'] = timed(adaptive, u, dt, 'Radau', 1e-8)
            for name, (x, seconds) in candidates.items():
                err = np.max(np.abs(x - ref)) / peak if np.all(np.isfinite(x)) else float('inf')
                rows.append([f'{amplitude:g}', f'{dt:g}', name,
                             'diverged' if err == float('inf') else f'{err:.2e}',
                             f'{seconds * 1e3:.2f}', f'{seconds / t_exact:.0f}x'])
    write_table('model_accuracy', 'Model accuracy and cost (paper triangles, 3 s)',
                ['amplitude [V]', 'dt [s]', 'method', 'max error / peak', 'wall [ms]',
                 'time / this model'], rows,
                'Error against LSODA at rtol 1e-11 on the same held input (test/reference.py). '
                'Euler, RK4 and solve_ivp can only take a sampled input as a ramp over the step. '
                'Wall time: best of up to 200 runs (fewer once 0.5 s are spent). Targets: this '
                'model <= 1e-6 of peak at every dt, >= 1000x faster than Radau at rtol 1e-8.')


def step_cost() -> None:
    n = 200_000
    stage = PiezoStage(dt=1e-3)
    u = Waveform(amplitude=100.0).sample(np.arange(n) * 1e-3).tolist()
    start = time.perf_counter()
    for value in u:
        stage.step(value)
    per_step = (time.perf_counter() - start) / n
    s = np.zeros(3)
    start = time.perf_counter()
    for value in u[:20_000]:
        s = s + 1e-3 * rhs(P, value, 0.0, s)
    euler = (time.perf_counter() - start) / 20_000
    _, t_trace = timed(simulate, np.asarray(u), 1e-3)
    write_table('step_cost', 'Per-step and offline trace cost',
                ['measure', 'value', 'baseline (explicit Euler step, numpy)', 'ratio'],
                [['node model step [µs/step]', f'{per_step * 1e6:.2f}',
                  f'{euler * 1e6:.2f} µs', f'{per_step / euler:.2f}'],
                 ['offline trace [samples/s]', f'{n / t_trace:.3g}', f'{1 / euler:.3g}/s',
                  f'{(n / t_trace) * euler:.1f}']],
                'Targets: <= 2 µs/step, >= 1e6 samples/s.')


if __name__ == '__main__':
    accuracy()
    step_cost()
