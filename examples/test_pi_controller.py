"""A user's own controller node, tested against the virtual stage in lockstep.

Run with `pytest examples/`: the `sim` fixture comes with the piezo_ros package.
"""
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


class PiController(Node):  # any rclpy node class, created as usual
    """Volts from the position error: kp e + ki (integral of e), on the samples' stamps."""

    def __init__(self, target_m: float, kp: float = 4e6, ki: float = 3e8) -> None:
        super().__init__('my_controller')
        self.target_m, self.kp, self.ki = target_m, kp, ki
        self.integral, self.last_s = 0.0, None
        self.pub = self.create_publisher(Float64MultiArray, 'voltage_commands', 10)
        self.create_subscription(JointState, 'joint_states', self.on_state, 10)

    def on_state(self, msg: JointState) -> None:
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        error = self.target_m - msg.position[0]
        if self.last_s is not None:
            self.integral += error * (t - self.last_s)
        self.last_s = t
        self.pub.publish(Float64MultiArray(data=[self.kp * error + self.ki * self.integral]))


def test_tracks_a_20um_step_within_1_percent_after_50_ms(sim):
    sim.stage(rate_hz=1000.0)
    sim.add(PiController(target_m=20e-6))
    states = sim.collect('joint_states')
    sim.advance(0.05)
    x = states.joint_states().position[:, 0]
    assert abs(x[-1] - 20e-6) <= 0.01 * 20e-6, f'x = {x[-1] * 1e6:.3f} um after 50 ms'
