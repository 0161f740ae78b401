"""Validation of voltage commands, as an amplifier input stage would do it, for all joints."""
from __future__ import annotations

import enum
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_ros.core.model.params import joint_limits


class Verdict(enum.Enum):
    """What happened to a command."""

    ACCEPTED = 'accepted'
    CLAMPED = 'clamped'
    REJECTED = 'rejected'


@dataclass(frozen=True)
class Filtered:
    """A command after validation.

    Attributes:
        voltage: Voltages to apply [V] (None if rejected).
        joints: Indices of the joints they are for (None: every joint).
        verdict: Accepted, clamped or rejected (whole).
        reason: Why it was clamped or rejected ('' if accepted).
    """

    voltage: np.ndarray | None
    joints: np.ndarray | None
    verdict: Verdict
    reason: str = ''


class CommandFilter:
    """Rejects a command whole if any value is not finite, its length is wrong or it names an
    unknown joint; clamps the rest to [voltage_min, voltage_max] per joint; counts each case.
    """

    def __init__(self, joint_names: Sequence[str], voltage_min, voltage_max) -> None:
        self.joint_names = tuple(joint_names)
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self.set_limits(voltage_min, voltage_max)
        self.counts: Counter[str] = Counter()

    @property
    def rejected(self) -> int:
        """Commands rejected for any reason."""
        return sum(n for k, n in self.counts.items() if k != 'clamped')

    @property
    def clamped(self) -> int:
        """Commands applied with at least one value clamped."""
        return self.counts['clamped']

    def set_limits(self, voltage_min, voltage_max) -> None:
        """Change the limits (a number for every joint, or one per joint).

        Raises:
            ParameterError: If a joint's range is invalid.
        """
        low, high = joint_limits({'voltage_min': voltage_min, 'voltage_max': voltage_max},
                                 len(self.joint_names))
        self.voltage_min, self.voltage_max = np.array(low), np.array(high)

    def every_joint(self, value: float) -> Filtered:
        """One voltage for all joints."""
        return self._limit(np.full(len(self.joint_names), float(value)), None)

    def per_joint(self, values: Sequence[float]) -> Filtered:
        """One voltage per joint, in joint_names order."""
        u = np.asarray(values, dtype=float).reshape(-1)
        if u.size != len(self.joint_names):
            return self._reject('wrong_length', f'{u.size} values for the '
                                f'{len(self.joint_names)} joints {list(self.joint_names)}')
        return self._limit(u, None)

    def by_name(self, names: Sequence[str], values: Sequence[float]) -> Filtered:
        """Voltages for the named joints; the others keep theirs."""
        u = np.asarray(values, dtype=float).reshape(-1)
        if u.size != len(names):
            return self._reject('wrong_length', f'{len(names)} names but {u.size} values')
        unknown = [n for n in names if n not in self._index]
        if unknown:
            return self._reject('unknown_joint', f'unknown joint(s) {unknown}; the joints '
                                f'are {list(self.joint_names)}')
        joints = np.array([self._index[n] for n in names], dtype=int)
        if np.unique(joints).size != joints.size:
            return self._reject('duplicate_joint', f'a joint is named twice in {list(names)}')
        return self._limit(u, joints)

    def _limit(self, u: np.ndarray, joints: np.ndarray | None) -> Filtered:
        if not np.isfinite(u).all():  # methods, not np.all and np.array_equal: cheaper
            bad = [self.joint_names[i if joints is None else joints[i]]
                   for i in np.flatnonzero(~np.isfinite(u))]
            return self._reject('non_finite', f'non-finite voltage for joint(s) {bad}')
        low = self.voltage_min if joints is None else self.voltage_min[joints]
        high = self.voltage_max if joints is None else self.voltage_max[joints]
        clamped = np.minimum(np.maximum(u, low), high)
        if (clamped == u).all():
            return Filtered(u, joints, Verdict.ACCEPTED)
        self.counts['clamped'] += 1
        over = np.flatnonzero(clamped != u)
        names = [self.joint_names[i if joints is None else joints[i]] for i in over]
        return Filtered(clamped, joints, Verdict.CLAMPED,
                        f'clamped {u[over].tolist()} V to {clamped[over].tolist()} V '
                        f'for joint(s) {names}')

    def undecodable(self, topic: str) -> Filtered:
        """Bytes on topic that are no message of its type."""
        return self._reject('undecodable', f'bytes on {topic} that are no message of its type')

    def _reject(self, kind: str, reason: str) -> Filtered:
        self.counts[kind] += 1
        return Filtered(None, None, Verdict.REJECTED, reason)
