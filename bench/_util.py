"""Small helpers shared by the benchmark scripts (timing tables, isolated ROS env).

The scripts run as ``python bench/<name>.py``: this folder is on ``sys.path`` by that, and
``crane_ros`` is the installed package.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import os
from pathlib import Path
import tempfile
import time
from types import ModuleType

import numpy as np

from crane_ros.devtools.loader import load_file

TEST_DIR = Path(__file__).resolve().parent.parent / 'test'


def load_test_helper(name: str) -> ModuleType:
    """Import the test helper ``test/<name>.py`` (e.g. ``bag_synth``) by its path
    (:func:`crane_ros.devtools.loader.load_file`: ``test/`` stays off ``sys.path``)."""
    return load_file(TEST_DIR / f'{name}.py', name)


def time_calls(fn: Callable[[], object], n: int = 3000, warmup: int = 200) -> np.ndarray:
    """Call ``fn`` ``n`` times; return per-call durations in microseconds."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    pc = time.perf_counter
    for i in range(n):
        t = pc()
        fn()
        out[i] = pc() - t
    return out * 1e6


def pct_row(name: str, us: np.ndarray) -> str:
    """A Markdown table row: name, p50, p99, max [us]."""
    return (f'| {name} | {np.percentile(us, 50):.1f} | {np.percentile(us, 99):.1f} '
            f'| {us.max():.1f} |')


def table(header: Sequence[str], rows: Sequence[str]) -> str:
    """Markdown table from a header and preformatted rows."""
    head = '| ' + ' | '.join(header) + ' |'
    sep = '|' + '---|' * len(header)
    return '\n'.join([head, sep, *rows])


def isolated_env(domain: int | None = None) -> dict[str, str]:
    """Environment for a benchmark graph: own domain, localhost, logs in a temp dir."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain if domain is not None else 100 + os.getpid() % 100)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(Path(tempfile.mkdtemp(prefix='crane_bench_')))
    return env
