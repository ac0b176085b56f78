"""The live view: the graph's topics served to Foxglove over WebSocket while it runs (no rclpy).

:mod:`~crane_ros.live.config` (the node's parameters), :mod:`~crane_ros.live.feed` (decimation
and the bounded hand-off from the graph's threads), :mod:`~crane_ros.live.client_input` (what
a client may publish: setpoints, checked by the controller's rule) and
:mod:`~crane_ros.live.server` (the ``foxglove-sdk`` WebSocket server, channels with the bag's
schemas). The node ``crane_live`` (:mod:`crane_ros.nodes.live_node`) wires them to the graph.
It imports only ``contract``, ``parameters``, ``plant`` and ``bag`` (the bag's schemas).
"""
