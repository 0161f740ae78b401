"""Model accuracy and cost against the integrators a user would otherwise pick."""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from reference import reference_held  # noqa: E402

from benchmarks.common import untimed_in_parallel, write_table  # noqa: E402
from piezo_ros.core import PiezoStage, StageParams, hysteresis_update, simulate  # noqa: E402
from piezo_ros.core.model.discretize import zoh  # noqa: E402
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
    """Result and best wall time of 3 to 200 runs (no more once 0.5 s have been spent). A
    first call's imports are in the first run only, which the best of three leaves out
    (they made this model's first row 600-900 ms, against 1.4-2.2 ms in the next); and a
    slow method's time is a best of several too, as this model's is."""
    best, spent = float('inf'), 0.0
    for run in range(200):
        start = time.perf_counter()
        result = fn(*args)
        elapsed = time.perf_counter() - start
        best, spent = min(best, elapsed), spent + elapsed
        if spent > 0.5 and run >= 2:
            break
    return result, best


def accuracy() -> None:
    rows = []
    cases = [(a, dt) for a in (80.0, 100.0) for dt in (1e-4, 1e-3, 5e-3, 1e-2)]
    inputs = [Waveform(amplitude=a).sample(np.arange(int(round(T_END / dt)) + 1) * dt)
              for a, dt in cases]
    references = untimed_in_parallel(reference_held, inputs, [dt for _, dt in cases])
    for (amplitude, dt), u, ref in zip(cases, inputs, references):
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
                'Wall time: best of 3 to 200 runs (no more once 0.5 s are spent). Targets: '
                'this model <= 1e-6 of peak at every dt, >= 1000x faster than Radau at rtol '
                '1e-8.')


def step_cost() -> None:
    n = 200_000
    u = Waveform(amplitude=100.0).sample(np.arange(n) * 1e-3).tolist()
    per_step = euler = math.inf
    for _ in range(3):  # the best of three, each side: a slow phase of the host is not theirs
        stage = PiezoStage(dt=1e-3)
        start = time.perf_counter()
        for value in u:
            stage.step(value)
        per_step = min(per_step, (time.perf_counter() - start) / n)
        s = np.zeros(3)
        start = time.perf_counter()
        for value in u[:20_000]:
            s = s + 1e-3 * rhs(P, value, 0.0, s)
        euler = min(euler, (time.perf_counter() - start) / 20_000)
    long_u = Waveform(amplitude=100.0).sample(np.arange(2_000_000) * 1e-5)  # 20 cycles
    _, t_trace = timed(simulate, long_u, 1e-5)
    rate = long_u.size / t_trace
    write_table('step_cost', 'Per-step and offline trace cost (one joint)',
                ['measure', 'value', 'baseline', 'ratio', 'target', 'met'],
                [['node model step [µs/step]', f'{per_step * 1e6:.2f}',
                  f'explicit Euler step, numpy: {euler * 1e6:.2f} µs', f'{per_step / euler:.2f}',
                  '<= 0.5', _met(per_step / euler <= 0.5)],
                 ['offline trace, 2e6 samples [samples/s]', f'{rate:.3g}', '', '',
                  '>= 1e8', _met(rate >= 1e8)]],
                'The node\'s step: PiezoStage.step on floats, as the stage node ticks (the '
                'best of 3 passes of 200 000 steps, and of 20 000 Euler steps). '
                'Offline: simulate() of 20 cycles of the 100 V triangle at 100 kHz, compiled '
                '(best of 3 or more runs, the first call\'s compilation or cache load left '
                'out: see the next table).')


def _met(ok: bool) -> str:
    return 'yes' if ok else 'NO'


COMPILE_PROBE = """
import json, sys, time
import numpy as np
start = time.perf_counter()
from piezo_ros.core.model import kernels  # noqa: F401  numba's import
imported = time.perf_counter()
from piezo_ros.core import simulate
from piezo_ros.core.identify.simulate import Sampled, displacement
from piezo_ros.core.model.params import StageParams
u = np.linspace(0.0, 100.0, 1000)
simulate(u, 1e-3)
traced = time.perf_counter()
displacement(StageParams(), Sampled(u, 1e-3))
fitted = time.perf_counter()
print(json.dumps([imported - start, traced - imported, fitted - traced]))
"""


def compile_cost() -> None:
    """The kernels' first calls in a fresh process: compiled into an empty cache, then from
    that cache."""
    import json
    import os
    import subprocess
    import tempfile

    rows = []
    with tempfile.TemporaryDirectory(prefix='piezo_numba_') as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for case in ('cold (empty cache: compiles)', 'warm (cached)', 'warm (cached)'):
            out = subprocess.run([sys.executable, '-c', COMPILE_PROBE], env=env, check=True,
                                 capture_output=True, text=True, timeout=600).stdout
            numba_import, trace, identify = json.loads(out)
            first = trace + identify
            rows.append([case, f'{numba_import:.2f}', f'{trace:.2f}', f'{identify:.2f}',
                         f'{first:.2f}', '' if case.startswith('cold') else _met(first <= 0.5)])
    write_table('kernels_compile', 'Compiled kernels: first calls in a fresh process',
                ['case', 'import numba [s]', 'first simulate() [s]',
                 'first identification simulation [s]', 'first calls [s]',
                 'first calls <= 0.5 s'], rows,
                'Each row a new Python process with NUMBA_CACHE_DIR set to one new directory: '
                'the first compiles every kernel it calls and caches it, the others load them. '
                'numba\'s import is paid once per process by the offline paths only (the nodes '
                'never import it). Target: first calls from the cache <= 0.5 s; the cold '
                'compile is information.')


def _scalar_steps(joints: int, u: np.ndarray) -> float:
    """Seconds per step of a Python loop over scalar stages: the closed forms on floats."""
    p = StageParams()
    c = zoh(p.m, p.b, p.k, 1e-3)
    ad, kd = p.alpha * p.d, p.k * p.d
    x, v, z, prev = [0.0] * joints, [0.0] * joints, [0.0] * joints, [0.0] * joints
    start = time.perf_counter()
    for value in u.tolist():
        for j in range(joints):
            z[j] = hysteresis_update(z[j], value - prev[j], ad, p.beta, p.gamma)
            prev[j] = value
            f = kd * value - p.k * z[j]
            x[j], v[j] = (c.p00 * x[j] + c.p01 * v[j] + c.g0 * f,
                          c.p10 * x[j] + c.p11 * v[j] + c.g1 * f)
    return (time.perf_counter() - start) / u.size


def _per_step(stage: PiezoStage, cycle) -> float:
    """Seconds per step: the best of 3 to 20 cycles from rest (no more once 0.5 s have
    been spent), as `timed`; a whole cycle has both reversals and both zero crossings."""
    best, spent = float('inf'), 0.0
    for run in range(20):
        stage.reset()
        start = time.perf_counter()
        steps = len(cycle())
        elapsed = time.perf_counter() - start
        best, spent = min(best, elapsed / steps), spent + elapsed
        if spent > 0.5 and run >= 2:
            break
    return best


def joints() -> None:
    """The vectorised model for 1 ... 10000 joints against a loop of scalar stages."""
    rows = []
    u = Waveform(amplitude=100.0).sample(np.arange(1000) * 1e-3)  # a whole cycle
    for n in (1, 10, 100, 1000, 10000):
        params = [StageParams(alpha=0.36 + 0.04 * j / n) for j in range(n)]
        stage = PiezoStage(params, 1e-3)
        commands = [value * np.linspace(0.8, 1.0, n) for value in u]
        held = _per_step(stage, lambda: [stage.advance() for _ in commands])
        moving = _per_step(stage, lambda: [(stage.apply(c), stage.advance()) for c in commands])
        scalar = _scalar_steps(n, u[:max(5, min(500, 20_000 // n))])
        samples = max(200, min(20_000, 20_000_000 // n))
        trace_u = np.outer(Waveform(amplitude=100.0).sample(np.arange(samples) * 1e-4),
                           np.linspace(0.8, 1.0, n))
        _, t_trace = timed(simulate, trace_u, 1e-4, params)
        _, t_exp = timed(np.exp, trace_u)  # with its output allocated, as simulate's are
        per_sample, per_exp = t_trace / trace_u.size, t_exp / trace_u.size
        rows.append([n, f'{held * 1e6:.1f}', f'{moving * 1e6:.1f}', f'{scalar * 1e6:.1f}',
                     f'{scalar / moving:.1f}', samples, f'{trace_u.size / t_trace:.3g}',
                     f'{per_sample * 1e9:.2f}', f'{per_exp * 1e9:.2f}',
                     f'{per_sample / per_exp:.2f}',
                     _met(scalar / moving >= 30.0 and per_sample / per_exp <= 4.0)
                     if n == 1000 else ''])
    write_table('joints_model', 'The model over many joints (one call for all)',
                ['joints', 'step, voltages held [µs]', 'step with new voltages on every joint '
                 '[µs]', 'loop of scalar stages [µs/step]', 'speed-up', 'offline samples',
                 'offline trace [joint-samples/s]', 'offline [ns/joint-sample]',
                 'np.exp pass [ns/element]', 'offline / np.exp', 'targets met'], rows,
                'A step: advance() of all joints; with new voltages: apply() (the exact '
                'hysteresis update) then advance(); each the best of 3 or more 1 Hz cycles '
                'at 1 kHz from rest. The loop: the same closed forms on Python '
                'floats, joint by joint. Offline: simulate() of a 10 kHz triangle, a column per '
                'joint with its own amplitude and alpha, compiled; np.exp: one pass over as '
                'many elements, in the same run (its cost per element depends on the SIMD '
                'the CPU offers numpy, the kernel\'s far less). Targets: 1000 joints with new '
                'voltages >= 30x the loop of scalar stages; offline for 1000 joints <= 4 '
                'np.exp passes per joint-sample.')


if __name__ == '__main__':
    accuracy()
    step_cost()
    compile_cost()
    joints()
