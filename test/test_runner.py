"""Clock-driven stepping: grid, catch-up, command timing, time going backwards."""
from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.core import PiezoStage, simulate
from piezo_ros.core.runner import StageRunner

P = 1_000_000  # 1 ms in ns
T0 = 5_000_000_000


def make() -> StageRunner:
    runner = StageRunner(PiezoStage(dt=1e-3), P)
    runner.start(T0)
    return runner


def test_on_time_ticks_equal_offline():
    runner = make()
    u = np.linspace(0.0, 90.0, 100)
    xs = []
    for k, value in enumerate(u):
        runner.command(T0 + k * P, value)
        assert runner.advance_to(T0 + (k + 1) * P + 300_000).steps == 1  # jittered tick
        xs.append(runner.stage.x)
    expected = simulate(np.append(u, 0.0), 1e-3).displacement[1:]
    np.testing.assert_allclose(xs, expected, rtol=0, atol=1e-12 * np.max(np.abs(expected)))


def test_late_tick_is_caught_up_with_commands_at_their_instants():
    on_time, late = make(), make()
    commands = {3: 20.0, 4: 40.0, 9: 10.0}
    u = np.zeros(12)
    for k, value in commands.items():
        u[k:] = value
    for k in range(12):
        if k in commands:
            on_time.command(T0 + k * P - 10, commands[k])
        on_time.advance_to(T0 + (k + 1) * P)
    for k, value in commands.items():
        late.command(T0 + k * P - 10, value)
    assert late.advance_to(T0 + 12 * P).steps == 12
    assert late.t_ns == on_time.t_ns == T0 + 12 * P
    assert late.stage.x == pytest.approx(on_time.stage.x, rel=1e-12)
    assert late.stage.x == pytest.approx(simulate(np.append(u, 0.0), 1e-3).displacement[12],
                                         rel=1e-12)


def test_time_backwards_integrates_nothing():
    runner = make()
    runner.command(T0, 80.0)
    runner.advance_to(T0 + 50 * P)
    state = runner.stage.state
    result = runner.advance_to(T0 + 10 * P)
    assert result.jumped_back and result.steps == 0
    assert runner.stage.state == state and runner.t_ns == T0 + 10 * P
    runner.advance_to(T0 + 11 * P)
    assert runner.stage.x != state.x  # resumes from the held state


def test_rate_change_keeps_physical_time():
    runner = make()
    runner.command(T0, 70.0)
    runner.advance_to(T0 + 10 * P + 400_000)
    runner.set_period(P // 4, T0 + 10 * P + 400_000)  # new grid from 10.4 ms, 0.25 ms steps
    runner.advance_to(T0 + 20_150_000)
    assert runner.t_ns == T0 + 20_150_000
    reference = PiezoStage(dt=1e-3)
    reference.apply(70.0)
    reference.advance_by(20.15e-3)
    assert runner.stage.dt == 0.25e-3
    assert runner.stage.x == pytest.approx(reference.x, rel=1e-12)
