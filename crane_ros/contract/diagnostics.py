"""Node health for ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``), free of rclpy.

The nodes publish their health at a low rate (``DIAGNOSTICS_PERIOD``, 5 Hz) as ROS tools
expect it (``rqt_robot_monitor``, Foxglove's diagnostics panel, ``ros2 topic echo``): one
``DiagnosticStatus`` per node with ``name`` ``'<node>: <what>'``, ``hardware_id``
``'crane_ros'``, a level (OK, WARN, ERROR), a one-line message and string key/values. This
module builds those statuses from plain numbers (:func:`plant_status`,
:func:`controller_status`, :func:`tuner_status`) and reads the plant's back
(:func:`parse_plant`), so the launcher's monitor takes no 1 kHz topic; the nodes only copy
a :class:`Status` into the message.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
import math

from crane_ros.contract import names

__all__ = [
    'DIAGNOSTICS_PERIOD',
    'ERROR',
    'HARDWARE_ID',
    'OK',
    'PLANT_STATUS_NAME',
    'STALE',
    'WARN',
    'PlantHealth',
    'PlantReport',
    'RateWindow',
    'Status',
    'WorstStatus',
    'controller_status',
    'decode_diagnostic_array',
    'disturbance_status',
    'foreign_key',
    'format_health',
    'live_status',
    'parse_plant',
    'plant_status',
    'recorder_status',
    'scene_status',
    'tuner_status',
    'worst_statuses',
]

#: ``diagnostic_msgs/DiagnosticStatus`` levels (the message's byte constants).
OK, WARN, ERROR, STALE = 0, 1, 2, 3
#: ``hardware_id`` of every status this package publishes.
HARDWARE_ID = 'crane_ros'
#: Publishing period of the health statuses [s wall] (5 Hz; the contract allows 1-10 Hz): the
#: launcher ends a run within one period of its duration.
DIAGNOSTICS_PERIOD = 0.2
#: ``name`` of the plant's status (the launcher's monitor selects it by this name).
PLANT_STATUS_NAME = 'crane_plant: simulation'

#: Real time: below this real-time factor (over the last window) the plant warns.
RTF_WARN = 0.9
#: Real time: above this share of late commands (over the whole run) the plant warns.
LATE_WARN = 0.01

# Keys of the plant's status (also read back by parse_plant).
K_MODE = 'mode'
K_STARTED = 'started'
K_STEPS = 'steps'
K_GRAPH_TIME = 'graph time [s]'
K_RATE = 'rate [steps/s]'
K_RTF = 'real-time factor'
K_COMMANDS = 'commands'
K_LATE = 'late commands'
K_REJECTED = 'rejected commands'
K_FOREIGN = 'foreign commands'
K_HOLDS = 'safe holds'
K_HOLDING = 'holding'
K_FAULT = 'fault'
K_RECORDER_WAITS = 'recorder waits'
K_LATE_DIST = 'late disturbances'
K_PERIOD_MAX = 'publish period max [ms]'
K_T0 = 'stamp of state 0 [ns]'


#: The token topics each node takes over DDS (its ``foreign <topic>`` keys, in this order).
CONTROLLER_SOURCES = (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_LAMBDA1)
TUNER_SOURCES = (names.TOPIC_JOINT_STATES, names.TOPIC_REFERENCE)
DISTURBANCE_SOURCES = (names.TOPIC_JOINT_STATES,)
SCENE_SOURCES = (names.TOPIC_JOINT_STATES, names.TOPIC_PAYLOAD)
RECORDER_SOURCES = (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_PAYLOAD,
                    names.TOPIC_EFFORT_COMMAND, names.TOPIC_REFERENCE, names.TOPIC_LAMBDA1)
LIVE_SOURCES = RECORDER_SOURCES


def foreign_key(topic: str) -> str:
    """The ``/diagnostics`` key of a node's count of messages on ``topic`` from another
    source than the run's (another run token in ``header.frame_id``): ``foreign <topic>``."""
    return f'foreign {topic}'


def _foreign_values(topics: tuple[str, ...], foreign: Mapping[str, int] | None
                    ) -> tuple[tuple[str, str], ...]:
    counts = foreign or {}
    return tuple((foreign_key(t), str(counts.get(t, 0))) for t in topics)


def _foreign_note(foreign: Mapping[str, int] | None) -> str:
    n = sum((foreign or {}).values())
    return f'; {n} foreign messages refused' if n else ''


@dataclass(frozen=True)
class Status:
    """One ``diagnostic_msgs/DiagnosticStatus``, as plain values.

    Attributes
    ----------
    level
        :data:`OK`, :data:`WARN`, :data:`ERROR` or :data:`STALE`.
    name
        ``'<node>: <what>'``.
    message
        One human-readable line.
    hardware_id
        :data:`HARDWARE_ID`.
    values
        ``(key, value)`` string pairs, in display order.
    """

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]

    def as_dict(self) -> dict[str, str]:
        """The key/values as a dict."""
        return dict(self.values)


@dataclass(frozen=True)
class PlantHealth:
    """The plant's counters at one moment (input of :func:`plant_status`).

    Attributes
    ----------
    mode
        ``'realtime'`` or ``'lockstep'``.
    started
        False while the plant waits at its start gate.
    steps
        Steps integrated so far (graph time = ``steps`` ms).
    rate
        Steps per second of wall time over the last window (:class:`RateWindow`).
    commands
        Commands accepted so far.
    late_commands
        Real time: steps taken with a command that did not answer the previous state.
    rejected_commands
        Commands refused (NaN, wrong names, malformed).
    foreign_commands
        Commands over DDS from another source than the bound one, never applied
        (:class:`crane_ros.contract.sources.SourceBinding`).
    holds
        Safe holds entered (command watchdog).
    holding
        True while the plant is in safe hold.
    fault
        The latched model fault, or None.
    recorder_waits
        Lock-step: times the plant waited for the recorder.
    late_disturbances
        Disturbance edges applied on arrival, after their stamp.
    period_max_ms
        Longest wall time between two published states so far [ms].
    waiting_for
        Before the start: what the plant waits for (one line), else ''.
    t0_ns
        ROS time of state 0 [ns] (real time: the wall clock at the start; lock-step: 0).
    """

    mode: str
    started: bool
    steps: int
    rate: float
    commands: int
    late_commands: int
    rejected_commands: int
    holds: int
    holding: bool
    fault: str | None
    recorder_waits: int
    late_disturbances: int
    period_max_ms: float
    waiting_for: str = ''
    t0_ns: int = 0
    foreign_commands: int = 0


@dataclass(frozen=True)
class PlantReport:
    """What the launcher reads back from the plant's status (:func:`parse_plant`)."""

    level: int
    message: str
    started: bool
    steps: int
    graph_time: float
    rate: float
    commands: int
    late_commands: int
    holds: int
    fault: str | None
    t0_ns: int


class RateWindow:
    """Steps per second of wall time over the last ``window`` seconds.

    ``add(now, steps)`` records a sample and returns the rate (NaN with one sample).
    """

    def __init__(self, window: float = 2.0):
        self.window = float(window)
        self._samples: deque[tuple[float, int]] = deque()

    def add(self, now: float, steps: int) -> float:
        """Record ``steps`` at wall time ``now`` [s]; the rate over the window [steps/s]."""
        self._samples.append((float(now), int(steps)))
        while len(self._samples) > 2 and now - self._samples[1][0] >= self.window:
            self._samples.popleft()
        t0, s0 = self._samples[0]
        if now <= t0:
            return math.nan
        return (steps - s0) / (now - t0)


def _num(value: float, digits: int = 3) -> str:
    return 'nan' if not math.isfinite(value) else f'{value:.{digits}f}'


def plant_status(h: PlantHealth) -> Status:
    """The plant's status: ERROR on a model fault, WARN in safe hold, behind real time or with
    more than 1 % late commands, else OK; key/values for tools and :func:`parse_plant`."""
    graph_time = h.steps * 1e-3
    rtf = h.rate * 1e-3 if math.isfinite(h.rate) else math.nan
    late_share = h.late_commands / h.steps if h.steps else 0.0
    realtime = h.mode == 'realtime'
    if h.fault:
        level, message = ERROR, f'model fault: {h.fault}; last valid state held'
    elif not h.started:
        level, message = OK, 'waiting at the start gate' + (
            f': {h.waiting_for}' if h.waiting_for else '')
    elif h.holding:
        level, message = WARN, 'safe hold: no command'
    elif realtime and math.isfinite(rtf) and rtf < RTF_WARN:
        level, message = WARN, f'behind real time: real-time factor {rtf:.2f}'
    elif realtime and late_share > LATE_WARN:
        level, message = WARN, f'late commands: {100 * late_share:.1f} % of the steps'
    else:
        level, message = OK, (f'running, real-time factor {rtf:.2f}' if realtime
                              else f'running, {h.rate:.0f} steps/s')
    values = (
        (K_MODE, h.mode),
        (K_STARTED, str(h.started).lower()),
        (K_STEPS, str(h.steps)),
        (K_GRAPH_TIME, f'{graph_time:.3f}'),
        (K_RATE, _num(h.rate, 1)),
        (K_RTF, _num(rtf)),
        (K_COMMANDS, str(h.commands)),
        (K_LATE, str(h.late_commands)),
        (K_REJECTED, str(h.rejected_commands)),
        (K_FOREIGN, str(h.foreign_commands)),
        (K_HOLDS, str(h.holds)),
        (K_HOLDING, str(h.holding).lower()),
        (K_FAULT, h.fault or ''),
        (K_RECORDER_WAITS, str(h.recorder_waits)),
        (K_LATE_DIST, str(h.late_disturbances)),
        (K_PERIOD_MAX, _num(h.period_max_ms, 2)),
        (K_T0, str(h.t0_ns)),
    )
    return Status(level, PLANT_STATUS_NAME, message, HARDWARE_ID, values)


def controller_status(*, commands: int, nominal_fallbacks: int, rejected_setpoints: int,
                      resyncs: int, fault: str | None, adaptive: bool,
                      skipped: int = 0, reanchors: int = 0, law: str = '',
                      law_figures: Mapping[str, float] | None = None,
                      foreign: Mapping[str, int] | None = None) -> Status:
    """The controller's status: ERROR after a control-law fault, WARN while the nominal
    lambda1 is in force on more than 1 % of the commands, else OK. ``skipped``: states
    never answered because a newer one was (a controller that fell behind answers the
    newest state, docs/contract.md section 8); ``reanchors``: gaps the plant held through
    (the law's integrals and observer re-initialised, the reference kept); ``law``: the
    law's name, ``law_figures``: its CPU time per step and its own ``diagnostics()``,
    appended as further keys; ``foreign``: messages refused per topic of
    :data:`CONTROLLER_SOURCES` (not from the run's plant or tuner)."""
    share = nominal_fallbacks / commands if commands else 0.0
    if fault:
        level, message = ERROR, f'commanding stopped: {fault}'
    elif adaptive and share > 0.01:
        level, message = WARN, f'nominal lambda1 on {100 * share:.1f} % of the commands'
    else:
        level, message = OK, f'{commands} commands'
    message += _foreign_note(foreign)
    values = (
        ('commands', str(commands)),
        ('nominal fallbacks', str(nominal_fallbacks)),
        ('rejected setpoints', str(rejected_setpoints)),
        ('restarts', str(resyncs)),
        ('re-anchors', str(reanchors)),
        ('skipped states', str(skipped)),
        ('fault', fault or ''),
        *_foreign_values(CONTROLLER_SOURCES, foreign),
        ('law', law),
        *((key, f'{value:.6g}') for key, value in (law_figures or {}).items()),
    )
    return Status(level, 'crane_controller: control', message, HARDWARE_ID, values)


def tuner_status(*, published: int, rejected: int, unmatched: int,
                 foreign: Mapping[str, int] | None = None) -> Status:
    """The fuzzy tuner's status: WARN once inputs were rejected, else OK; ``foreign``:
    messages refused per topic of :data:`TUNER_SOURCES`."""
    level = WARN if rejected else OK
    message = (f'{published} lambda1 published' if not rejected
               else f'{rejected} inputs rejected') + _foreign_note(foreign)
    values = (
        ('published', str(published)),
        ('rejected inputs', str(rejected)),
        ('unmatched', str(unmatched)),
        *_foreign_values(TUNER_SOURCES, foreign),
    )
    return Status(level, 'crane_fuzzy_tuner: lambda1', message, HARDWARE_ID, values)


def recorder_status(*, written: int, failed: bool,
                    foreign: Mapping[str, int] | None = None) -> Status:
    """The recorder's status: ERROR once the bag could not be written, WARN once foreign
    messages (not the run's, :data:`RECORDER_SOURCES`) were refused, else OK."""
    refused = sum((foreign or {}).values())
    if failed:
        level, message = ERROR, 'cannot write the bag'
    elif refused:
        level, message = WARN, f'{refused} foreign messages not recorded'
    else:
        level, message = OK, f'{written} messages recorded'
    values = (('messages', str(written)), *_foreign_values(RECORDER_SOURCES, foreign))
    return Status(level, 'crane_recorder: bag', message, HARDWARE_ID, values)


def scene_status(*, published: int, skipped: int,
                 foreign: Mapping[str, int] | None = None) -> Status:
    """The scene node's status: WARN once foreign states or payloads were refused."""
    refused = sum((foreign or {}).values())
    level = WARN if refused else OK
    values = (('published', str(published)), ('skipped', str(skipped)),
              *_foreign_values(SCENE_SOURCES, foreign))
    return Status(level, 'crane_scene: scene', f'{published} scenes' + _foreign_note(foreign),
                  HARDWARE_ID, values)


def live_status(*, served: int, foreign: Mapping[str, int] | None = None) -> Status:
    """The live view's status: WARN once foreign messages were kept from its clients."""
    refused = sum((foreign or {}).values())
    values = (('topics served', str(served)), *_foreign_values(LIVE_SOURCES, foreign))
    return Status(WARN if refused else OK, 'crane_live: view',
                  f'{served} topics served' + _foreign_note(foreign), HARDWARE_ID, values)


def disturbance_status(*, published: int, total: int,
                       foreign: Mapping[str, int] | None = None) -> Status:
    """The disturbance node's status: WARN once foreign states were refused."""
    refused = sum((foreign or {}).values())
    level = WARN if refused else OK
    values = (('edges published', str(published)), ('edges', str(total)),
              *_foreign_values(DISTURBANCE_SOURCES, foreign))
    return Status(level, 'crane_disturbance: pulses',
                  f'{published} of {total} edges' + _foreign_note(foreign), HARDWARE_ID, values)


def _int(values: Mapping[str, str], key: str) -> int:
    try:
        return int(values.get(key, '0'))
    except ValueError:
        return 0


def _float(values: Mapping[str, str], key: str) -> float:
    try:
        out = float(values.get(key, 'nan'))
    except ValueError:
        return math.nan
    return out


def parse_plant(level: int, message: str, values: Mapping[str, str]) -> PlantReport:
    """Read the plant's status back (missing or malformed values read as 0 / NaN)."""
    graph_time = _float(values, K_GRAPH_TIME)
    return PlantReport(
        level=int(level), message=message,
        started=values.get(K_STARTED, 'false') == 'true',
        steps=_int(values, K_STEPS),
        graph_time=graph_time if math.isfinite(graph_time) else 0.0,
        rate=_float(values, K_RATE),
        commands=_int(values, K_COMMANDS),
        late_commands=_int(values, K_LATE),
        holds=_int(values, K_HOLDS),
        fault=values.get(K_FAULT) or None,
        t0_ns=_int(values, K_T0))


# ----------------------------------------------------------------------------- recorded health

#: Names of the levels, as the summary prints them.
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


def decode_diagnostic_array(data: bytes) -> tuple[int, list[Status]]:
    """``(header stamp [ns], statuses)`` of a ``diagnostic_msgs/DiagnosticArray`` in CDR.

    Raises
    ------
    crane_ros.contract.cdr.CdrError
        For a payload that is not one.
    """
    from crane_ros.contract.cdr import CdrError, Cursor

    c = Cursor(data)
    stamp = c.stamp()
    c.string()                     # frame_id
    n = c.u32()
    if n > len(data):
        raise CdrError('DiagnosticArray: status count overruns the payload')
    out = []
    for _ in range(n):
        level = c.u8()
        name, message, hardware_id = c.string(), c.string(), c.string()
        k = c.u32()
        if k > len(data):
            raise CdrError('DiagnosticStatus: value count overruns the payload')
        values = tuple((c.string(), c.string()) for _ in range(k))
        out.append(Status(level, name, message, hardware_id, values))
    return stamp, out


@dataclass(frozen=True)
class WorstStatus:
    """The worst level one status name reached in a recording, and when first.

    Attributes
    ----------
    name
        The status's ``name`` (``'crane_plant: simulation'``).
    level
        The worst level seen (:data:`OK` ... :data:`STALE`; STALE ranks above ERROR).
    message
        The message of the first status at that level.
    t
        When that status was received, in seconds after the recording's first message.
    count
        Statuses of this name in the recording.
    last
        The message of the last one (how the node ended).
    """

    name: str
    level: int
    message: str
    t: float
    count: int
    last: str = ''


def worst_statuses(messages: Iterable[tuple[int, bytes]], t0_ns: int | None = None
                   ) -> tuple[list[WorstStatus], int]:
    """Per status name, the worst level seen with its first message and time.

    Parameters
    ----------
    messages
        ``(log time [ns], CDR bytes)`` of ``/diagnostics`` messages in log-time order.
    t0_ns
        Time origin of ``WorstStatus.t`` (default: the first message's log time).

    Returns
    -------
    ``(statuses sorted by name, messages that could not be decoded)``.
    """
    from crane_ros.contract.cdr import CdrError

    worst: dict[str, WorstStatus] = {}
    bad = 0
    for log_time, data in messages:
        if t0_ns is None:
            t0_ns = log_time
        try:
            _, statuses = decode_diagnostic_array(data)
        except CdrError:
            bad += 1
            continue
        for st in statuses:
            prev = worst.get(st.name)
            count = 1 if prev is None else prev.count + 1
            if prev is None or st.level > prev.level:
                worst[st.name] = WorstStatus(st.name, st.level, st.message,
                                             (log_time - t0_ns) * 1e-9, count, st.message)
            else:
                worst[st.name] = WorstStatus(prev.name, prev.level, prev.message, prev.t, count,
                                             st.message)
    return sorted(worst.values(), key=lambda w: w.name), bad


def format_health(statuses: Iterable[WorstStatus], bad: int = 0) -> str:
    """The Markdown table of :func:`worst_statuses` (``crane-sil analyze``)."""
    rows = ['| status | worst level | first at [s] | its message | reports | last message |',
            '|---|---|---:|---|---:|---|']
    for w in statuses:
        message = w.message.replace('|', '/') or '-'
        last = w.last.replace('|', '/') or '-'
        rows.append(f'| {w.name} | {LEVEL_NAMES.get(w.level, str(w.level))} | {w.t:.2f} | '
                    f'{message} | {w.count} | {last} |')
    if bad:
        rows.append(f'\n{bad} /diagnostics message(s) could not be decoded')
    return '\n'.join(rows)
