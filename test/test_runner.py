"""Clock-driven stepping: grid, catch-up, command timing, time going backwards."""
from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.core import PiezoStage, simulate
from piezo_ros.core.model.runner import StageRunner
from reference import reference_held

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
        xs.append(runner.stage.x[0])
    expected = simulate(np.append(u, 0.0), 1e-3).displacement[1:]
    np.testing.assert_allclose(xs, expected, rtol=0, atol=1e-12 * np.max(np.abs(expected)))


def test_commands_take_effect_at_their_instants_between_steps_and_late_ticks_catch_up():
    # commands at instants between the 1 ms steps, against the held reference on a 0.1 ms grid
    commands = {23: 20.0, 41: 45.0, 47: 30.0, 88: 60.0, 90: 10.0}  # 0.1 ms -> V
    fine = np.zeros(120)
    for k, value in commands.items():
        fine[k:] = value
    expected = reference_held(fine, 1e-4)[10::10]  # x at 1, 2, ... 11 ms
    fine_grid = simulate(fine, 1e-4).displacement[10::10]  # the core in 0.1 ms whole steps
    on_time, late = make(), make()
    xs = []
    for k in range(11):
        tick = T0 + (k + 1) * P + 200_000  # a jittered tick, after the commands up to then
        for at, value in commands.items():
            if k * P + 200_000 < at * 100_000 <= (k + 1) * P + 200_000:
                on_time.command(T0 + at * 100_000, value)
        assert on_time.advance_to(tick).steps == 1
        xs.append(on_time.stage.x[0])
    peak = np.max(np.abs(expected))
    np.testing.assert_allclose(xs, expected, rtol=0, atol=1e-9 * peak)  # the reference's own
    np.testing.assert_allclose(xs, fine_grid, rtol=0, atol=1e-13 * peak)  # partial steps exact
    for at, value in commands.items():
        late.command(T0 + at * 100_000, value)
    assert late.advance_to(T0 + 11 * P).steps == 11  # one late tick for eleven steps
    assert late.t_ns == on_time.t_ns == T0 + 11 * P
    assert late.stage.x == pytest.approx(on_time.stage.x, rel=1e-12)
    assert late.stage.z == on_time.stage.z


def test_a_command_between_ticks_moves_the_next_sample():
    runner = make()
    runner.advance_to(T0 + 5 * P)
    runner.command(T0 + 5 * P + 700_000, 50.0)  # 0.3 ms before the next step
    runner.advance_to(T0 + 6 * P + 100_000)
    assert runner.stage.u == 50.0 and runner.stage.x > 0.0 and runner.t_ns == T0 + 6 * P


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


def test_rate_change_keeps_physical_time_and_command_instants():
    runner = make()
    runner.command(T0, 70.0)
    runner.advance_to(T0 + 10 * P + 100_000)
    runner.command(T0 + 10 * P + 200_000, 30.0)  # after the last step, before the change
    runner.set_period(P // 4, T0 + 10 * P + 400_000)  # new grid from 10.4 ms, 0.25 ms steps
    runner.advance_to(T0 + 20_150_000)
    assert runner.t_ns == T0 + 20_150_000
    reference = PiezoStage(dt=1e-3)
    reference.apply(70.0)
    reference.advance_by(10.2e-3)
    reference.apply(30.0)
    reference.advance_by(9.95e-3)
    assert runner.stage.dt == 0.25e-3
    assert runner.stage.x == pytest.approx(reference.x, rel=1e-12)


def test_servo_targets_off_the_grid_are_sampled_at_the_next_step():
    """Targets stamped between steps (and one on a step: after its sample) in servo mode,
    ticks jittered and caught up late, against the servo stepped by hand on the grid."""
    from piezo_ros.core.control import PidGains
    from piezo_ros.core.control.servo import Servo

    def servo() -> Servo:
        return Servo([PiezoStage().params[0]], PidGains(), np.array([-30.0]),
                     np.array([150.0]), 1e-3)

    targets = {3.4: 20e-6, 41.0: 30e-6, 41.9: 32e-6, 77.2: 12e-6, 77.6: 14e-6}  # ms -> m
    runner = make()
    runner.engage(servo())
    waiting = [(T0 + round(at * 1e6), position) for at, position in targets.items()]
    for tick_ms in [1.3, 2.2, 9.9, 10.1, 41.05, 41.5, 60.0, 77.3, 78.4, 79.0, 120.0]:
        now = T0 + round(tick_ms * 1e6)
        while waiting and waiting[0][0] <= now:  # received before this tick
            stamp, position = waiting.pop(0)
            runner.target(stamp, np.array([position]))
        runner.advance_to(now)
    stage, twin = PiezoStage(dt=1e-3), servo()
    twin.engage(stage.u, stage.x)
    for k in range(1, 121):  # the control at step k sees the targets stamped before it
        stage.advance()
        seen = [position for at, position in targets.items() if at < k]
        if seen:
            twin.target[:] = seen[-1]
        stage.apply(twin.step(stage.x))
    np.testing.assert_allclose(runner.stage.x, stage.x, rtol=1e-12)
    assert runner.stage.u == pytest.approx(stage.u, rel=1e-12)


def test_a_clock_jump_far_ahead_is_sat_out_by_the_servo_not_stepped_through():
    """A year ahead under servo control (a simulator's /clock from 0 to a bag's epoch time):
    stepping the servo 3e10 times held the node for weeks. Past SERVO_CATCH_UP_STEPS the
    servo's last voltages are held over the jump, exactly, and it takes over again without a
    kick; a shorter catch-up still steps it exactly."""
    from piezo_ros.core.control import PidGains
    from piezo_ros.core.control.servo import Servo
    from piezo_ros.core.model.runner import SERVO_CATCH_UP_STEPS

    class Counted(Servo):
        steps = 0

        def step(self, x, dt_s=None):
            Counted.steps += 1
            assert Counted.steps < 3 * SERVO_CATCH_UP_STEPS, 'stepped through the jump'
            return super().step(x, dt_s)

    runner = make()
    runner.engage(Counted([PiezoStage().params[0]], PidGains(), np.array([-30.0]),
                          np.array([150.0]), 1e-3))
    runner.servo.target[:] = 25e-6
    runner.advance_to(T0 + 300 * P)  # settled at the target, stepped
    assert Counted.steps == 300 and runner.servo_jumps == 0
    held = PiezoStage(runner.stage.params, 1e-3, runner.stage.state)
    u_before = runner.stage.u.copy()
    year = 365 * 86400 * 1000  # steps
    runner.advance_to(T0 + (300 + year) * P + 400_000)
    assert runner.servo_jumps == 1 and Counted.steps == 301  # one step, after the jump
    assert runner.t_ns == T0 + (300 + year) * P
    held.advance(year)  # the stage's own closed form over the jump
    np.testing.assert_allclose(runner.stage.x, held.x, rtol=1e-12)
    assert abs(runner.stage.u[0] - u_before[0]) < 0.05  # taken over without a kick
    runner.servo.target[:] = 30e-6
    runner.advance_to(T0 + (300 + year + 300) * P)  # and it tracks on
    assert runner.stage.x[0] == pytest.approx(30e-6, rel=1e-3)
