"""Run a scenario: start the graph, drive it, watch it, stop it, report.

:func:`run` is what ``crane-sil run`` and ``crane-sil up`` call. The sequence:

1. run directory ``<out>/<scenario>-<controller>-<UTC time>/`` with ``params.yaml`` (one
   merged parameter file for every process), ``run_info.yaml``, ``logs/`` (one log per
   process, ROS logs in ``logs/ros``), the bag ``bag/``, and after the run ``metrics.md``
   and ``plots/``;
2. an isolated domain (a free ``ROS_DOMAIN_ID`` unless the user set one; one the user set
   that another graph is on is refused unless ``join_domain``) with localhost discovery;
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
7. the outcome (:mod:`crane_ros.launcher.outcome`: exit 0 only when states were recorded,
   the duration reached and no fatal fault happened), ``result.yaml`` written atomically,
   the metrics table and the plot paths of the bag, and a last line naming what happened
   (with an operating-system cause and the partial bag of a failed run).

Steps 4 to 6 are :class:`crane_ros.launcher.supervise.Supervisor`, step 7
:func:`crane_ros.launcher.report.finish`; the run directory and the state file of the running
graph are :mod:`crane_ros.launcher.rundir`, options and result
:mod:`crane_ros.launcher.options`.

Exit codes: 0 success, 1 the run failed (a node died, a fault, no start, a stall, no state
recorded, the duration not reached), 2 refused input (scenario, options, an unusable
``--out``, a domain in use), 130 / 143 interrupted by SIGINT / SIGTERM.
"""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path
import socket
import sys
from typing import Any, TextIO

from crane_ros import __version__
from crane_ros.bag.recording import RecorderParams
from crane_ros.bag.reindex import REINDEXED_SUFFIX
from crane_ros.contract.sources import new_run_token
from crane_ros.control import registry
from crane_ros.launcher import external, graph
from crane_ros.launcher.domain import acquire_domain, domain_port_in_use, DomainLock
from crane_ros.launcher.options import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    LaunchError,
    RefusedInput,
    RunOptions,
    RunResult,
    Say,
)
from crane_ros.launcher.process import ProcessManager, ProcessSpec
from crane_ros.launcher.report import (
    finish,
    plant_counters,
    recorded_states,
    report_stop,
)
from crane_ros.launcher.rundir import (
    make_run_dir,
    remove_state,
    write_state,
)
from crane_ros.launcher.supervise import Expectations, Signals, Supervisor
from crane_ros.nodes.sched import CPU_DMA_LATENCY_ENV, hold_cpu_dma_latency
from crane_ros.parameters.fields import from_dict, ParameterError
from crane_ros.plant.simulator import DT
from crane_ros.runconfig.scenario import Scenario, scenario_to_dict, ScenarioError

__all__ = ['run']   # options, result, exit codes: launcher.options; run directory: .rundir


def _nodes_for(sc: Scenario, record: bool, live: bool = False) -> set[str]:
    """The node keys a scenario needs (``live``: the live view, with the scene it shows)."""
    wanted = {'plant', 'controller'}
    if registry.is_adaptive(sc.controller.controller_type):
        wanted.add('fuzzy_tuner')
    if not sc.disturbance.empty:
        wanted.add('disturbance')
    if record:
        wanted.update(('recorder', 'scene'))   # the scene is for the bag (Foxglove's 3D panel)
    if live:
        wanted.update(('live', 'scene'))
    return wanted


def _plan_nodes(sc: Scenario, record: bool, say: Say, live: bool = False
                ) -> tuple[set[str], Scenario]:
    wanted = _nodes_for(sc, record, live)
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
        elif key == 'live':
            say('warning: the live view needs the foxglove-sdk package (pip install -e '
                '".[ros]"): running without it')
        else:
            say('warning: crane_recorder is not installed: nothing is recorded')
    return wanted, sc


def _layout(options: RunOptions, wanted: set[str]) -> graph.Layout:
    base = options.layout or graph.default_layout()
    layout = graph.filter_layout(base, wanted)
    placed = {k for g in layout for k in g}
    if 'live' in wanted and 'live' not in placed:   # with the plant: its local tap
        layout = tuple((*g, 'live') if 'plant' in g else g for g in layout)
        placed.add('live')
    extra = tuple((k,) for k in graph.NODE_KEYS if k in wanted and k not in placed)
    if _external(options.scenario):
        return graph.external_layout(layout + extra)
    return layout + extra


def _external(sc: Scenario) -> bool:
    """Whether a foreign node computes the commands (``--controller external``)."""
    return sc.controller.controller_type == registry.EXTERNAL


def run(options: RunOptions) -> RunResult:
    """Run a scenario (or an open-ended graph); see the module docstring."""
    stream = options.stream or sys.stderr
    out = options.out or sys.stdout

    def say(text: str) -> None:
        stream.write(text + '\n')
        stream.flush()

    with Signals() as sigs:
        try:
            return _run(options, sigs, say, stream, out)
        except (ScenarioError, RefusedInput) as exc:
            say(f'crane-sil: error: {exc}')
            return RunResult(EXIT_USAGE, reason=str(exc))
        except LaunchError as exc:
            say(f'crane-sil: error: {exc}')
            return RunResult(EXIT_FAILED, reason=str(exc))
        except Exception as exc:
            import traceback
            say(traceback.format_exc().rstrip())
            say(f'crane-sil: error: the launcher failed: {exc!r} (the graph was stopped)')
            return RunResult(EXIT_FAILED, reason=repr(exc))


def _run(options: RunOptions, sigs: Signals, say: Say, stream: TextIO, out: TextIO) -> RunResult:
    sc = options.scenario    # checked when it was built (its typed run configuration)
    wanted, sc = _plan_nodes(sc, options.record, say, live=options.live is not None)
    layout = _layout(options, wanted)
    lock = _domain(options, say)
    state_path = None
    try:
        try:
            run_dir = make_run_dir(options.out_dir,
                                   f'{sc.name}-{registry.short_name(sc.controller.controller_type)}')
        except (OSError, RuntimeError) as exc:   # a symlink loop, a file, no permission
            raise RefusedInput(f'--out {options.out_dir}: cannot create a run directory '
                               f'there: {_os_reason(exc)}') from None
        logs = run_dir / 'logs'
        (logs / 'ros').mkdir(parents=True)
        bag = run_dir / 'bag' if 'recorder' in wanted else None
        result = RunResult(EXIT_FAILED, run_dir=run_dir, bag=bag, domain_id=lock.domain_id)
        try:
            params, specs, info = _prepare(options, sc, wanted, layout, lock.domain_id,
                                           run_dir, bag)
        except OSError as exc:   # a full disk, a directory made read-only
            raise LaunchError(f'cannot write the run directory {run_dir}: '
                              f'{_os_reason(exc)}') from None
        if options.controller_command:
            specs.append(external.command_spec(options.controller_command))
        law = registry.describe(sc.controller.controller_type, sc.controller.gain_set)
        say(f'crane-sil: {sc.name} ({sc.mode}, {law}, '
            f'{"until Ctrl-C" if options.open_ended else f"{sc.duration:g} s"}) in {run_dir}')
        # a foreign controller carries no token: without one the plant binds to the first
        # command source it hears (and the recorder to the first state source)
        token = None if _external(sc) else new_run_token(graph.dump_yaml(scenario_to_dict(sc)))
        env = _environment(options, lock.domain_id, logs, realtime=sc.mode == 'realtime',
                           run_token=token)
        transport = ('UDP on 127.0.0.1' if graph.PROFILES_ENV in env
                     and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
                     else f"ROS_AUTOMATIC_DISCOVERY_RANGE={env['ROS_AUTOMATIC_DISCOVERY_RANGE']}")
        say(f'crane-sil: ROS_DOMAIN_ID={lock.domain_id} network {options.discovery_range.lower()}'
            f' ({transport}); processes: ' + '; '.join(s.label for s in specs))
        if 'live' in wanted:
            _say_live(options, say)
        if options.write_state_file:
            state_path = write_state({
                'domain_id': lock.domain_id, 'pid': os.getpid(), 'run_dir': str(run_dir),
                'scenario': sc.name, 'mode': sc.mode,
                'discovery_range': options.discovery_range,
                'started_utc': info['started_utc']})
        manager = ProcessManager(env, logs, cwd=run_dir)
        latency = hold_cpu_dma_latency(os.environ.get(CPU_DMA_LATENCY_ENV)
                                       if sc.mode == 'realtime' else None)
        with latency as held:
            if held:
                say(f'crane-sil: {held}')
            try:
                # Start order: recorder first, so it is subscribed early; the plant waits.
                for spec in sorted(specs, key=lambda s: -s.stop_order):
                    if spec.name == external.COMMAND_PROCESS:   # the user's, last
                        manager.start(spec, cwd=Path.cwd(), env=external.command_env(
                            env, lockstep=sc.mode == 'lockstep',
                            params_file=run_dir / 'params.yaml', run_dir=run_dir))
                    else:
                        manager.start(spec)
                result.pids = manager.pids
                expect = _expectations(wanted, params, layout)
                if _external(sc) and not options.controller_command:
                    say(external.hand_start_message(env))
                Supervisor(options, sc, manager, sigs, result, stream, expect).run()
            finally:
                # No-op after a normal end (the supervisor stopped the graph); after an
                # error: stop.
                result.exits.extend(manager.stop(options.stop_timeout,
                                                 freeze=options.freeze_time))
                report_stop(result.exits, result, say)
        _count_states(result, logs, bag, say)
    finally:
        remove_state(state_path, lock.domain_id)
        lock.release()
    finish(options, result, say, out)
    return result


def _os_reason(exc: BaseException) -> str:
    """``'Too many levels of symbolic links'`` rather than the exception's repr."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror + (f': {exc.filename}' if exc.filename else '')
    return str(exc)


def _say_live(options: RunOptions, say: Say) -> None:
    """The address of the live view (and a warning when it is open to a network)."""
    from crane_ros.live.config import is_loopback, LiveParams
    live = options.live if isinstance(options.live, LiveParams) else LiveParams()
    say(f'crane-sil: live view: {live.url} (Foxglove: Open connection > Foxglove WebSocket; '
        'the layout: crane-sil layout)')
    if not is_loopback(live.host):
        say(f'warning: the live view listens on {live.host}: anyone on that network can watch '
            'and command the crane')


def _domain(options: RunOptions, say: Say) -> DomainLock:
    """The run's ``ROS_DOMAIN_ID``: the user's (refused if another graph is on it, unless
    ``join_domain``) or a free one."""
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
    if requested is None:
        return lock            # a free one: no lock held elsewhere, no participant on it
    taken = ([] if lock.held else ['another crane-sil run holds it']) + (
        ['DDS participants are already on it on this host']
        if domain_port_in_use(requested) else [])
    if taken and not options.join_domain:
        lock.release()
        source = '--domain' if options.domain_id is not None else '$ROS_DOMAIN_ID'
        raise RefusedInput(
            f'ROS_DOMAIN_ID {requested} ({source}) is in use: {" and ".join(taken)}; a second '
            'graph there would mix with it. Pick another with --domain ID (or unset '
            'ROS_DOMAIN_ID for a free one), or join it on purpose with --join-domain')
    if taken:
        say(f'warning: joining ROS_DOMAIN_ID {requested} on purpose (--join-domain): '
            f'{" and ".join(taken)}; its graph and this run see each other')
    return lock


def _prepare(options: RunOptions, sc: Scenario, wanted: set[str], layout: graph.Layout,
             domain_id: int, run_dir: Path, bag: Path | None
             ) -> tuple[dict[str, Any], list[ProcessSpec], dict[str, Any]]:
    """Write ``params.yaml`` and ``run_info.yaml``; return the parameters, the process specs
    and the run info."""
    # + the monitor's start gate (see monitor.py; the monitor reads /diagnostics, not
    # the 1 kHz topics)
    # + the foreign controller's, with --controller external
    min_subs = 1 + graph.state_subscriptions(layout) + int(_external(sc))
    params = graph.build_params(sc, min_subscribers=min_subs, bag_path=bag,
                                run_info_file=run_dir / 'run_info.yaml',
                                stop_at_end=not options.open_ended)
    graph.prune_recorded_topics(params, wanted, external=_external(sc))
    if 'live' in wanted and options.live is not None:
        params.setdefault('crane_live', {'ros__parameters': {}})['ros__parameters'].update(
            {k: getattr(options.live, k) for k in ('host', 'port', 'rate')})
    if 'recorder' in wanted and 'crane_recorder' in params:
        rec = params['crane_recorder']['ros__parameters']
        rec['expected_publishers'] = graph.recorder_publishers(layout, params,
                                                               external=_external(sc))
        if _external(sc):   # the foreign node may come as late as the start allows
            rec['match_timeout'] = max(float(rec.get('match_timeout', 0.0)),
                                       options.startup_timeout)
        try:   # refused here, not as the recorder's exit code 2
            from_dict(RecorderParams, rec)
        except ParameterError as exc:
            raise LaunchError(f'crane_recorder: {exc}') from None
    # The run info goes to this run's recorder on its command line, not in the file: a
    # recorder started by hand with the run's params.yaml then writes its own run info
    recorder_args: list[str] = []
    rec_params = params.get('crane_recorder', {}).get('ros__parameters', {})
    if rec_params.get('run_info_file'):
        recorder_args = ['-p', f"crane_recorder:run_info_file:={rec_params.pop('run_info_file')}"]
    params_file = graph.write_params(params, run_dir / 'params.yaml')
    specs = graph.process_specs(layout, params_file, recorder_args)
    info = {
        'scenario': scenario_to_dict(sc),
        'scenario_file': options.scenario_file,
        'seed': sc.seed,
        'mode': sc.mode,
        'crane_ros_version': __version__,
        'command_line': list(options.argv),
        'started_utc': _dt.datetime.now(_dt.timezone.utc).isoformat(),
        'host': socket.gethostname(),
        'ros_domain_id': domain_id,
        'discovery_range': options.discovery_range,
        'layout': graph.format_layout(layout),
        'processes': {s.name: list(s.argv) for s in specs},
        'parameters': params,
    }
    (run_dir / 'run_info.yaml').write_text(graph.dump_yaml(info), encoding='utf-8')
    return params, specs, info


def _environment(options: RunOptions, domain_id: int, logs: Path, *,
                 realtime: bool, run_token: str | None) -> dict[str, str]:
    """The children's environment; the monitor (this process) joins the same domain with the
    same discovery settings and transports (:func:`graph.child_env`); ``run_token``: the
    identity the plant believes in commands (:mod:`crane_ros.contract.sources`; from the scenario,
    so identical runs record identical bytes)."""
    env = graph.child_env(os.environ, domain_id, logs / 'ros',
                          discovery_range=options.discovery_range,
                          static_peers=options.static_peers, asynchronous=realtime,
                          run_token=run_token)
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'ROS_STATIC_PEERS',
                'ROS_LOCALHOST_ONLY', graph.PROFILES_ENV):
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def _count_states(result: RunResult, logs: Path, bag: Path | None, say: Say) -> None:
    """States published (the plant's log) and recorded (the bag); a bag left unfinalised
    fails the run."""
    counters = plant_counters(logs)
    if counters is not None:
        # the plant's own counts, printed when it closed: exact, where the monitor's last
        # /diagnostics report (5 Hz) may be up to 0.2 s old in real time; the graph time
        # is that of the last state, so that the two agree ("2.184 s, 2310 states" before)
        published, stale = counters
        result.states = published
        result.graph_time = max(published - 1, 0) * DT
        if stale is not None:
            result.stale_steps = stale
    if bag is not None and (bag / 'metadata.yaml').is_file():
        result.states_recorded = recorded_states(bag)
    if bag is not None and not (bag / 'metadata.yaml').is_file():
        if result.exit_code == EXIT_OK:
            result.exit_code = EXIT_FAILED
            result.reason = f'the recorder did not finalise {bag} (see {logs})'
            say(f'crane-sil: error: {result.reason}')
        if any(bag.glob('*.mcap')):
            say(f'crane-sil: the bag was not finalised; recover it with: '
                f'crane-sil bag reindex {bag} (writes a repaired copy to '
                f'{bag}{REINDEXED_SUFFIX}, the original stays as it is)')


def _expectations(wanted: set[str], params: dict[str, Any], layout: graph.Layout = ()
                  ) -> Expectations:
    """Endpoints the monitor must see before it lets the plant start, and the node names.

    Edges delivered locally inside a process of ``layout`` have no DDS subscription. With
    ``--controller external`` the command publisher is the foreign node's (and the plant's
    ``min_subscribers`` counts its subscription of the states).
    """
    from crane_ros.contract import names as n
    exp: dict[str, tuple[int, int]] = {}

    def need(topic: str, pubs: int = 0, subs: int = 0) -> None:
        p0, s0 = exp.get(topic, (0, 0))
        exp[topic] = (p0 + pubs, s0 + subs)

    need(n.TOPIC_JOINT_STATES, pubs=1)                # plant -> nodes (gate: open_gate)
    need(n.TOPIC_DIAGNOSTICS, pubs=1, subs=1)         # plant -> monitor (its counters)
    need(n.TOPIC_EFFORT_COMMAND, pubs=1, subs=1)      # controller (ours or foreign) -> plant
    need(n.TOPIC_SETPOINT, pubs=1, subs=1)            # monitor -> controller
    need(n.TOPIC_TARGET, pubs=1, subs=1)              # controller -> monitor (its answers)
    # plant, controller -> monitor: a fault must not be published before its reader matched
    need(n.TOPIC_FAULT, pubs=sum(k in wanted for k in graph.FAULT_PUBLISHERS), subs=1)
    if 'fuzzy_tuner' in wanted:
        need(n.TOPIC_LAMBDA1, pubs=1, subs=1)         # tuner -> controller
    if 'disturbance' in wanted:
        need(n.TOPIC_DISTURBANCE, pubs=1, subs=1)     # disturbance -> plant
    recorded = graph.recorded_topics(params) if 'recorder' in wanted else []
    if 'recorder' in wanted:
        for topic in recorded:
            need(topic, subs=1)
        if 'scene' in wanted and n.TOPIC_SCENE in recorded:
            need(n.TOPIC_SCENE, pubs=1)                # scene -> recorder, from the first state
        if graph.plant_mode(params) == 'lockstep' and n.TOPIC_JOINT_STATES in recorded:
            need(n.TOPIC_RECORDER_PROGRESS, pubs=1, subs=1)   # recorder -> plant (pacing)
    for topic in graph.local_subscriptions(layout, recorded):
        if topic in exp:
            exp[topic] = (exp[topic][0], max(exp[topic][1] - 1, 0))
    return exp, [graph.node_name(k) for k in sorted(wanted)]
