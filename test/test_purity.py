"""Pure core, thin nodes: only the node layer (and the launcher's monitor node) loads rclpy.

The one place this rule is tested: every module of the package outside the node layer is
imported on its own, in a fresh child of one interpreter, and must leave ``rclpy`` unloaded.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import pytest

import crane_ros

#: Modules that are ROS nodes (or start one) and may import rclpy at import time.
ROS_LAYER = ('crane_ros.nodes', 'crane_ros.launcher.monitor')
#: Modules inside the node layer that are pure all the same (the in-process message bus).
PURE_IN_ROS_LAYER = ('crane_ros.nodes.local',)

#: Run in one interpreter: third-party modules the core uses are loaded once, then each module
#: is imported in a forked child of its own, so a module is judged by its own imports only.
_CHECK = """
import importlib, json, os, sys
import numpy, yaml, mcap.reader, mcap.writer  # shared by most modules; none loads rclpy
assert "rclpy" not in sys.modules, "a third-party module loaded rclpy"
verdicts = {}
for name in json.loads(sys.argv[1]):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            importlib.import_module(name)
            msg = "loads rclpy" if "rclpy" in sys.modules else "pure"
        except BaseException as exc:
            msg = f"import failed: {exc!r}"
        os.write(w, msg.encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r) as f:
        verdicts[name] = f.read()
    os.waitpid(pid, 0)
print(json.dumps(verdicts))
"""


def _in_ros_layer(name: str) -> bool:
    return any(name == r or name.startswith(r + '.') for r in ROS_LAYER)


def _pure_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(crane_ros.__path__, 'crane_ros.')]
    return sorted(n for n in names if not _in_ros_layer(n) or n in PURE_IN_ROS_LAYER)


PURE = _pure_modules()


@pytest.fixture(scope='module')
def verdicts() -> dict[str, str]:
    out = subprocess.run([sys.executable, '-c', _CHECK, json.dumps(PURE)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout)


def test_the_walk_finds_the_core():
    assert {'crane_ros.analysis', 'crane_ros.model', 'crane_ros.bag.reader'} <= set(PURE)
    assert 'crane_ros.nodes.plant_node' not in PURE


@pytest.mark.parametrize('module', PURE)
def test_the_core_module_imports_no_rclpy(module, verdicts):
    assert verdicts[module] == 'pure', f'{module}: {verdicts[module]}'


def test_the_node_layer_is_what_loads_rclpy():
    out = subprocess.run([sys.executable, '-c', 'import sys, crane_ros.nodes.spin; '
                          'print("rclpy" in sys.modules)'], capture_output=True, text=True)
    assert out.stdout.strip() == 'True', out.stderr[-2000:]
