"""Helpers of the repository's tests, benchmarks and scripts; nothing the simulator runs.

:mod:`~crane_ros.devtools.loader` imports a file that is not installed (``scripts/``, test
helpers) as a module by its path. It imports no other package of crane_ros.
"""
