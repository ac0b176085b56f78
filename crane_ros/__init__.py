"""crane_ros: software-in-the-loop simulator and controllers for a 6-DOF overhead crane.

The pure core (model, controllers, fuzzy system, disturbances, trajectories, bags, metrics)
never imports rclpy; the ROS 2 nodes live in :mod:`crane_ros.nodes`.
"""

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
import re

__all__ = ['__version__']


def _version() -> str:
    """The installed distribution's version (setup.py takes it from package.xml)."""
    try:
        return version('crane_ros')
    except PackageNotFoundError:  # a source tree on sys.path, not installed
        xml = Path(__file__).resolve().parent.parent / 'package.xml'
        found = re.search(r'<version>\s*([^<\s]+)\s*</version>',
                          xml.read_text()) if xml.is_file() else None
        return found.group(1) if found else '0+unknown'


__version__ = _version()
