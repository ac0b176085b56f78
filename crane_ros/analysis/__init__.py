"""A run made readable: reports, plots, the 3D scene, animation, acceptance figures (no rclpy).

:mod:`~crane_ros.analysis.report` is what ``crane-sil analyze``, ``compare`` and ``bag info``
print (and what the launcher runs after a run), :mod:`~crane_ros.analysis.plots` the PNG
figures, :mod:`~crane_ros.analysis.scene` the crane's 3D geometry as markers (drawn by the
``crane_scene`` node and by :mod:`~crane_ros.analysis.animate`, the GIF / MP4 of a run),
:mod:`~crane_ros.analysis.acceptance` the controller targets' figures on the pure closed loop.
The numbers themselves are :mod:`crane_ros.metrics` (arrays in, figures out), which stays a
package of its own: a user's script imports it without plots. It may import ``contract``,
``parameters``, ``plant``, ``control``, ``bag`` and ``metrics``; never the run configuration,
the nodes, the launcher or the tools above them.
"""
