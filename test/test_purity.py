"""Pure core, thin nodes: only the node layer (and the launcher's monitor node) loads rclpy.

The one place this rule is tested: every module of the package outside the node layer is
imported after only modules already found pure, and must leave ``rclpy`` unloaded.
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

#: Imports the modules one after the other in one interpreter and says, for each, whether
#: importing it brought rclpy in; it stops at the first that does (the ones after it cannot be
#: judged in this interpreter any more).
_CHECK = """
import importlib, json, sys
for name in json.loads(sys.argv[1]):
    try:
        importlib.import_module(name)
        verdict = "loads rclpy" if "rclpy" in sys.modules else "pure"
    except BaseException as exc:
        verdict = f"import failed: {exc!r}"
    print(json.dumps([name, verdict]), flush=True)
    if verdict == "loads rclpy":
        break
"""


def _in_ros_layer(name: str) -> bool:
    return any(name == r or name.startswith(r + '.') for r in ROS_LAYER)


def _pure_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(crane_ros.__path__, 'crane_ros.')]
    return sorted(n for n in names if not _in_ros_layer(n) or n in PURE_IN_ROS_LAYER)


PURE = _pure_modules()


@pytest.fixture(scope='module')
def verdicts() -> dict[str, str]:
    """Each module's verdict; a module is judged with only the pure modules before it loaded
    (a fresh interpreter goes on after one that loads rclpy)."""
    out: dict[str, str] = {}
    while len(out) < len(PURE):
        rest = [m for m in PURE if m not in out]
        run = subprocess.run([sys.executable, '-c', _CHECK, json.dumps(rest)],
                             capture_output=True, text=True, timeout=300)
        lines = [json.loads(line) for line in run.stdout.splitlines() if line.startswith('[')]
        assert lines, f'the check judged nothing: {run.stderr[-2000:]}'
        out.update(lines)
    return out


def test_the_walk_finds_the_core():
    assert {'crane_ros.analysis', 'crane_ros.plant.model', 'crane_ros.bag.reader'} <= set(PURE)
    assert 'crane_ros.nodes.plant_node' not in PURE


@pytest.mark.parametrize('module', PURE)
def test_the_core_module_imports_no_rclpy(module, verdicts):
    assert verdicts[module] == 'pure', f'{module}: {verdicts[module]}'


def test_the_node_layer_is_what_loads_rclpy():
    out = subprocess.run([sys.executable, '-c', 'import sys, crane_ros.nodes.spin; '
                          'print("rclpy" in sys.modules)'], capture_output=True, text=True)
    assert out.stdout.strip() == 'True', out.stderr[-2000:]
