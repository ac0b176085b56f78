"""Names of the node-graph contract (docs/contract.md sections 3-4), free of rclpy."""

from __future__ import annotations

__all__ = [
    'ACTUATED_JOINTS',
    'ALL_TOPICS',
    'DEEP_PUBLISHER_DEPTH',
    'DEEP_PUBLISHER_TOPICS',
    'JOINT_ALIASES',
    'LATCHED_TOPICS',
    'LAYOUT_EFFORT_COMMAND',
    'LAYOUT_JOINT_STATES',
    'LAYOUT_REFERENCE',
    'LAYOUT_SWING_STATES',
    'RECORDER_PROGRESS_TYPE',
    'SWING_JOINTS',
    'TOPIC_CLOCK',
    'TOPIC_DIAGNOSTICS',
    'TOPIC_DISTURBANCE',
    'TOPIC_EFFORT_COMMAND',
    'TOPIC_FAULT',
    'TOPIC_JOINT_STATES',
    'TOPIC_LAMBDA1',
    'TOPIC_PAYLOAD',
    'TOPIC_RECORDER_PROGRESS',
    'TOPIC_REFERENCE',
    'TOPIC_RESET',
    'TOPIC_SCENE',
    'TOPIC_SETPOINT',
    'TOPIC_SURFACES',
    'TOPIC_SWING_STATES',
    'TOPIC_TARGET',
    'TOPIC_TYPES',
]

ACTUATED_JOINTS: tuple[str, str, str] = ('trolley_x', 'bridge_y', 'drum_psi')
SWING_JOINTS: tuple[str, str, str] = ('swing_x', 'swing_y', 'cable_delta')

#: CDR layouts ``(joint names, n_position, n_velocity, n_effort)`` of the JointState topics
#: as this package's nodes write them (``crane_ros.contract.cdr.JointStateEncoder``); their readers
#: parse this layout on a fast path (``crane_ros.contract.cdr.JointStateDecoder``).
LAYOUT_JOINT_STATES = (ACTUATED_JOINTS, 3, 3, 3)
LAYOUT_SWING_STATES = (SWING_JOINTS, 3, 3, 0)
LAYOUT_EFFORT_COMMAND = (ACTUATED_JOINTS, 0, 0, 3)
LAYOUT_REFERENCE = (ACTUATED_JOINTS, 3, 3, 0)

#: Short names accepted on the command line for the actuated joints.
JOINT_ALIASES: dict[str, str] = {
    'trolley': 'trolley_x', 'x': 'trolley_x', 'bridge': 'bridge_y', 'y': 'bridge_y',
    'drum': 'drum_psi', 'psi': 'drum_psi', 'hoist': 'drum_psi',
}

TOPIC_JOINT_STATES = '/crane/joint_states'
TOPIC_SWING_STATES = '/crane/swing_states'
TOPIC_PAYLOAD = '/crane/payload'
TOPIC_EFFORT_COMMAND = '/crane/effort_command'
TOPIC_SETPOINT = '/crane/setpoint'
TOPIC_REFERENCE = '/crane/reference'
TOPIC_LAMBDA1 = '/crane/lambda1'
TOPIC_DISTURBANCE = '/crane/disturbance'
TOPIC_SURFACES = '/crane/controller/surfaces'
TOPIC_FAULT = '/crane/fault'
TOPIC_CLOCK = '/clock'
#: The target the controller accepted (full x, y, psi; stamp = the setpoint it answers),
#: TRANSIENT_LOCAL depth 1; rejections go to :data:`TOPIC_FAULT` as ``setpoint_rejected``.
TOPIC_TARGET = '/crane/target'
#: Node health (``diagnostic_msgs/DiagnosticArray``, 5 Hz; crane_ros.contract.diagnostics),
#: published by the plant, the controller and the tuner; recorded like the ``/crane`` topics.
TOPIC_DIAGNOSTICS = '/diagnostics'
#: ``std_msgs/String`` (who asks, free text): clear latched faults where the state allows
#: (:mod:`crane_ros.plant.fault_reset`); answered on :data:`TOPIC_FAULT` as ``<node>: reset: ..``
#: or ``<node>: reset_refused: ..``. Not recorded (not in :data:`ALL_TOPICS`).
TOPIC_RESET = '/crane/reset'
#: 3D scene (rails, bridge, trolley, cable, payload), 30-50 Hz, from ``crane_scene``.
TOPIC_SCENE = '/crane/scene'

#: Lock-step back-pressure (docs/contract.md sections 4 and 8, docs/architecture.md): the recorder
#: publishes the stamp of the latest ``/crane/joint_states`` it has written (TRANSIENT_LOCAL
#: depth 1); the plant in lock-step never runs more than ``recorder_window`` ahead of it.
#: Not recorded (it is not in :data:`ALL_TOPICS`).
TOPIC_RECORDER_PROGRESS = '/crane/recorder/progress'
RECORDER_PROGRESS_TYPE = 'rosgraph_msgs/msg/Clock'

#: Latched topics (TRANSIENT_LOCAL, KEEP_LAST 1): a late subscriber gets the last message.
LATCHED_TOPICS: frozenset[str] = frozenset({TOPIC_SETPOINT, TOPIC_TARGET})

#: Contract topic -> ROS type name (``pkg/msg/Type``).
TOPIC_TYPES: dict[str, str] = {
    TOPIC_JOINT_STATES: 'sensor_msgs/msg/JointState',
    TOPIC_SWING_STATES: 'sensor_msgs/msg/JointState',
    TOPIC_PAYLOAD: 'geometry_msgs/msg/PointStamped',
    TOPIC_EFFORT_COMMAND: 'sensor_msgs/msg/JointState',
    TOPIC_SETPOINT: 'sensor_msgs/msg/JointState',
    TOPIC_REFERENCE: 'sensor_msgs/msg/JointState',
    TOPIC_LAMBDA1: 'geometry_msgs/msg/Vector3Stamped',
    TOPIC_DISTURBANCE: 'sensor_msgs/msg/JointState',
    TOPIC_SURFACES: 'std_msgs/msg/Float64MultiArray',
    TOPIC_FAULT: 'std_msgs/msg/String',
    TOPIC_CLOCK: 'rosgraph_msgs/msg/Clock',
    TOPIC_TARGET: 'sensor_msgs/msg/JointState',
    TOPIC_SCENE: 'visualization_msgs/msg/MarkerArray',
    TOPIC_DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
}

ALL_TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)

#: The 1 kHz topics. Their publishers keep 1000 samples of history (1 s) instead of the
#: contract's 10, so a subscriber stalled by CPU contention (the recorder above all) loses
#: nothing; subscribers and every other topic keep the contract's QoS (docs/architecture.md).
DEEP_PUBLISHER_TOPICS: frozenset[str] = frozenset({
    TOPIC_JOINT_STATES, TOPIC_SWING_STATES, TOPIC_PAYLOAD, TOPIC_CLOCK, TOPIC_EFFORT_COMMAND,
    TOPIC_REFERENCE, TOPIC_SURFACES, TOPIC_LAMBDA1,
})
#: History depth of the publishers of :data:`DEEP_PUBLISHER_TOPICS`.
DEEP_PUBLISHER_DEPTH = 1000
