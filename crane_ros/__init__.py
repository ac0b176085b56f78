"""crane_ros: software-in-the-loop simulator and controllers for a 6-DOF overhead crane.

The pure core (model, controllers, fuzzy system, disturbances, trajectories, bags, metrics)
never imports rclpy; the ROS 2 nodes live in :mod:`crane_ros.nodes`. Every module lives in a
package by concept, each package's ``__init__`` says what it holds and what it may import,
and imports go downward only (``docs/architecture.md``, bottom to top): ``contract``,
``parameters``; ``plant``; ``control``, ``bag``, ``metrics``; ``live``, ``analysis``;
``runconfig``; ``nodes``; ``launcher``; ``sweep``; ``evaluate``; ``cli``.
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
