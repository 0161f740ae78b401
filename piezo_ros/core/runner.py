"""Drive a PiezoStage from a clock: whole steps on a fixed grid, commands at their instants."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from piezo_ros.core.model import PiezoStage


@dataclass(frozen=True)
class Advance:
    """Outcome of one `advance_to`: steps taken, and whether the clock had gone backwards."""

    steps: int
    jumped_back: bool = False


class StageRunner:
    """Advances a stage on a grid of period_ns from an origin, in integer nanoseconds.

    A command stamped at time t takes effect at t exactly (the model steps to t by
    the exact hold of the voltage before it), so no sampling delay is added, a late
    tick is caught up exactly as if it had been on time, and physical time never
    drifts. Between commands the model advances in whole grid steps.
    """

    def __init__(self, stage: PiezoStage, period_ns: int) -> None:
        self.stage = stage
        self._period_ns = int(period_ns)
        self._t_ns: int | None = None
        self._origin_ns = 0
        self._pending: deque[tuple[int, float]] = deque()
        self.time_jumps_back = 0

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
        self._apply_due()

    def command(self, t_ns: int, u: float) -> None:
        """Queue a validated voltage received at t_ns (stamps are kept in order)."""
        if self._pending and t_ns < self._pending[-1][0]:
            t_ns = self._pending[-1][0]
        self._pending.append((int(t_ns), float(u)))

    @property
    def pending(self) -> int:
        """Number of commands received but not applied yet."""
        return len(self._pending)

    def clear(self) -> None:
        """Drop the commands not yet applied."""
        self._pending.clear()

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
            self._pending = deque((min(t, self._t_ns), u) for t, u in self._pending)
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

    def _run_to(self, t_ns: int) -> None:
        """Advance the model exactly to t_ns, applying each command due by then at its
        own instant."""
        while self._pending and self._pending[0][0] <= t_ns:
            at_ns, u = self._pending.popleft()
            self._move_to(at_ns)
            self.stage.apply(u)
        self._move_to(t_ns)

    def _move_to(self, t_ns: int) -> None:
        """Advance the model exactly to t_ns: in whole steps from grid point to grid point,
        by exact partial steps off the grid."""
        if t_ns <= self._t_ns:
            return
        period = self._period_ns
        off = (self._t_ns - self._origin_ns) % period
        if off:  # back onto the grid first
            to = min(t_ns, self._t_ns + period - off)
            self.stage.advance_by((to - self._t_ns) * 1e-9)
            self._t_ns = to
        whole = (t_ns - self._t_ns) // period
        if whole:
            self.stage.advance(whole)
            self._t_ns += whole * period
        if t_ns > self._t_ns:
            self.stage.advance_by((t_ns - self._t_ns) * 1e-9)
            self._t_ns = t_ns

    def _apply_due(self) -> None:
        while self._pending and self._pending[0][0] <= self._t_ns:
            self.stage.apply(self._pending.popleft()[1])
