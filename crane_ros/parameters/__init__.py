"""The vocabulary of the parameters: dataclass plumbing and the enumerated choices (no rclpy).

Every node's parameters are a frozen dataclass validated in ``__post_init__``;
:mod:`~crane_ros.parameters.fields` builds one from plain values (ROS parameters, YAML) and
holds the checks whose :class:`~crane_ros.parameters.fields.ParameterError` names the field;
:mod:`~crane_ros.parameters.choices` holds the enumerated values (time modes, controllers,
gain sets, trajectories) that every module and every ``choices=`` takes from here. The bottom
layer: it imports no other package of crane_ros. The run configuration those dataclasses make
up, loaded and checked once, is :mod:`crane_ros.runconfig`.
"""
