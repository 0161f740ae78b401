"""The node, topic and service names every tool uses (relative, so namespaces and remaps work)."""
from __future__ import annotations

STAGE_NODE = 'piezo_stage'
WAVEFORM_NODE = 'piezo_waveform'
RECORDER_NODE = 'piezo_recorder'
CONTROLLER_NODE = 'piezo_controller'
# set by the tools that start node processes (cli/processes.py): a node ends with that parent
PARENT_PID_ENV = 'PIEZO_PARENT_PID'

# stage inputs
VOLTAGE = 'voltage'                     # std_msgs/Float64 [V], every joint
VOLTAGE_COMMANDS = 'voltage_commands'   # std_msgs/Float64MultiArray [V], one per joint
JOINT_COMMANDS = 'joint_commands'       # sensor_msgs/JointState by name, effort [V]
POSITION = 'position'                   # std_msgs/Float64 [m], every joint, servo mode
# stage outputs
JOINT_STATES = 'joint_states'           # sensor_msgs/JointState each tick
APPLIED_COMMANDS = 'applied_commands'   # sensor_msgs/JointState on each applied command
DISPLACEMENT = 'displacement'           # std_msgs/Float64 [m], first joint
HYSTERESIS = 'hysteresis'               # std_msgs/Float64 [m], first joint
APPLIED_VOLTAGE = 'applied_voltage'     # std_msgs/Float64 [V], first joint
DIAGNOSTICS = 'diagnostics'
# waveform
WAVEFORM_DONE = 'waveform_done'

# services, private to their node ('~/stop' of the waveform is /<ns>/piezo_waveform/stop), so
# that two nodes never serve one name: the server creates private(NAME), a client calls
# service_of(NODE, NAME)
RESET = 'reset'                         # stage: back to rest
START = 'start'                         # waveform: play from t = 0
STOP = 'stop'                           # waveform: stop playing; recorder: close the bag


def private(service: str) -> str:
    """The name a node serves `service` under: its own namespace."""
    return f'~/{service}'


def service_of(node: str, service: str) -> str:
    """The relative name a client calls `service` of the node named `node` by."""
    return f'{node}/{service}'


# diagnostics keys other tools read (piezo_experiment waits on them): defined once here
SAMPLES = 'samples'                      # stage: joint_states samples published
APPLIED_PUBLISHED = 'applied_published'  # stage: applied_commands messages published
RECEIVED_SUFFIX = ' received'            # recorder: '<topic> received', messages taken
LAST_SEQUENCE_SUFFIX = ' last sequence number'  # recorder: '<topic> ...', of its writer
# recorder: '<topic> publishers', the writers its reader has matched (a publisher counts the
# reader as matched before the reader has matched it, and the reader drops what comes first)
PUBLISHERS_SUFFIX = ' publishers'
# the recorder's metadata record in a bag: per topic, what its writers sent and it never took
LOSSES_RECORD, LOSSES_KEY = 'piezo_recorder_losses', 'sent_but_never_received'


def received_key(topic: str) -> str:
    """The recorder's diagnostics key of the messages it took on topic."""
    return topic + RECEIVED_SUFFIX


def publishers_key(topic: str) -> str:
    """The recorder's diagnostics key of the publishers its reader of topic has matched."""
    return topic + PUBLISHERS_SUFFIX


def last_sequence_key(topic: str) -> str:
    """The recorder's diagnostics key of the last sequence number it took on topic."""
    return topic + LAST_SEQUENCE_SUFFIX
