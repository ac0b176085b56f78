"""``crane-sil evaluate``: a controller scored on a battery of cases beside the baselines.

:mod:`~crane_ros.evaluate.battery` (battery files, criteria, cases per controller),
:mod:`~crane_ros.evaluate.yardstick` (the time-optimal yardstick of a move),
:mod:`~crane_ros.evaluate.figures` (the figures of one case and the case function),
:mod:`~crane_ros.evaluate.scorecard` (verdicts, ``scorecard.md`` / ``.csv`` / ``.png``).
Pure: no rclpy (the graph engine runs ``crane-sil run`` in a subprocess). It may import
every package below it (the sweep's runner included); only the CLI imports it.
"""
