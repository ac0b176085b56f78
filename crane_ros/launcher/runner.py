"""Run a scenario: start the graph, drive it, watch it, stop it, report.

:func:`run` is what ``crane-sil run`` and ``crane-sil up`` call. The sequence:

1. run directory ``<out>/<scenario>-<controller>-<UTC time>/`` with ``params.yaml`` (one
   merged parameter file for every process), ``run_info.yaml``, ``logs/`` (one log per
   process, ROS logs in ``logs/ros``), the bag ``bag/``, and after the run ``metrics.md``
   and ``plots/``;
2. an isolated domain (a free ``ROS_DOMAIN_ID`` unless the user set one) with localhost
   discovery;
3. the processes of the layout, each in its own process group, and the launcher's monitor node;
4. the start gate: once the launcher sees the whole graph it publishes the scenario's t = 0
   setpoint on ``/crane/setpoint`` and lets the plant start when the controller answered it on
   ``/crane/target`` (so the bag holds every target, and a lock-step run applies it at t = 0
   exactly as the former ``initial_target`` parameter did);
5. until graph time reaches the duration (never, for ``up``): setpoints published a lead time
   ahead of their stamps, progress, watchdog on child exits, ``/crane/fault`` and stalls
   (``setpoint_rejected`` answers an operator and never ends a run; the scenario's own
   setpoint rejected does);
6. ordered shutdown: producers frozen until the recorder reports the last state the launcher
   saw (at most ``tail_timeout``), then within 5 s SIGINT, then SIGKILL, the recorder last;
   ``result.yaml`` gets the states seen and recorded (and the loss, if any);
7. the metrics table and the plot paths of the bag.

Exit codes: 0 success, 1 the run failed (a node died, a fault, no start, a stall),
2 refused input (scenario, options), 130 / 143 interrupted by SIGINT / SIGTERM.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import datetime as _dt
import logging
import os
from pathlib import Path
import re
import signal
import socket
import sys
import time
from typing import Any, TextIO

import yaml

from crane_ros import __version__, names, paths
from crane_ros.launcher import graph
from crane_ros.launcher.domain import acquire_domain, domain_port_in_use
from crane_ros.launcher.process import ChildExit, ProcessManager
from crane_ros.launcher.progress import Progress
from crane_ros.scenario import Scenario, scenario_to_dict, ScenarioError

__all__ = [
    'EXIT_FAILED',
    'EXIT_OK',
    'EXIT_SIGINT',
    'EXIT_SIGTERM',
    'EXIT_USAGE',
    'LaunchError',
    'RunOptions',
    'RunResult',
    'make_run_dir',
    'read_state',
    'run',
    'state_file',
]

_LOG = logging.getLogger('crane_ros.launcher')
#: How the launcher prints a message line for the user (progress-aware).
Say = Callable[[str], None]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


class LaunchError(RuntimeError):
    """The graph cannot be started (e.g. a required node is not installed)."""


@dataclass
class RunOptions:
    """What to run and how (the CLI fills it in)."""

    scenario: Scenario
    scenario_file: str | None = None
    out_dir: Path = Path('runs')
    record: bool = True
    layout: graph.Layout | None = None
    domain_id: int | None = None
    discovery_range: str = 'LOCALHOST'
    static_peers: str | None = None
    open_ended: bool = False          # crane-sil up: run until Ctrl-C
    keep_going: bool = False          # a fault / optional node exit is reported, run goes on
    max_recoverable: int = 20         # recoverable faults (command_timeout, stale_state) tolerated
    startup_timeout: float = 60.0     # [s wall] until the first state
    ready_timeout: float = 30.0       # [s wall] for discovery of the whole graph (then warn)
    settle_time: float = 0.3          # [s wall] after full discovery, before the plant starts
    stall_timeout: float = 10.0       # [s wall] without a new state once started
    stop_timeout: float = 5.0         # [s wall] for the whole ordered shutdown
    freeze_time: float = 0.5          # [s wall] producers SIGSTOPped so the recorder catches up
    tail_timeout: float = 5.0         # [s wall] at most frozen until the recorder has the tail
    tail_grace: float = 1.0           # [s wall] lock-step: then for the other topics' tails
    analyze: bool = True
    tty: bool | None = None
    progress_interval: float = 5.0
    argv: Sequence[str] = field(default_factory=lambda: list(sys.argv))
    write_state_file: bool = True
    stream: TextIO | None = None      # progress + messages (default stderr)
    out: TextIO | None = None         # results (default stdout)


@dataclass
class RunResult:
    """Outcome of :func:`run`."""

    exit_code: int
    run_dir: Path | None = None
    bag: Path | None = None
    domain_id: int | None = None
    reason: str = ''
    graph_time: float = 0.0
    states: int = 0
    late_commands: int = 0
    recoverable_faults: int = 0
    rejected_setpoints: int = 0       # setpoint_rejected answers (not counted as faults)
    last_stamp_ns: int | None = None  # the latest state the launcher saw
    recorder_stamp_ns: int | None = None   # the latest state the recorder reported written
    states_recorded: int | None = None     # /crane/joint_states in the bag's metadata.yaml
    pids: list[int] = field(default_factory=list)
    exits: list[ChildExit] = field(default_factory=list)
    metrics: str = ''
    plots: list[Path] = field(default_factory=list)


def _utc_stamp() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime('%Y%m%dT%H%M%SZ')


def make_run_dir(out_dir: Path, name: str) -> Path:
    """Create ``<out_dir>/<name>-<UTC time>[-N]/`` (never reuses an existing directory)."""
    out_dir = Path(out_dir).expanduser().resolve()   # children run with cwd = the run dir
    out_dir.mkdir(parents=True, exist_ok=True)
    base = f'{name}-{_utc_stamp()}'
    for i in range(1000):
        cand = out_dir / (base if i == 0 else f'{base}-{i}')
        try:
            cand.mkdir()
            return cand
        except FileExistsError:
            continue
    raise RuntimeError(f'cannot create a run directory under {out_dir}')


def state_file() -> Path:
    """``$XDG_CACHE_HOME/crane_ros/current.yaml``: the latest running graph (for setpoint)."""
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return base / 'crane_ros' / 'current.yaml'


def read_state(path: Path | None = None) -> dict[str, Any] | None:
    """The state of the latest running graph, or None if there is none (or it is gone)."""
    path = path or state_file()
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError):
        return None
    if not isinstance(data, dict) or 'domain_id' not in data:
        return None
    pid = data.get('pid')
    if isinstance(pid, int):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return None
        except PermissionError:
            pass
    return data


def _write_state(info: dict[str, Any]) -> Path | None:
    path = state_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(yaml.safe_dump(info, sort_keys=False), encoding='utf-8')
        tmp.replace(path)
        return path
    except OSError as exc:
        _LOG.warning('cannot write the state file %s: %s', path, exc)
        return None


def _remove_state(path: Path | None) -> None:
    if path is None:
        return
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
        if isinstance(data, dict) and data.get('pid') == os.getpid():
            path.unlink()
    except (OSError, yaml.YAMLError):
        pass


class _Signals:
    """Turns SIGINT/SIGTERM into a flag while installed (restored on exit)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._saved: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._saved[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        if self.received is None:
            self.received = signum

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)


def _nodes_for(sc: Scenario, record: bool) -> set[str]:
    """The node keys a scenario needs."""
    wanted = {'plant', 'controller'}
    if sc.controller.type == 'afbhsmc':
        wanted.add('fuzzy_tuner')
    if not sc.disturbance.empty:
        wanted.add('disturbance')
    if record:
        wanted.update(('recorder', 'scene'))   # the scene is for the bag (Foxglove's 3D panel)
    return wanted


def _plan_nodes(sc: Scenario, record: bool, say: Say) -> tuple[set[str], Scenario]:
    wanted = _nodes_for(sc, record)
    have = graph.available_nodes()
    missing_required = sorted({'plant', 'controller'} - have)
    if missing_required:
        raise LaunchError('node(s) not installed: ' + ', '.join(
            graph.node_name(k) for k in missing_required))
    for key in sorted(wanted - have):
        wanted.discard(key)
        if key == 'fuzzy_tuner':
            say('warning: crane_fuzzy_tuner is not installed: running bhsmc instead of afbhsmc')
            sc = sc.with_overrides(controller_type='bhsmc')
        elif key == 'disturbance':
            say('warning: crane_disturbance is not installed: the run has no disturbance')
        elif key == 'scene':
            say('warning: crane_scene is not installed: the bag has no 3D scene')
        else:
            say('warning: crane_recorder is not installed: nothing is recorded')
    return wanted, sc


def _layout(options: RunOptions, wanted: set[str]) -> graph.Layout:
    base = options.layout or graph.default_layout()
    layout = graph.filter_layout(base, wanted)
    placed = {k for g in layout for k in g}
    extra = tuple((k,) for k in graph.NODE_KEYS if k in wanted and k not in placed)
    return layout + extra


def run(options: RunOptions) -> RunResult:
    """Run a scenario (or an open-ended graph); see the module docstring."""
    stream = options.stream or sys.stderr
    out = options.out or sys.stdout

    def say(text: str) -> None:
        stream.write(text + '\n')
        stream.flush()

    with _Signals() as sigs:
        try:
            return _run(options, sigs, say, stream, out)
        except ScenarioError as exc:
            say(f'error: {exc}')
            return RunResult(EXIT_USAGE, reason=str(exc))
        except LaunchError as exc:
            say(f'error: {exc}')
            return RunResult(EXIT_FAILED, reason=str(exc))
        except Exception as exc:
            import traceback
            say(traceback.format_exc().rstrip())
            say(f'error: the launcher failed: {exc!r} (the graph was stopped)')
            return RunResult(EXIT_FAILED, reason=repr(exc))


def _run(options: RunOptions, sigs: _Signals, say: Say, stream: TextIO, out: TextIO) -> RunResult:
    sc = options.scenario
    shipped = graph.load_param_files(
        graph.shipped_param_files(paths.config_dir(), sc.controller.gain_set))
    graph.check_overrides(sc, shipped, options.scenario_file)
    draft = graph.build_params(sc, shipped, min_subscribers=0)
    graph.check_node_parameters(sc, draft, [graph.node_name(k) for k in _nodes_for(sc, True)],
                                options.scenario_file)
    graph.check_workspace(sc, draft, options.scenario_file)
    wanted, sc = _plan_nodes(sc, options.record, say)
    layout = _layout(options, wanted)

    requested = options.domain_id
    if requested is None and os.environ.get('ROS_DOMAIN_ID', '').strip():
        try:
            requested = int(os.environ['ROS_DOMAIN_ID'])
        except ValueError:
            raise LaunchError(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']!r} is not an "
                              'integer') from None
    try:
        lock = acquire_domain(requested)
    except (ValueError, RuntimeError) as exc:
        raise LaunchError(str(exc)) from None
    if requested is not None and domain_port_in_use(requested):
        say(f'warning: ROS_DOMAIN_ID {requested} already has DDS participants on this host: '
            'another graph there would mix with this run (unset ROS_DOMAIN_ID for a free one)')
    state_path = None
    try:
        run_dir = make_run_dir(options.out_dir, f'{sc.name}-{sc.controller.type}')
        logs = run_dir / 'logs'
        (logs / 'ros').mkdir(parents=True)
        bag = run_dir / 'bag' if 'recorder' in wanted else None
        result = RunResult(EXIT_FAILED, run_dir=run_dir, bag=bag, domain_id=lock.domain_id)
        # + the monitor's start gate (see monitor.py; the monitor reads /diagnostics, not
        # the 1 kHz topics)
        min_subs = 1 + sum(graph.JOINT_STATE_SUBSCRIPTIONS[k] for k in wanted)
        params = graph.build_params(sc, shipped, min_subscribers=min_subs, bag_path=bag,
                                    run_info_file=run_dir / 'run_info.yaml')
        if sc.mode == 'lockstep' and not options.open_ended:
            # the plant takes no step after the run's last state: nothing is produced that
            # the bag could miss, and the writers stay alive to repair what the recorder lags
            params['crane_plant']['ros__parameters']['lockstep_end'] = float(sc.duration)
        graph.prune_recorded_topics(params, wanted)
        params_file = graph.write_params(params, run_dir / 'params.yaml')
        specs = graph.process_specs(layout, params_file)
        info = {
            'scenario': scenario_to_dict(sc),
            'scenario_file': options.scenario_file,
            'seed': sc.seed,
            'mode': sc.mode,
            'crane_ros_version': __version__,
            'command_line': list(options.argv),
            'started_utc': _dt.datetime.now(_dt.timezone.utc).isoformat(),
            'host': socket.gethostname(),
            'ros_domain_id': lock.domain_id,
            'discovery_range': options.discovery_range,
            'layout': graph.format_layout(layout),
            'processes': {s.name: list(s.argv) for s in specs},
            'parameters': params,
        }
        (run_dir / 'run_info.yaml').write_text(graph.dump_yaml(info), encoding='utf-8')
        say(f'crane-sil: {sc.name} ({sc.mode}, {sc.controller.type}/{sc.controller.gain_set}, '
            f'{"until Ctrl-C" if options.open_ended else f"{sc.duration:g} s"}) in {run_dir}')
        say(f'crane-sil: ROS_DOMAIN_ID={lock.domain_id} '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={options.discovery_range}; processes: '
            + '; '.join(s.label for s in specs))
        env = graph.child_env(os.environ, lock.domain_id, logs / 'ros',
                              discovery_range=options.discovery_range,
                              static_peers=options.static_peers,
                              asynchronous=sc.mode == 'realtime')
        # The monitor (this process) joins the same domain with the same discovery settings.
        for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'ROS_STATIC_PEERS'):
            if key in env:
                os.environ[key] = env[key]
            else:
                os.environ.pop(key, None)
        os.environ['ROS_DOMAIN_ID'] = str(lock.domain_id)
        if options.write_state_file:
            state_path = _write_state({
                'domain_id': lock.domain_id, 'pid': os.getpid(), 'run_dir': str(run_dir),
                'scenario': sc.name, 'mode': sc.mode,
                'discovery_range': options.discovery_range,
                'started_utc': info['started_utc']})
        manager = ProcessManager(env, logs, cwd=run_dir)
        try:
            # Start order: recorder first, so it is subscribed early; the plant waits anyway.
            for spec in sorted(specs, key=lambda s: -s.stop_order):
                manager.start(spec)
            result.pids = manager.pids
            expect = _expectations(wanted, params, layout)
            _supervise(options, sc, manager, sigs, result, say, stream, expect)
        finally:
            # No-op after a normal end (_supervise stopped the graph); after an error: stop.
            result.exits.extend(manager.stop(options.stop_timeout, freeze=options.freeze_time))
            _report_stop(result.exits, result, say)
        published = _plant_published(logs)
        if published is not None:
            # the plant's own count, printed when it closed: exact, where the monitor's last
            # /diagnostics report (5 Hz) may be up to 0.2 s old in real time
            result.states = published
        if bag is not None and (bag / 'metadata.yaml').is_file():
            result.states_recorded = _recorded_states(bag)
        if bag is not None and not (bag / 'metadata.yaml').is_file():
            if result.exit_code == EXIT_OK:
                result.exit_code = EXIT_FAILED
                result.reason = f'the recorder did not finalise {bag} (see {logs})'
                say(f'error: {result.reason}')
            if any(bag.glob('*.mcap')):
                say(f'crane-sil: the bag was not finalised; recover it with: '
                    f'crane-sil bag reindex {bag}')
    finally:
        _remove_state(state_path)
        lock.release()
    _finish(options, result, say, out)
    return result


_PLANT_COUNTERS = re.compile(r'^\[crane_plant\] steps=\d+ published=(\d+)', re.MULTILINE)


def _plant_published(log_dir: Path) -> int | None:
    """States the plant published, from the counters it logs on close (None: not found)."""
    found = None
    for log in sorted(log_dir.glob('*.log')):
        try:
            text = log.read_text(encoding='utf-8', errors='replace')
        except OSError:
            continue
        for m in _PLANT_COUNTERS.finditer(text):
            found = int(m.group(1))
    return found


def _recorded_states(bag: Path) -> int | None:
    """``/crane/joint_states`` messages in the bag's metadata.yaml (None: not readable)."""
    from crane_ros.bag.metadata import BagFormatError, read_metadata
    try:
        info = read_metadata(bag)
    except BagFormatError:
        return None
    for t in info.get('topics_with_message_count') or []:
        if t['topic_metadata']['name'] == names.TOPIC_JOINT_STATES:
            return int(t['message_count'])
    return None


_HINT = re.compile(r'\[(ERROR|FATAL)\]|^error:|Error:|Exception|refused|fault', re.IGNORECASE)


def _describe(ex: ChildExit) -> str:
    """``'<nodes> (process <name>), pid N, <how it ended>[: <last error line of its log>]'``."""
    text = f'{ex.spec.label}, pid {ex.pid}, {ex.description}'
    if ex.returncode > 0:
        hints = [ln.strip() for ln in ex.log_tail.splitlines()
                 if ln.strip() and _HINT.search(ln) and not ln.startswith('[INFO]')]
        if hints:
            text += ': ' + hints[-1]
    return text


def _expectations(wanted: set[str], params: dict[str, Any], layout: graph.Layout = ()
                  ) -> tuple[dict[str, tuple[int, int]], list[str]]:
    """Endpoints the monitor must see before it lets the plant start, and the node names.

    Edges delivered locally inside a process of ``layout`` have no DDS subscription.
    """
    from crane_ros import names as n
    exp: dict[str, tuple[int, int]] = {}

    def need(topic: str, pubs: int = 0, subs: int = 0) -> None:
        p0, s0 = exp.get(topic, (0, 0))
        exp[topic] = (p0 + pubs, s0 + subs)

    need(n.TOPIC_JOINT_STATES, pubs=1)                # plant -> nodes (gate: open_gate)
    need(n.TOPIC_DIAGNOSTICS, pubs=1, subs=1)         # plant -> monitor (its counters)
    need(n.TOPIC_EFFORT_COMMAND, pubs=1, subs=1)      # controller -> plant
    need(n.TOPIC_SETPOINT, pubs=1, subs=1)            # monitor -> controller
    need(n.TOPIC_TARGET, pubs=1, subs=1)              # controller -> monitor (its answers)
    # plant, controller -> monitor: a fault must not be published before its reader matched
    need(n.TOPIC_FAULT, pubs=('plant' in wanted) + ('controller' in wanted), subs=1)
    if 'fuzzy_tuner' in wanted:
        need(n.TOPIC_LAMBDA1, pubs=1, subs=1)         # tuner -> controller
    if 'disturbance' in wanted:
        need(n.TOPIC_DISTURBANCE, pubs=1, subs=1)     # disturbance -> plant
    if 'recorder' in wanted:
        topics = params.get('crane_recorder', {}).get('ros__parameters', {}).get(
            'topics', list(n.ALL_TOPICS))
        for topic in topics:
            need(topic, subs=1)
        if 'scene' in wanted and n.TOPIC_SCENE in topics:
            need(n.TOPIC_SCENE, pubs=1)                # scene -> recorder, from the first state
        mode = params.get('crane_plant', {}).get('ros__parameters', {}).get('mode')
        if mode == 'lockstep' and n.TOPIC_JOINT_STATES in topics:
            need(n.TOPIC_RECORDER_PROGRESS, pubs=1, subs=1)   # recorder -> plant (pacing)
    recorded = params.get('crane_recorder', {}).get('ros__parameters', {}).get(
        'topics', list(n.ALL_TOPICS)) if 'recorder' in wanted else ()
    for topic in graph.local_subscriptions(layout, recorded):
        if topic in exp:
            exp[topic] = (exp[topic][0], max(exp[topic][1] - 1, 0))
    return exp, [graph.node_name(k) for k in sorted(wanted)]


#: After the run's duration is reached, faults are still taken for this long [s wall].
_FAULT_GRACE = 0.1


def _supervise(options: RunOptions, sc: Scenario, manager: ProcessManager, sigs: _Signals,
               result: RunResult, say: Say, stream: TextIO,
               expect: tuple[dict[str, tuple[int, int]], list[str]]) -> None:
    from crane_ros.launcher.monitor import MonitorContext

    progress = Progress(None if options.open_ended else sc.duration, stream=stream,
                        tty=options.tty, interval=options.progress_interval,
                        lockstep=sc.mode == 'lockstep')
    pending = list(sc.timed_setpoints)
    # Lock-step: the next setpoint goes out once the previous one is due (at once for the
    # first), not only setpoint_lead ahead: a lock-step graph with local delivery runs at
    # several times real time, and a launcher starved on a loaded machine for the 0.1-0.2 s
    # of wall time that setpoint_lead then lasts sent setpoints late (not reproducible).
    # The topic keeps one setpoint (depth 1): the previous one has been applied by then.
    sent_t = -float('inf') if sc.mode == 'lockstep' else float('inf')
    initial = dict(zip(names.ACTUATED_JOINTS, graph.initial_setpoint(sc)))
    own: set[int] = set()             # stamps of the setpoints this launcher sent
    initial_stamp: int | None = None
    t_start = time.monotonic()
    gate_at: float | None = None
    end_at: float | None = None
    failures: list[str] = []
    with MonitorContext(result.domain_id or 0, sc.mode == 'lockstep') as mon:
        while True:
            time.sleep(0.02)
            if sigs.received is not None:
                name = signal.Signals(sigs.received).name
                if options.open_ended:
                    # crane-sil up ends with Ctrl-C by design; anything fatal ended it before
                    result.exit_code = EXIT_OK
                else:
                    result.exit_code = EXIT_SIGINT if sigs.received == signal.SIGINT \
                        else EXIT_SIGTERM
                result.reason = result.reason or f'interrupted by {name}'
                progress.message(f'crane-sil: {name}: stopping the graph')
                break
            for ex in manager.poll():
                result.exits.append(ex)
                msg = f'{_describe(ex)}'
                if ex.spec.critical or not options.keep_going:
                    failures.append(f'node died: {msg}')
                else:
                    progress.message(f'warning: node died, run goes on: {msg}')
                    result.reason = result.reason or f'node died: {msg}'
            for fault in mon.take_faults():
                text = f'fault at t={fault.graph_time:.3f} s: {fault}'
                if fault.rejection:
                    # an answer to a setpoint, not a failure of the graph: the previous target
                    # is kept; only the scenario's own setpoints must be accepted
                    result.rejected_setpoints += 1
                    if fault.setpoint_stamp in own:
                        failures.append(f"{text} (the scenario's setpoint)")
                    else:
                        progress.message(f'warning: {text}')
                    continue
                if fault.recoverable:
                    result.recoverable_faults += 1
                if fault.recoverable and result.recoverable_faults <= options.max_recoverable:
                    # The node recovers by itself (safe hold / stale state): report, go on.
                    progress.message(f'warning: {text} (recoverable; the run goes on)')
                elif options.keep_going:
                    progress.message(f'warning: {text}')
                    result.reason = result.reason or text
                elif fault.recoverable:
                    failures.append(f'{text} (more than {options.max_recoverable} '
                                    'recoverable faults)')
                else:
                    failures.append(text)
            if failures:
                result.exit_code = EXIT_FAILED
                result.reason = failures[0]
                for f in failures:
                    progress.message(f'error: {f}')
                break
            now = time.monotonic()
            if gate_at is None:
                missing = mon.missing(*expect)
                timed_out = now - t_start > options.ready_timeout
                if initial and initial_stamp is None and (not missing or timed_out):
                    # the t = 0 setpoint over /crane/setpoint, before the plant starts
                    initial_stamp = mon.publish_setpoint(0.0, initial)
                    own.add(initial_stamp)
                if initial_stamp is not None and mon.answer(initial_stamp) is None:
                    missing.append(f'the answer to the t = 0 setpoint on {names.TOPIC_TARGET}')
                if not missing:
                    gate_at = now + options.settle_time
                elif timed_out:
                    progress.message('warning: starting although the launcher does not see: '
                                     + ', '.join(missing))
                    gate_at = now
            if gate_at is not None and now >= gate_at:
                mon.open_gate()
            if not mon.started:
                if now - t_start > options.startup_timeout:
                    result.exit_code = EXIT_FAILED
                    result.reason = (f'no state on /crane/joint_states within '
                                     f'{options.startup_timeout:g} s (see {manager.log_dir})')
                    progress.message(f'error: {result.reason}')
                    break
                continue
            mon.close_gate()   # the plant started: no DDS reader of its states is left here
            gt = mon.graph_time
            while pending and (gt >= pending[0].t - sc.setpoint_lead or gt >= sent_t):
                sp = pending.pop(0)
                sent_t = sp.t
                own.add(mon.publish_setpoint(sp.t, sp.as_dict))
                if gt > sp.t:
                    progress.message(f'warning: setpoint for t={sp.t:g} s sent late '
                                     f'(t={gt:.3f} s): the run is not exactly reproducible')
            progress.update(gt, mon.states, mon.commands, mon.late_commands, now)
            if mon.last_state_wall is not None and now - mon.last_state_wall \
                    > options.stall_timeout:
                result.exit_code = EXIT_FAILED
                result.reason = (f'the graph stalled: no state for {options.stall_timeout:g} s '
                                 f'at t={gt:.3f} s')
                progress.message(f'error: {result.reason}')
                break
            if not options.open_ended and gt >= sc.duration:
                # One more pass of the loop for a fault already on its way (the monitor
                # thread may have taken it just after this loop looked).
                if end_at is None:
                    end_at = now + _FAULT_GRACE
                elif now >= end_at:
                    result.exit_code = EXIT_OK if not result.reason else EXIT_FAILED
                    break
        # Stop the graph first (within the budget), then take the monitor down. Frozen
        # producers first, until the recorder has the last state this monitor saw.
        recording = result.bag is not None and mon.started
        freeze = options.freeze_time
        if recording and sc.mode == 'lockstep' and not options.open_ended:
            # The plant stopped at the end by itself (lockstep_end): wait with every process
            # running (a frozen writer cannot resend what a lagging recorder's transport
            # dropped: measured, a frozen 2 s run lost its last 250 states), then stop
            # without freezing.
            tail_end = time.monotonic() + options.tail_timeout
            while time.monotonic() < tail_end and not mon.recorder_caught_up():
                time.sleep(0.02)
            time.sleep(min(options.tail_grace, max(0.0, tail_end - time.monotonic())))
            freeze = 0.0
        result.exits.extend(manager.stop(
            options.stop_timeout, freeze=freeze,
            settled=mon.recorder_caught_up if recording else None,
            settle_timeout=options.tail_timeout))
        result.last_stamp_ns = mon.last_stamp_ns
        result.recorder_stamp_ns = mon.recorder_progress_ns
        if mon.started:
            progress.update(mon.graph_time, mon.states, mon.commands, mon.late_commands)
            progress.finish()
        result.graph_time = mon.graph_time
        result.states = mon.states
        result.late_commands = mon.late_commands
        # Faults raised while stopping are expected (e.g. command time-outs): ignored.


def _report_stop(exits: list[ChildExit], result: RunResult, say: Say) -> None:
    for ex in exits:
        if ex.returncode not in (0, -signal.SIGINT, -signal.SIGTERM) and ex.expected:
            say(f'warning: while stopping: {_describe(ex)}')


def _tail_report(result: RunResult, say: Say) -> int | None:
    """States the launcher saw but the bag lacks (None: no bag); a warning names the loss."""
    if result.states_recorded is None:
        return None
    lost = max(0, result.states - result.states_recorded)
    if lost or result.states_recorded > result.states:
        where = ''
        if result.last_stamp_ns is not None and result.recorder_stamp_ns is not None:
            where = (f'; the last state seen at stamp {result.last_stamp_ns} ns, the recorder '
                     f'reported {result.recorder_stamp_ns} ns')
        say(f'warning: the launcher saw {result.states} states, the bag has '
            f'{result.states_recorded} ({lost} lost{where})')
    return lost


def _finish(options: RunOptions, result: RunResult, say: Say, out: TextIO) -> None:
    run_dir = result.run_dir
    if run_dir is None:
        return
    lost = _tail_report(result, say)
    summary = {'exit_code': result.exit_code, 'reason': result.reason,
               'graph_time': result.graph_time, 'states': result.states,
               'states_recorded': result.states_recorded, 'states_lost': lost,
               'late_commands': result.late_commands,
               'recoverable_faults': result.recoverable_faults,
               'rejected_setpoints': result.rejected_setpoints,
               'finished_utc': _dt.datetime.now(_dt.timezone.utc).isoformat()}
    try:
        (run_dir / 'result.yaml').write_text(yaml.safe_dump(summary, sort_keys=False),
                                             encoding='utf-8')
    except OSError:
        pass
    finalised = result.bag is not None and (result.bag / 'metadata.yaml').is_file()
    if finalised and (result.exit_code != EXIT_OK or options.open_ended):
        say(f'crane-sil: analyse the bag with: crane-sil analyze {result.bag}')
    if finalised and options.analyze and result.exit_code == EXIT_OK \
            and not options.open_ended:
        try:
            from crane_ros.analysis import analyze_bag
        except ImportError as exc:
            say(f'warning: analysis not available ({exc}); bag: {result.bag}')
        else:
            try:
                table, plots = analyze_bag(Path(result.bag or ''), plots_dir=run_dir / 'plots')
            except Exception as exc:
                say(f'warning: analysis of {result.bag} failed: {exc}')
            else:
                result.metrics, result.plots = table, list(plots)
                (run_dir / 'metrics.md').write_text(table + '\n', encoding='utf-8')
                out.write(table.rstrip() + '\n\n')
                for p in plots:
                    out.write(f'plot: {p}\n')
    if result.bag is not None and (result.bag / 'metadata.yaml').is_file():
        out.write(f'bag: {result.bag}\n')
    out.write(f'run directory: {run_dir}\n')
    out.flush()
    if result.exit_code == EXIT_OK:
        say(f'crane-sil: done: {result.graph_time:.3f} s of graph time, {result.states} states'
            + (f' ({result.reason})' if result.reason else ''))
    else:
        say(f'crane-sil: FAILED ({result.exit_code}): {result.reason}')
