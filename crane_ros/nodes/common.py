"""Shared ROS 2 plumbing of the crane_ros nodes, one module per concern (this one re-exports).

* :mod:`crane_ros.nodes.qos` -- contract QoS profiles;
* :mod:`crane_ros.nodes.polling` -- polled raw subscriptions (recorder, launcher monitor);
* :mod:`crane_ros.nodes.messages` -- stamps and JointState construction;
* :mod:`crane_ros.nodes.parameters` -- ``declare_dataclass``, ``use_sim_time``;
* :mod:`crane_ros.nodes.sched` -- opt-in ``SCHED_FIFO``;
* :mod:`crane_ros.nodes.spin` -- ``run_nodes`` / ``node_main`` (the spin loop);
* :mod:`crane_ros.nodes.local` -- local delivery between composed nodes;
* :mod:`crane_ros.cdr` -- the one CDR codec (pure; hot path and bag reader).

Everything node-specific lives in the node modules; everything ROS-free lives in the core.
"""

from __future__ import annotations

from crane_ros import names
from crane_ros.cdr import (
    decode_joint_state,
    decode_vector3_stamped,
    encode_clock,
    encode_float64_multi_array,
    encode_joint_state,
    encode_point_stamped,
    JointStateData,
    JointStateEncoder,
)
from crane_ros.nodes.messages import make_joint_state, ns_to_stamp, stamp_to_ns
from crane_ros.nodes.parameters import declare_dataclass, set_sim_time, use_sim_time
from crane_ros.nodes.polling import create_polled_subscription, take_all
from crane_ros.nodes.qos import (
    QOS_DEFAULT,
    QOS_LATCHED,
    QOS_PUBLISH_DEEP,
    QOS_SETPOINT,
    QOS_TARGET,
)
from crane_ros.nodes.sched import apply_sched_priority, SCHED_PRIORITY_ENV
from crane_ros.nodes.spin import node_main, run_nodes
from crane_ros.params import ParameterError

__all__ = [
    'QOS_DEFAULT',
    'QOS_LATCHED',
    'QOS_PUBLISH_DEEP',
    'QOS_SETPOINT',
    'QOS_TARGET',
    'SCHED_PRIORITY_ENV',
    'JointStateData',
    'JointStateEncoder',
    'ParameterError',
    'apply_sched_priority',
    'create_polled_subscription',
    'declare_dataclass',
    'decode_joint_state',
    'decode_vector3_stamped',
    'encode_clock',
    'encode_float64_multi_array',
    'encode_joint_state',
    'encode_point_stamped',
    'make_joint_state',
    'names',
    'node_main',
    'ns_to_stamp',
    'run_nodes',
    'set_sim_time',
    'stamp_to_ns',
    'take_all',
    'use_sim_time',
]
