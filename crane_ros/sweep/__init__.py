"""Parameter sweeps and Monte Carlo studies of scenarios (pure: no rclpy).

:mod:`~crane_ros.sweep.spec` parses a sweep spec and expands it into validated case
documents, :mod:`~crane_ros.sweep.engine` runs one case (pure closed loop or full graph) and
computes its figures, :mod:`~crane_ros.sweep.runner` runs the cases on a process pool or a Dask
cluster into a resumable ``results.csv``, :mod:`~crane_ros.sweep.report` writes the summary
and plots. CLI: ``crane-sil sweep`` (:mod:`crane_ros.cli.sweep`). It may import every
package below it (the launcher for full-graph cases included); evaluate and the CLI import it.
"""
