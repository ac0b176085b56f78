"""The launcher's own ROS node: watches the graph and publishes the scenario's setpoints.

It takes no 1 kHz topic: the plant's own health status on ``/diagnostics``
(5 Hz, :mod:`crane_ros.contract.diagnostics`) gives steps, graph time, commands and late commands
(the plant's counters: a command is late when the plant stepped before it arrived), so a
launcher starved of CPU neither loses counts nor holds the plant's writers back. It also
subscribes to ``/crane/fault`` and publishes ``/crane/setpoint``. Graph time is the plant's
step count times 1 ms.

Setpoint feedback: the monitor keeps the controller's answers, ``/crane/target`` (accepted,
stamp = the setpoint it answers) and ``setpoint_rejected`` faults (:meth:`Monitor.answer`), and
the recorder's ``/crane/recorder/progress`` (:meth:`Monitor.recorder_caught_up`: the stop waits
for it, so the tail of a run is in the bag).

Start gate: the plant waits for ``min_subscribers`` subscriptions of ``/crane/joint_states``;
the launcher counts one more than the graph has and adds that last one
(:meth:`Monitor.open_gate`) only once it sees every node and the endpoints the run needs
(:meth:`Monitor.missing`), so nothing published at t = 0 (the first disturbance edge, the first
lambda1) is lost to a recorder or controller that has not matched its publisher yet. The gate
is the launcher's only subscription of ``/crane/joint_states``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from crane_ros.contract import names
from crane_ros.contract.cdr import stamp_from_cdr
from crane_ros.contract.diagnostics import parse_plant, PLANT_STATUS_NAME, PlantReport
from crane_ros.contract.faults import (
    Fault,
    parse_fault,
    RECOVERABLE,
    rejected_stamp,
    SETPOINT_REJECTED,
)
from crane_ros.nodes.messages import make_joint_state, stamp_to_ns
from crane_ros.nodes.qos import QOS_LATCHED, QOS_SETPOINT, QOS_TARGET

__all__ = [
    'RECOVERABLE',
    'SETPOINT_REJECTED',
    'Fault',
    'Monitor',
    'MonitorContext',
    'parse_fault',
    'rejected_stamp',
    'stamp_from_cdr',
]

class Monitor(Node):
    """Counters, latest state and faults of a running graph; setpoint publisher."""

    def __init__(self, *, lockstep: bool, context: rclpy.Context | None = None,
                 name: str = 'crane_sil') -> None:
        super().__init__(name, context=context)
        self.lockstep = lockstep
        self.t0_ns: int | None = 0 if lockstep else None
        self.faults: list[Fault] = []
        self.first_state_wall: float | None = None
        self.last_state_wall: float | None = None   # last report with a new step count
        self.plant: PlantReport | None = None        # the plant's latest status
        self._lock = threading.Lock()
        self._gate: Node | None = None
        self._gate_closed = False
        self.create_subscription(DiagnosticArray, names.TOPIC_DIAGNOSTICS,
                                 self._on_diagnostics, QoSProfile(depth=10))
        self.create_subscription(String, names.TOPIC_FAULT, self._on_fault,
                                 QoSProfile(depth=100))
        self.pub_setpoint = self.create_publisher(JointState, names.TOPIC_SETPOINT,
                                                  QOS_SETPOINT)
        # answers of the controller: stamp of the answered setpoint -> accepted full target
        self.targets: dict[int, tuple[float, ...]] = {}
        self.rejections: dict[int, str] = {}
        self.create_subscription(JointState, names.TOPIC_TARGET, self._on_target,
                                 QoSProfile(depth=10, durability=QOS_TARGET.durability))
        # the recorder's latest written state (TRANSIENT_LOCAL, rosgraph_msgs/Clock)
        self.recorder_progress_ns: int | None = None
        self.create_subscription(ClockMsg, names.TOPIC_RECORDER_PROGRESS, self._on_progress,
                                 QOS_LATCHED)

    @property
    def states(self) -> int:
        """States the plant published so far (its step count + state 0; 0 before the start)."""
        p = self.plant
        return p.steps + 1 if p is not None and p.started else 0

    @property
    def commands(self) -> int:
        """Commands the plant received so far."""
        return self.plant.commands if self.plant is not None else 0

    @property
    def late_commands(self) -> int:
        """Real time: the plant's late-command counter (0 in lock-step)."""
        return self.plant.late_commands if self.plant is not None else 0

    # ------------------------------------------------------------------ diagnostics
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == PLANT_STATUS_NAME:
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                self.on_plant_report(parse_plant(
                    level, st.message, {kv.key: kv.value for kv in st.values}))

    def on_plant_report(self, report: PlantReport) -> None:
        """Take one plant status (from ``/diagnostics``)."""
        old = self.plant
        if old is not None and report.steps < old.steps:
            return       # an older message, or another plant: counters never go back
        self.plant = report
        if not report.started:
            return
        now = time.monotonic()
        if self.t0_ns is None:
            self.t0_ns = report.t0_ns
        if self.first_state_wall is None:
            self.first_state_wall = now
        if old is None or not old.started or report.steps > old.steps:
            self.last_state_wall = now

    def _on_fault(self, msg: String) -> None:
        fault = parse_fault(msg.data, self.graph_time)
        with self._lock:
            self.faults.append(fault)
            stamp = fault.setpoint_stamp
            if stamp is not None:
                self.rejections[stamp] = fault.text

    def _on_target(self, msg: JointState) -> None:
        with self._lock:
            self.targets[stamp_to_ns(msg.header.stamp)] = tuple(msg.position)

    def _on_progress(self, msg: ClockMsg) -> None:
        stamp = stamp_to_ns(msg.clock)
        if self.recorder_progress_ns is None or stamp > self.recorder_progress_ns:
            self.recorder_progress_ns = stamp

    def answer(self, stamp: int) -> tuple[bool, str] | None:
        """The controller's answer to the setpoint stamped ``stamp``, None while there is none.

        ``(True, 'x, y, psi')`` for an accepted one (on ``/crane/target``), ``(False, reason)``
        for a rejected one.
        """
        with self._lock:
            if stamp in self.rejections:
                return False, self.rejections[stamp]
            if stamp in self.targets:
                return True, ', '.join(f'{v:.6g}' for v in self.targets[stamp])
        return None

    @property
    def last_stamp_ns(self) -> int | None:
        """Stamp of the latest state the plant reports (None before the start)."""
        p = self.plant
        if p is None or not p.started:
            return None
        return p.t0_ns + p.steps * 1_000_000

    def recorder_caught_up(self) -> bool:
        """True once the recorder reports the latest state this monitor has seen."""
        last, rec = self.last_stamp_ns, self.recorder_progress_ns
        return last is not None and rec is not None and rec >= last

    # ------------------------------------------------------------------ start gate
    def missing(self, expectations: Mapping[str, tuple[int, int]],
                node_names: Sequence[str]) -> list[str]:
        """What this node cannot see yet of the expected graph (empty: all discovered).

        ``expectations`` maps a topic to (minimum publishers, minimum subscriptions).
        """
        seen = set(self.get_node_names())
        out = [f'node {n}' for n in node_names if n not in seen]
        for topic, (pubs, subs) in expectations.items():
            if self.count_publishers(topic) < pubs:
                out.append(f'{pubs} publisher(s) of {topic}')
            if self.count_subscribers(topic) < subs:
                out.append(f'{subs} subscription(s) of {topic}')
        return out

    def open_gate(self) -> None:
        """Add the last /crane/joint_states subscription the plant waits for: it starts.

        The gate node is never spun: a best-effort subscription only has to exist.
        """
        if self._gate is None and not self._gate_closed:
            self._gate = rclpy.create_node(f'{self.get_name()}_gate', context=self.context)
            self._gate.create_subscription(
                JointState, names.TOPIC_JOINT_STATES, lambda _m: None,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
                raw=True)

    def close_gate(self) -> None:
        """Remove the gate subscription once the plant has started (it only counts before).

        It is a DDS subscription of ``/crane/joint_states`` in another process: while it
        exists, the plant writes every state to DDS although nobody reads it.
        """
        self._gate_closed = True
        if self._gate is not None:
            try:
                self._gate.destroy_node()
            except Exception:
                pass
            self._gate = None

    def destroy_node(self) -> None:
        self.close_gate()
        super().destroy_node()

    # ------------------------------------------------------------------ queries
    @property
    def started(self) -> bool:
        """True once the plant reports that it has started (published state 0)."""
        return self.plant is not None and self.plant.started

    @property
    def graph_time(self) -> float:
        """Seconds of graph time the plant reports (0 before the start)."""
        return self.plant.graph_time if self.started and self.plant is not None else 0.0

    def take_faults(self) -> list[Fault]:
        """Faults received since the last call."""
        with self._lock:
            out, self.faults = self.faults, []
        return out

    def publish_setpoint(self, t: float, targets: Mapping[str, float]) -> int:
        """Publish targets that apply from scenario time ``t`` [s] (stamped ``t0 + t``).

        Before the first state of a real-time graph the stamp is 0 (apply on arrival: the
        plant does not step before the start gate). Returns the stamp [ns].
        """
        base = self.t0_ns if self.t0_ns is not None else 0
        stamp = base + round(t * 1e9)
        self.pub_setpoint.publish(make_joint_state(stamp, list(targets), targets.values()))
        return stamp

    def setpoint_delivered(self) -> bool:
        """Every reader of ``/crane/setpoint`` (controller, recorder) has acknowledged the
        latest setpoint: the next may replace it in the depth-1 history without loss."""
        from rclpy.duration import Duration
        return bool(self.pub_setpoint.wait_for_all_acked(Duration(nanoseconds=2_000_000)))


class MonitorContext:
    """rclpy context + :class:`Monitor` spun in a background thread (``with`` block).

    The launcher handles SIGINT/SIGTERM itself, so rclpy installs no signal handlers.
    """

    def __init__(self, domain_id: int, lockstep: bool):
        self.domain_id = domain_id
        self.lockstep = lockstep
        self.context = rclpy.Context()
        self.node: Monitor | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def __enter__(self) -> Monitor:
        from rclpy.experimental import EventsExecutor
        rclpy.init(context=self.context, domain_id=self.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Monitor(lockstep=self.lockstep, context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='crane_sil_monitor',
                                        daemon=True)
        self._thread.start()
        return self.node

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:
            pass

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
        if self.node is not None:
            try:
                self.node.destroy_node()
            except Exception:
                pass
        rclpy.try_shutdown(context=self.context)
