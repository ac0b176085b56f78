"""The plant: the crane's dynamics, its integration step and the disturbances it feels.

What lives here (no rclpy, no ROS messages):

* :mod:`crane_ros.plant.model`: the 6-DOF model (parameters, M, C, G, forward dynamics, RK4,
  energy, validity faults), with its generated fast path :mod:`crane_ros.plant._model_generated`
  (``scripts/derive_model.py`` writes it from the symbolic derivation);
* :mod:`crane_ros.plant.simulator`: one plant step as the plant node runs it (zero-order hold
  of the command, stamped disturbance edges, the command watchdog, the fault latch, recorder
  pacing, the catch-up rule): :class:`~crane_ros.plant.simulator.PlantSim`;
* :mod:`crane_ros.plant.disturbance`: square force/torque pulses on trolley, bridge and drum;
* :mod:`crane_ros.plant.model_kernel`: the compiled kernels generated from the same derivation
  (:mod:`crane_ros.plant._model_kernel_generated`), compiled by :mod:`crane_ros.plant.jit`
  (numba, its disk cache, the fallback; ``CRANE_JIT=0``);
* :mod:`crane_ros.plant.workspace`: where a setpoint may put the crane (the one setpoint rule);
* :mod:`crane_ros.plant.fault_reset`: when a latched fault may be cleared.

It imports only :mod:`crane_ros.contract` and :mod:`crane_ros.parameters`; the controllers,
the bags, the nodes and the analysis import it, never the reverse.
"""
