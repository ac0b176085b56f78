"""Network isolation and opt-in cross-host graphs, with two network namespaces on a veth pair.

The namespaces and addresses exist only inside this machine's sandbox and are removed after
the test. Needs root and iproute2 (``ip netns``); skipped otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

HERE = Path(__file__).parent


def _ip(*args: str) -> None:
    subprocess.run(['ip', *args], check=True, capture_output=True)


@pytest.fixture
def two_hosts():
    """Two namespaces ``a`` and ``b`` joined by a veth pair.

    Yields (ns_a, addr_a, ns_b, addr_b).
    """
    if os.geteuid() != 0 or shutil.which('ip') is None:
        pytest.skip('needs root and iproute2')
    tag = f'{os.getpid() % 10000}'
    ns_a, ns_b = f'crane{tag}a', f'crane{tag}b'
    net = 10 + os.getpid() % 200
    addr_a, addr_b = f'10.231.{net}.1', f'10.231.{net}.2'
    try:
        _ip('netns', 'add', ns_a)
        _ip('netns', 'add', ns_b)
        _ip('link', 'add', f'v{tag}a', 'type', 'veth', 'peer', 'name', f'v{tag}b')
        _ip('link', 'set', f'v{tag}a', 'netns', ns_a)
        _ip('link', 'set', f'v{tag}b', 'netns', ns_b)
        for ns, dev, addr in ((ns_a, f'v{tag}a', addr_a), (ns_b, f'v{tag}b', addr_b)):
            _ip('-n', ns, 'addr', 'add', f'{addr}/24', 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
    except subprocess.CalledProcessError as exc:
        for ns in (ns_a, ns_b):
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)
        pytest.skip(f'cannot create network namespaces here: {exc.stderr!r}')
    yield {'a': ns_a, 'b': ns_b, 'addr_a': addr_a, 'addr_b': addr_b, 'dev': f'v{tag}'}
    for ns in (ns_a, ns_b):
        subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)


def _env(rosenv: dict[str, str], discovery: str, peers: str | None = None) -> dict[str, str]:
    env = dict(rosenv)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery
    if peers:
        env['ROS_STATIC_PEERS'] = peers
    return env


def _in_ns(ns: str, *cmd: str) -> list[str]:
    return ['ip', 'netns', 'exec', ns, *cmd]


def _plant(ns: str, env: dict[str, str], procs, name: str, *params: str):
    cmd = _in_ns(ns, sys.executable, '-m', 'crane_ros.nodes.plant_node', '--ros-args',
                 '-p', 'initial_state:=[0.0,0.0,10.0,0.0,0.0,0.0]',
                 *[a for p in params for a in ('-p', p)])
    return procs.start(cmd, env, name)


def _probe(ns: str, env: dict[str, str], mode: str, arg: float, timeout: float = 90) -> dict:
    out = subprocess.run(_in_ns(ns, sys.executable, str(HERE / 'netprobe.py'), mode, str(arg)),
                         env=env, capture_output=True, text=True, timeout=timeout)
    m = re.search(r'count=(\d+) last_x=(\S+)', out.stdout)
    assert m, out.stdout + out.stderr
    return {'count': int(m.group(1)), 'last_x': float(m.group(2))}


@pytest.mark.parametrize('graph_discovery, expect_visible', [
    ('LOCALHOST', False),   # a node of the graph started by hand
    ('launcher', False),    # what crane-sil gives its processes: UDP on 127.0.0.1 (profile)
    ('SUBNET', True),       # control: the same set-up without the confinement is visible
])
def test_outside_node_sees_graph_only_when_opted_in(two_hosts, rosenv, procs, graph_discovery,
                                                    expect_visible, tmp_path):
    if graph_discovery == 'launcher':
        from crane_ros.launcher import graph
        env = graph.child_env(rosenv, int(rosenv['ROS_DOMAIN_ID']), tmp_path)
        assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT', env
    else:
        env = _env(rosenv, graph_discovery)
    _plant(two_hosts['a'], env, procs, 'plant', 'mode:=realtime')
    got = _probe(two_hosts['b'], _env(rosenv, 'SUBNET'), 'count', 6.0)
    assert (got['count'] > 100) is expect_visible, got
    if graph_discovery == 'launcher':
        # a ROS tool on the graph's own host (LOCALHOST, rmw's transports) sees it
        local = _probe(two_hosts['a'], _env(rosenv, 'LOCALHOST'), 'count', 6.0)
        assert local['count'] > 100, local


@pytest.mark.parametrize('multicast', [True, False])
def test_cross_host_closed_loop(two_hosts, rosenv, procs, multicast):
    """Plant in namespace a, controller in namespace b; lock-step loop closes across the veth."""
    peers_a = peers_b = None
    if not multicast:
        for ns, dev in ((two_hosts['a'], two_hosts['dev'] + 'a'),
                        (two_hosts['b'], two_hosts['dev'] + 'b')):
            _ip('-n', ns, 'link', 'set', dev, 'multicast', 'off')
        peers_a, peers_b = two_hosts['addr_b'], two_hosts['addr_a']
    _plant(two_hosts['a'], _env(rosenv, 'SUBNET', peers_a), procs, 'plant', 'mode:=lockstep')
    got = _probe(two_hosts['b'], _env(rosenv, 'SUBNET', peers_b), 'answer', 1500)
    assert got['count'] > 1500
    # The probe's 200 N trolley command moved the trolley: the loop really closed.
    assert got['last_x'] > 1e-3
