"""The wire contract of the node graph (``docs/contract.md``), in code, free of rclpy.

What every process agrees on about the bytes between them: the names of topics, joints and
types (:mod:`~crane_ros.contract.names`), the one CDR codec (:mod:`~crane_ros.contract.cdr`),
the decoding and checking of incoming messages (:mod:`~crane_ros.contract.decode`), the run
token that says which publisher a node believes (:mod:`~crane_ros.contract.sources`), the
fault strings on ``/crane/fault`` (:mod:`~crane_ros.contract.faults`) and the ``/diagnostics``
statuses with their keys (:mod:`~crane_ros.contract.diagnostics`). The bottom layer: it
imports no other package of crane_ros; every other package may import it.
"""
