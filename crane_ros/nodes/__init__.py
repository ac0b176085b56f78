"""ROS 2 nodes of crane_ros: thin wrappers that convert messages and call the pure core.

The only package that imports rclpy (with :mod:`crane_ros.launcher.monitor`): one module per
node, one per ROS concern (QoS, polling, messages, parameters, scheduling, spinning), the
in-process bus of a composed graph (:mod:`~crane_ros.nodes.local`, pure). It may import every
package below it (``contract``, ``parameters``, ``plant``, ``control``, ``bag``, ``metrics``,
``live``, ``analysis``, ``runconfig``); the launcher imports it, never the reverse.
"""
