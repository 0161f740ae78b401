"""A recorder-backed test: the run is recorded into tmp_path, so a failing case leaves a
bag to open (pytest keeps the last three runs' tmp_path; the message says where)."""
from std_msgs.msg import Float64

from piezo_ros.testing import assert_tracks_model
from piezo_ros.core import StageParams


def test_the_stage_follows_its_model_through_a_voltage_ramp(sim, tmp_path):
    stage = sim.stage(rate_hz=1000.0, alpha=0.42)
    bag = sim.recorder(['joint_states', 'applied_commands', 'voltage'])
    states, applied = sim.collect('joint_states'), sim.collect('applied_commands')
    voltage = sim.node.create_publisher(Float64, 'voltage', 10)
    for i in range(200):  # a 0 -> 60 V ramp over 0.2 s, one command per step
        voltage.publish(Float64(data=0.3 * i))
        sim.advance(0.001)
    sim.close_recorders()
    assert_tracks_model(states, applied, StageParams(alpha=0.42), tolerance_percent=1e-9,
                        where=f'the run is in {bag.bag_path}')
    assert stage.get_parameter('alpha').value == 0.42
