"""The start-up table's probe, as a process of its own so that its Fast DDS profile
(startup_probe.xml) is its alone: `python -m benchmarks.startup_probe heard TOPIC TYPE` or
`... matched TOPIC`. It prints `ready` once its endpoint exists, then the monotonic time
[s] at which it heard the first message on TOPIC (TYPE: joint_states or float64), or saw a
subscription to its Float64 publisher on TOPIC (a recorder); `timeout` and exit 1 after
30 s."""
from __future__ import annotations

import sys
import time

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

TIMEOUT_S = 30.0


def main(argv: list[str]) -> int:
    mode, topic = argv[0], argv[1]
    rclpy.init()
    node = Node('startup_probe')
    heard: list[float] = []
    if mode == 'heard':
        msg_type = JointState if argv[2] == 'joint_states' else Float64
        node.create_subscription(msg_type, topic, lambda _m: heard.append(time.monotonic()),
                                 10)
        ready = heard.__len__
    else:
        pub = node.create_publisher(Float64, topic, 10)
        ready = pub.get_subscription_count
    print('ready', flush=True)
    deadline = time.monotonic() + TIMEOUT_S
    while not ready():
        if time.monotonic() > deadline:
            print('timeout', flush=True)
            return 1
        rclpy.spin_once(node, timeout_sec=0.005)
    print(f'{heard[0] if heard else time.monotonic():.6f}', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
