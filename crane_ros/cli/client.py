"""A short-lived rclpy client of a running graph (``crane-sil setpoint / status / reset``):
which graph (domain id, run info) and a node on its domain. rclpy is imported lazily."""

from __future__ import annotations

import argparse
from collections.abc import Callable
import os
from pathlib import Path
import time
from typing import Any

__all__ = ['Client', 'run_info', 'target_domain']


def target_domain(args: argparse.Namespace) -> tuple[int, dict[str, Any]]:
    """Domain id of the graph to talk to, and what is known about it."""
    import yaml

    from crane_ros.launcher.rundir import read_state, state_file

    if args.domain is not None:
        return args.domain, {}
    if args.run is not None:
        info_file = Path(args.run) / 'run_info.yaml'
        try:
            info = yaml.safe_load(info_file.read_text(encoding='utf-8'))
            return int(info['ros_domain_id']), {
                'run_dir': str(args.run), 'discovery_range': info.get('discovery_range')}
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise LookupError(f'cannot read the domain from {info_file}: {exc}') from None
    state = read_state()
    if state is None:
        raise LookupError(f'no running graph found: {state_file()} names none (it names the '
                          'latest "crane-sil up" or "run" while that runs); start one with '
                          '"crane-sil up", or give --domain ID / --run DIR')
    return int(state['domain_id']), state


def run_info(run_dir: str | None) -> dict[str, Any]:
    import yaml
    if not run_dir:
        return {}
    try:
        info = yaml.safe_load((Path(run_dir) / 'run_info.yaml').read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError):
        return {}
    return info if isinstance(info, dict) else {}


class Client:
    """A short-lived rclpy node on the graph's domain."""

    def __init__(self, domain_id: int, info: dict[str, Any], name: str):
        self.domain_id = domain_id
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = str(
            info.get('discovery_range') or 'LOCALHOST')
        self.name = name

    def __enter__(self) -> Client:
        import rclpy
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node(self.name, context=self.context)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        return self

    def spin_until(self, predicate: Callable[[], object], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def __exit__(self, *exc: object) -> None:
        try:
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)
