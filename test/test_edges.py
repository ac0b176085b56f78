"""The edges of a process (crane_ros/nodes/edges.py): local or DDS, and who steps the plant."""

from __future__ import annotations

import threading
import time

import pytest

from crane_ros.contract import names
from crane_ros.nodes.edges import StepThread, Wiring

ALL = ['plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder', 'scene']


@pytest.mark.parametrize('composed, key, topic, source', [
    (ALL, 'controller', names.TOPIC_JOINT_STATES, 'plant'),
    (ALL, 'controller', names.TOPIC_SWING_STATES, 'plant'),
    (ALL, 'plant', names.TOPIC_EFFORT_COMMAND, 'controller'),
    (ALL, 'plant', names.TOPIC_DISTURBANCE, 'disturbance'),
    (ALL, 'plant', names.TOPIC_RECORDER_PROGRESS, 'recorder'),
    (ALL, 'controller', names.TOPIC_LAMBDA1, 'fuzzy_tuner'),
    (ALL, 'fuzzy_tuner', names.TOPIC_JOINT_STATES, 'plant'),         # the plant first
    (['controller', 'fuzzy_tuner'], 'fuzzy_tuner', names.TOPIC_JOINT_STATES, 'controller'),
    (['controller', 'recorder'], 'controller', names.TOPIC_JOINT_STATES, None),   # SIL
    (['plant', 'recorder'], 'controller', names.TOPIC_JOINT_STATES, None),   # not here
    (['plant', 'controller'], 'plant', names.TOPIC_DISTURBANCE, None),
    (ALL, 'controller', names.TOPIC_SETPOINT, None),                 # always DDS
    (['plant'], 'plant', names.TOPIC_EFFORT_COMMAND, None),          # one node: no bus
])
def test_each_input_is_local_exactly_where_its_publisher_is_composed(composed, key, topic,
                                                                      source):
    edges = Wiring(composed).edges(key)
    assert edges.source(topic) == source
    assert edges.takes_locally(topic) == (source is not None)


@pytest.mark.parametrize('composed, expected', [
    (ALL, False),                               # the tuner takes the plant's states
    (['controller', 'fuzzy_tuner'], True),      # SIL: the states the controller answered
    (['controller', 'recorder'], False),
])
def test_the_controller_feeds_states_to_a_tuner_only_without_a_composed_plant(composed,
                                                                              expected):
    assert Wiring(composed).edges('controller').feeds(names.TOPIC_JOINT_STATES) == expected


def test_local_delivery_off_makes_every_edge_dds():
    wiring = Wiring(ALL, local_delivery=False)
    assert wiring.bus is None
    edges = wiring.edges('controller')
    assert not edges.takes_locally(names.TOPIC_JOINT_STATES)
    assert not edges.feeds(names.TOPIC_EFFORT_COMMAND)
    assert not edges.tap(names.TOPIC_EFFORT_COMMAND, lambda *a: None)
    assert edges.local_takers(names.TOPIC_JOINT_STATES) == 0


class _FakeNode:
    """What Edges calls on an rclpy node."""

    def __init__(self):
        self.subscribed: list[tuple[str, bool]] = []
        self.destroyed: list[object] = []
        self.timers: list[float] = []

    def create_subscription(self, msg_type, topic, callback, qos, raw=False):
        self.subscribed.append((topic, raw))
        return ('sub', topic)

    def destroy_subscription(self, sub):
        self.destroyed.append(sub)


def test_a_local_input_subscribes_the_bus_and_creates_no_dds_subscription():
    wiring = Wiring(['plant', 'controller'])
    node, seen = _FakeNode(), []
    inlet = wiring.edges('plant').subscribe(node, object, names.TOPIC_EFFORT_COMMAND, None,
                                            lambda data: None, local_callback=seen.append,
                                            raw=True)
    assert inlet.local and node.subscribed == []
    wiring.edges('controller').sender(names.TOPIC_EFFORT_COMMAND)((5, (1.0, 2.0, 3.0)))
    assert seen == [(5, (1.0, 2.0, 3.0))]
    inlet.close()
    wiring.edges('controller').sender(names.TOPIC_EFFORT_COMMAND)((6, (0.0, 0.0, 0.0)))
    assert seen == [(5, (1.0, 2.0, 3.0))]   # left the edge


def test_a_dds_input_is_a_subscription_and_its_sender_a_no_op():
    wiring = Wiring(['plant', 'recorder'])
    node = _FakeNode()
    inlet = wiring.edges('plant').subscribe(node, object, names.TOPIC_EFFORT_COMMAND, None,
                                            lambda data: None, local_callback=print, raw=True)
    assert not inlet.local and node.subscribed == [(names.TOPIC_EFFORT_COMMAND, True)]
    inlet.close()
    assert node.destroyed == [('sub', names.TOPIC_EFFORT_COMMAND)] and not inlet.local
    send = wiring.edges('controller').sender(names.TOPIC_EFFORT_COMMAND)
    send((1, (0.0, 0.0, 0.0)))   # nobody composed takes it: nothing happens
    assert wiring.bus is not None and wiring.bus.delivered == 0


class _Stepped:
    """A stepped node: starts at the third tick, then is due at once (behind wall time)."""

    def __init__(self, crash_at: int = -1):
        self.ticks = 0
        self.crash_at = crash_at
        self.errors: list[str] = []

    def on_tick(self):
        self.ticks += 1
        if self.ticks == self.crash_at:
            raise RuntimeError('boom')

    def next_deadline(self):
        return None if self.ticks < 3 else time.monotonic()

    def get_logger(self):
        return self

    def error(self, text):
        self.errors.append(text)


def _wait(cond, timeout=10.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(1e-3)
    return cond()


def test_the_step_thread_ticks_and_runs_the_work_between_steps_once_started():
    node = _Stepped()
    between: list[int] = []
    thread = StepThread(node, 1e-3, None, [lambda: between.append(node.ticks)])
    thread.start()
    try:
        assert _wait(lambda: len(between) >= 5)
    finally:
        thread.stop()
    assert min(between) >= 3        # none before the start
    n = node.ticks
    assert not thread._thread.is_alive() and node.ticks == n
    assert thread.exit_code is None


def test_a_crash_of_the_step_thread_sets_the_exit_code():
    node = _Stepped(crash_at=4)
    thread = StepThread(node, 1e-3, None, [])
    thread.start()
    assert _wait(lambda: thread.exit_code is not None)
    thread.stop()
    assert thread.exit_code == 1 and 'boom' in node.errors[0]


def test_executor_callbacks_wait_for_the_step():
    node = _Stepped()
    thread = StepThread(node, 1e-3, None, [])
    entered = threading.Event()
    with thread.lock.step:            # a step in progress
        t = threading.Thread(target=lambda: (thread.lock.__enter__(), entered.set(),
                                             thread.lock.__exit__()))
        t.start()
        assert _wait(lambda: thread.lock.waiting == 1)
        assert not entered.is_set()
    assert entered.wait(5.0)
    t.join()


@pytest.mark.parametrize('wall_clock', [True, False])
def test_real_time_steps_on_a_thread_lock_step_on_a_timer(wall_clock, monkeypatch):
    from crane_ros.nodes import edges as edges_mod
    timers: list[float] = []

    class _TimerNode(_Stepped, edges_mod.Node):   # isinstance check only
        def __init__(self):
            _Stepped.__init__(self)

        def create_timer(self, period, callback, clock=None):
            timers.append(period)
    wiring = Wiring(['plant', 'recorder'])
    wiring.edges('plant').step(_TimerNode(), 1e-3, wall_clock=wall_clock)
    assert (wiring.thread is not None) == wall_clock
    assert (wiring.step_lock is not None) == wall_clock
    assert timers == ([] if wall_clock else [1e-3])


@pytest.mark.parametrize('value, boost, expected', [
    ('10', 1, '11'), ('10', 0, '10'), ('99', 1, '99'), (' 5 ', 2, '7'),
    ('', 1, ''), ('0', 1, '0'), ('high', 1, 'high'),   # off or refused: unchanged
])
def test_the_plants_process_runs_its_boost_above_crane_sched_priority(value, boost, expected):
    from crane_ros.nodes.spin import process_priority
    assert process_priority(value, boost) == expected


def test_the_plant_asks_for_one_level_above_the_others():
    wiring = Wiring(['plant', 'controller'])
    wiring.edges('controller').sched_boost(0)
    wiring.edges('plant').sched_boost(1)
    assert wiring.boost == 1
