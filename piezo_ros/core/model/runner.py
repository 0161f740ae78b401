"""Drive a PiezoStage from a clock: whole steps on a fixed grid, commands at their instants."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from piezo_ros.core.model.stage import Joints, PiezoStage

if TYPE_CHECKING:
    from piezo_ros.core.control.servo import TargetRamp

VOLTAGE, TARGET = 'voltage', 'target'
# the most servo steps one catch-up runs (10 s at 1 kHz, about a second of CPU): a clock that
# jumps further ahead (a simulator's /clock from 0 to a bag's epoch time) is sat out
SERVO_CATCH_UP_STEPS = 10_000


class Controller(Protocol):
    """What the runner needs of a servo (core.control.Servo is one)."""

    target: np.ndarray

    def engage(self, u: np.ndarray, x: np.ndarray) -> None:
        """Take over from voltages u at positions x without a jump."""

    def step(self, x: np.ndarray) -> np.ndarray:
        """The voltages for the next step, from the positions x now (a new array: the
        applied event keeps it)."""

    def step_ramped(self, x: np.ndarray, ramp: TargetRamp, t_ns: int) -> np.ndarray:
        """`step` with the targets (and their velocity) the ramp gives at t_ns."""


@dataclass(frozen=True)
class Advance:
    """Outcome of one `advance_to`: steps taken, and whether the clock had gone backwards."""

    steps: int
    jumped_back: bool = False


class Applied(NamedTuple):
    """What the model saw at an instant: the voltages of every joint from t_ns on, or (rest)
    the state set to rest at t_ns. The sequence of these is the exact input timeline (one
    per servo step: a tuple, cheaper to make than a frozen dataclass)."""

    t_ns: int
    voltage: np.ndarray
    rest: bool = False


def rest_marks(position: np.ndarray) -> np.ndarray:
    """Which applied_commands samples (rows of position, samples x joints) mark a return to
    rest: the stage sends a command with no positions (read back as NaN) and a return to
    rest with the state it set, zero."""
    return ~np.isnan(position[:, 0])


def applied_timeline(stamps_ns: np.ndarray, effort: np.ndarray,
                     position: np.ndarray) -> list[Applied]:
    """The exact input timeline from applied_commands as read back (stamps [ns], effort
    [V] and position per sample)."""
    rest = rest_marks(position)
    return [Applied(int(t), u, rest=bool(r))
            for t, u, r in zip(np.asarray(stamps_ns).tolist(), effort, rest)]


class StageRunner:
    """Advances a stage on a grid of period_ns from an origin, in integer nanoseconds.

    A command stamped at time t takes effect at t exactly (the model steps to t by
    the exact hold of the voltage before it), so no sampling delay is added, a late
    tick is caught up exactly as if it had been on time, and physical time never
    drifts. Between commands the model advances in whole grid steps. Every applied
    command, and every return to rest, is kept until `take_applied`. The state at a
    sample's instant is the one reached there, before what is stamped at that instant.
    """

    def __init__(self, stage: PiezoStage, period_ns: int) -> None:
        self.stage = stage
        self.servo: Controller | None = None
        self._period_ns = int(period_ns)
        self._servo_every = 1  # servo steps per period
        self._ramp: TargetRamp | None = None
        self.stage.configure(dt=self._period_ns * 1e-9)
        self._t_ns: int | None = None
        self._origin_ns = 0
        self._pending: deque[tuple[int, np.ndarray, np.ndarray | None]] = deque()
        self._applied: list[Applied] = []
        self.time_jumps_back = 0
        self.servo_jumps = 0  # catch-ups past SERVO_CATCH_UP_STEPS the servo sat out

    @property
    def t_ns(self) -> int | None:
        """Model time [ns], None before `start`."""
        return self._t_ns

    @property
    def period_ns(self) -> int:
        """Step length [ns]."""
        return self._period_ns

    def start(self, origin_ns: int) -> None:
        """Put the model at origin_ns and apply the commands stamped up to then."""
        self._t_ns = self._origin_ns = int(origin_ns)
        if self.stage.at_rest:
            self._applied.append(Applied(self._t_ns, self.stage.u.copy(), rest=True))
        self._apply_due()

    def command(self, t_ns: int, voltage: np.ndarray, joints: np.ndarray | None = None) -> None:
        """Queue validated voltages received at t_ns, for every joint or for those indexed by
        joints (the others keep theirs); stamps are kept in order."""
        self._queue(t_ns, (VOLTAGE, np.asarray(voltage, float), joints))

    def target(self, t_ns: int, position: np.ndarray, joints: np.ndarray | None = None) -> None:
        """Queue servo targets [m] received at t_ns (every joint, or those indexed by joints);
        the servo samples them at its steps."""
        self._queue(t_ns, (TARGET, np.asarray(position, float), joints))

    @property
    def servo_period_ns(self) -> int:
        """The servo's step [ns]: the period over servo_every."""
        return self._period_ns // self._servo_every

    def engage(self, servo: Controller | None, every: int = 1,
               ramp: TargetRamp | None = None) -> None:
        """Close the loop with servo from the model's time on (bumpless: it takes over the
        held voltages), stepping it every (period / every), or open it (None: the last
        voltages stay held). With ramp, the servo's targets between those given follow it.

        Raises:
            ValueError: If every does not divide the period into whole nanoseconds.
        """
        if every < 1 or self._period_ns % every:
            raise ValueError(f'a servo {every} times per period of {self._period_ns} ns: the '
                             'servo step must be a whole number of nanoseconds')
        if servo is not None:
            servo.engage(self.stage.u, self.stage.position)
        self.servo, self._servo_every, self._ramp = servo, every, ramp

    def _queue(self, t_ns: int, item: tuple) -> None:
        if self._pending and t_ns < self._pending[-1][0]:
            t_ns = self._pending[-1][0]
        self._pending.append((int(t_ns), *item))

    @property
    def pending(self) -> int:
        """Number of commands received but not applied yet."""
        return len(self._pending)

    def take_applied(self) -> list[Applied]:
        """The commands applied (and returns to rest) since the last call, in time order."""
        applied, self._applied = self._applied, []
        return applied

    def reset(self) -> None:
        """Back to rest at the model's time, dropping the commands not yet applied."""
        self._pending.clear()
        self.stage.reset()
        if self._t_ns is not None:
            self._applied.append(Applied(self._t_ns, self.stage.u.copy(), rest=True))

    def reconfigure(self, params: Joints, voltage_min: np.ndarray,
                    voltage_max: np.ndarray) -> None:
        """New parameters from the model's time on; a held voltage outside new limits is
        clamped there, as an applied command."""
        self.stage.configure(params=params)
        held = self.stage.u
        limited = np.minimum(np.maximum(held, voltage_min), voltage_max)
        if not np.array_equal(limited, held):
            self._apply(limited, None)

    def advance_to(self, now_ns: int) -> Advance:
        """Advance to the last grid point <= now_ns, applying each command due by then at
        its own instant.

        Time going backwards integrates nothing: the state is held and the grid
        restarts at now_ns.
        """
        if self._t_ns is None:
            self.start(now_ns)
            return Advance(0)
        if now_ns < self._t_ns:
            self.time_jumps_back += 1
            self._t_ns = self._origin_ns = int(now_ns)
            self._pending = deque((min(t, self._t_ns), *rest) for t, *rest in self._pending)
            self._apply_due()
            return Advance(0, jumped_back=True)
        period = self._period_ns
        end = now_ns - (now_ns - self._origin_ns) % period
        steps = (end - self._t_ns) // period
        self._run_to(end)
        return Advance(steps)

    def set_period(self, period_ns: int, now_ns: int) -> None:
        """Change the step length, first bringing the model exactly to now_ns."""
        self.advance_to(now_ns)
        if self._t_ns is not None and now_ns > self._t_ns:
            self._run_to(now_ns)
            self._origin_ns = int(now_ns)
        self._period_ns = int(period_ns)
        self.stage.configure(dt=self._period_ns * 1e-9)

    def _do(self, kind: str, values: np.ndarray, joints: np.ndarray | None) -> None:
        if kind == VOLTAGE:
            self._apply(values, joints)
        elif self.servo is not None:
            if self._ramp is not None:
                self._ramp.set(self._t_ns, values, joints, self.servo.target)
            if joints is None:
                self.servo.target[:] = values
            else:
                self.servo.target[joints] = values

    def _control(self) -> None:
        """At a grid point in servo mode: the servo's voltages for the next step (with a
        ramp: its targets now, and their velocity for the feedforward)."""
        x = self.stage.position
        u = self.servo.step(x) if self._ramp is None else \
            self.servo.step_ramped(x, self._ramp, self._t_ns)
        self.stage.apply(u)
        self._applied.append(Applied(self._t_ns, u))

    def _apply(self, voltage: np.ndarray, joints: np.ndarray | None) -> None:
        if joints is None:
            u = voltage
        else:
            u = self.stage.u.copy()
            u[joints] = voltage
        self.stage.apply(u)
        self._applied.append(Applied(self._t_ns, self.stage.u.copy()))

    def _run_to(self, t_ns: int) -> None:
        """Advance the model exactly to t_ns, applying each command stamped before then at
        its own instant; one stamped t_ns acts from there on, after the sample at t_ns (so
        a sample is never ambiguous, whether the command came before the tick or after)."""
        while self._pending and self._pending[0][0] < t_ns:
            at_ns, kind, values, joints = self._pending.popleft()
            if kind == TARGET:  # sampled at the servo's next step: no partial step to it
                at_ns -= (at_ns - self._origin_ns) % self._grid_ns()
            self._move_to(at_ns)
            self._do(kind, values, joints)
        self._move_to(t_ns)

    def _grid_ns(self) -> int:
        """The step of the grid the model moves on: the servo's while it runs."""
        return self._period_ns if self.servo is None else self.servo_period_ns

    def _move_to(self, t_ns: int) -> None:
        """Advance the model exactly to t_ns: in whole steps from grid point to grid point
        (the servo's, while it runs), by exact partial steps off the grid."""
        if t_ns <= self._t_ns:
            return
        period = self._grid_ns()
        off = (self._t_ns - self._origin_ns) % period
        if off:  # back onto the grid first
            to = min(t_ns, self._t_ns + period - off)
            self.stage.advance_by((to - self._t_ns) * 1e-9)
            self._t_ns = to
            if self.servo is not None and (to - self._origin_ns) % period == 0:
                self._control()
        whole = (t_ns - self._t_ns) // period
        if whole > SERVO_CATCH_UP_STEPS and self.servo is not None:
            # stepping the servo through it would hold the node for as many servo steps (a
            # year ahead: days): its last voltages held over the jump (exact), then it takes
            # over anew from where the stage is, without a kick
            self.servo_jumps += 1
            if period == self._period_ns:
                self.stage.advance(whole)
            else:
                self.stage.advance_by(whole * period * 1e-9)
            self._t_ns += whole * period
            self.servo.engage(self.stage.u, self.stage.position)
            self._control()
        elif whole and self.servo is not None:  # the servo acts at every step
            step_s = period * 1e-9
            for _ in range(whole):
                if period == self._period_ns:
                    self.stage.advance()
                else:
                    self.stage.advance_by(step_s)
                self._t_ns += period
                self._control()
        elif whole:
            self.stage.advance(whole)
            self._t_ns += whole * period
        if t_ns > self._t_ns:
            self.stage.advance_by((t_ns - self._t_ns) * 1e-9)
            self._t_ns = t_ns

    def _apply_due(self) -> None:
        while self._pending and self._pending[0][0] < self._t_ns:
            _, kind, values, joints = self._pending.popleft()
            self._do(kind, values, joints)
