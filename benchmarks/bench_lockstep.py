"""The pytest plugin's lockstep: simulated seconds per wall second for a 1 kHz stage and
a controller closing the loop over DDS, against the same nodes spun in wall time."""
from __future__ import annotations

import tempfile
import time

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from benchmarks.common import QUICK, write_table
from piezo_ros.nodes.controller import ControllerNode
from piezo_ros.nodes.stage import PiezoStageNode
from piezo_ros.testing.sim import Sim

SECONDS = 1.0 if QUICK else 3.0


def lockstep() -> tuple[float, float]:
    """(simulated s per wall s, wall us per step) of stage + controller in the sim."""
    with tempfile.TemporaryDirectory() as tmp:
        sim = Sim(tmp)
        try:
            sim.stage(rate_hz=1000.0)
            sim.controller()
            position = sim.node.create_publisher(Float64, 'position', 10)
            sim.advance(0.01)
            position.publish(Float64(data=20e-6))
            started = time.perf_counter()
            sim.advance(SECONDS)
            wall = time.perf_counter() - started
        finally:
            sim.close()
    return SECONDS / wall, 1e6 * wall / (SECONDS * 1000)


def wall_time() -> tuple[float, float]:
    """(CPU s per wall s, CPU us per step) of the same two nodes spun on wall time."""
    rclpy.init(domain_id=_free_domain())
    try:
        executor = EventsExecutor()
        nodes = [PiezoStageNode(parameter_overrides=[Parameter('rate_hz', value=1000.0)]),
                 ControllerNode()]
        for node in nodes:
            executor.add_node(node)
        own = rclpy.create_node('bench')
        executor.add_node(own)
        position = own.create_publisher(Float64, 'position', 10)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # discovery
            executor.spin_once(timeout_sec=0.01)
        position.publish(Float64(data=20e-6))
        cpu0, wall0 = time.process_time(), time.monotonic()
        while time.monotonic() < wall0 + SECONDS:
            executor.spin_once(timeout_sec=0.01)
        cpu = time.process_time() - cpu0
        for node in nodes + [own]:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
    finally:
        rclpy.try_shutdown()
    return cpu / SECONDS, 1e6 * cpu / (SECONDS * 1000)


def _free_domain() -> int:
    from piezo_ros.testing.domains import DomainLease
    lease = DomainLease.acquire()
    lease.release()
    return lease.domain_id


def main() -> None:
    runs = [lockstep() for _ in range(1 if QUICK else 3)]
    cpu_share, cpu_step = wall_time()
    speed = [r[0] for r in runs]
    step = [r[1] for r in runs]
    write_table('lockstep', 'Lockstep tests: a 1 kHz stage and piezo_controller in `sim`',
                ['run', 'simulated s per wall s', 'wall per step [us]', 'target'],
                [[f'lockstep, {len(runs)} run(s) of {SECONDS:g} s', f'{min(speed):.2f}-'
                  f'{max(speed):.2f}', f'{min(step):.0f}-{max(step):.0f}', '>= 2x real time'],
                 ['the same nodes spun in wall time (EventsExecutor)', '1 (by definition)',
                  f'{cpu_step:.0f} CPU ({100 * cpu_share:.0f} % of a core)', '']],
                'Each step: the sim sets both nodes\' clocks, then the stage\'s tick and '
                'joint_states, the controller\'s voltage_commands back, all through DDS in '
                'one process, the executor\'s queue run until it is empty. The wall-time row '
                'is the CPU the same work costs when the nodes are spun normally, timers and '
                'waits included.')


if __name__ == '__main__':
    main()
