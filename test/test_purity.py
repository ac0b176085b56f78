"""Pure core, thin nodes: only the node layer (and the launcher's monitor node) loads rclpy."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import crane_ros

#: Modules that are ROS nodes (or start one) and may import rclpy at import time.
ROS_LAYER = ('crane_ros.nodes', 'crane_ros.launcher.monitor')


def _pure_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(crane_ros.__path__, 'crane_ros.')]
    return [n for n in names if not any(n == r or n.startswith(r + '.') for r in ROS_LAYER)]


def test_the_core_imports_no_rclpy():
    pure = _pure_modules()
    # the walk works
    assert 'crane_ros.analysis' in pure and 'crane_ros.control.closed_loop' in pure
    code = ('import importlib, sys\n'
            f'for m in {pure!r}:\n'
            '    importlib.import_module(m)\n'
            '    assert "rclpy" not in sys.modules, m\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_the_node_layer_is_what_loads_rclpy():
    out = subprocess.run([sys.executable, '-c', 'import sys, crane_ros.nodes.spin; '
                          'print("rclpy" in sys.modules)'], capture_output=True, text=True)
    assert out.stdout.strip() == 'True', out.stderr[-2000:]
