"""pytest plugin: the virtual piezo stage and your own nodes in deterministic lockstep.

Installed with the package (entry point `pytest11`), or opted into explicitly with
`pytest_plugins = ['piezo_ros.testing']` in a conftest.py. The fixture `sim` gives each
test its own rclpy context on a DDS domain of its own (localhost discovery), a simulated
clock, and factories for the package's nodes; see `Sim`.

Importing this module imports no rclpy: that waits for a test that uses the fixture.
"""
from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture
def sim(tmp_path) -> Iterator:
    """A Sim for this test, torn down after it, whatever the test did."""
    from piezo_ros.testing.sim import Sim

    world = Sim(tmp_path)
    try:
        yield world
    finally:
        world.close()


def assert_tracks_model(states, applied, params, tolerance_percent: float,
                        where: str = '') -> float:
    """Assert that joint_states follow the offline model through the applied timeline.

    Args:
        states: A Collector of the stage's `joint_states` (or its `joint_states()`).
        applied: A Collector of the stage's `applied_commands`.
        params: The stage's StageParams, one per joint (or one for all).
        tolerance_percent: Largest error allowed, in % of each joint's range.
        where: Added to the failure message (where a recording of the run is, say).

    Returns:
        The largest error found, in % of range.
    """
    import numpy as np

    from piezo_ros.core.model.replay import replay
    from piezo_ros.core.model.runner import applied_timeline

    s = states.joint_states() if hasattr(states, 'joint_states') else states
    a = applied.joint_states() if hasattr(applied, 'joint_states') else applied
    stamps = np.round(s.t * 1e9).astype(np.int64)
    events = applied_timeline(np.round(a.t * 1e9).astype(np.int64), a.effort, a.position)
    joints = params if isinstance(params, (list, tuple)) else [params] * len(s.names)
    twin = replay(joints, events, stamps).displacement
    span = np.maximum(np.ptp(s.position, axis=0), 1e-300)
    worst = float(np.max(np.abs(s.position - twin) / span)) * 100.0
    assert worst <= tolerance_percent, (
        f'joint_states leave the offline model by {worst:.3g} % of range '
        f'(allowed {tolerance_percent:g} %)' + (f'; {where}' if where else ''))
    return worst


__all__ = ['assert_tracks_model', 'sim']
