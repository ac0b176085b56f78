"""crane_ros: software-in-the-loop simulator and controllers for a 6-DOF overhead crane.

The pure core (model, controllers, fuzzy system, disturbances, trajectories, bags, metrics)
never imports rclpy; the ROS 2 nodes live in :mod:`crane_ros.nodes`.
"""

__all__ = ['__version__']

__version__ = '0.1.0'
