"""``crane-sil`` analysis sub-commands: analyze, compare, animate, replay, bag info/reindex.

Thin wrappers over :mod:`crane_ros.bag`, :mod:`crane_ros.metrics` and :mod:`crane_ros.plots`.
Problems with a bag are reported as one ``error: ...`` line (exit code 1), never a traceback.
Only ``replay`` needs rclpy (imported when it runs).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import csv
import logging
import math
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np

from crane_ros import names
from crane_ros.bag.metadata import BagFormatError, qos_from_yaml, QosSpec
from crane_ros.bag.reader import (
    bag_info,
    BagData,
    check_bag,
    load_bag,
    read_raw,
    resolve_bag,
)
from crane_ros.metrics import metric_table, run_deviation, run_metrics
from crane_ros.params import ParameterError

__all__ = [
    'ANALYSIS_TOPICS',
    'analyze_bag',
    'compare_bags',
    'export_csv',
    'info_text',
    'register',
    'replay',
]

_LOG = logging.getLogger(__name__)

#: Topics the metrics and plots use (not ``/clock`` nor the scene; the target if recorded).
ANALYSIS_TOPICS = (
    names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_EFFORT_COMMAND,
    names.TOPIC_SETPOINT, names.TOPIC_REFERENCE, names.TOPIC_DISTURBANCE,
    names.TOPIC_SURFACES, names.TOPIC_FAULT, names.TOPIC_LAMBDA1, names.TOPIC_PAYLOAD,
    names.TOPIC_TARGET, names.TOPIC_CLOCK,
)


def _label(bag: Path) -> str:
    return Path(bag).resolve().name.removesuffix('.mcap')


def _load(bag: Path, topics: Sequence[str] | None = ANALYSIS_TOPICS) -> BagData:
    info = bag_info(bag)
    wanted = [t for t in (topics or info.topics) if t in info.topics]
    return load_bag(bag, wanted)


def export_csv(data: BagData, csv_dir: Path) -> list[Path]:
    """Write one CSV per non-empty topic: ``log_time_ns, stamp_ns, t_s, <fields>``."""
    csv_dir = Path(csv_dir)
    csv_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for topic, td in data.topics.items():
        if not len(td):
            continue
        path = csv_dir / (topic.strip('/').replace('/', '_') + '.csv')
        cols: list[tuple[str, Any]] = [('log_time_ns', td.log_time), ('stamp_ns', td.stamp),
                                       ('t_s', (td.stamp - data.t0_ns) * 1e-9)]
        for field, arr in td.fields.items():
            if field == 'text':
                cols.append(('text', arr))
            elif isinstance(arr, np.ndarray) and arr.ndim == 2:
                labels = list(td.names) if td.msgtype.endswith('JointState') else []
                for i in range(arr.shape[1]):
                    suffix = labels[i] if i < len(labels) else str(i)
                    cols.append((f'{field}_{suffix}', arr[:, i]))
            elif isinstance(arr, np.ndarray):
                cols.append((field, arr))
        with open(path, 'w', newline='') as f:
            w = csv.writer(f)
            w.writerow([c for c, _ in cols])
            rows = zip(*[(v.tolist() if isinstance(v, np.ndarray) else v) for _, v in cols])
            w.writerows(rows)
        written.append(path)
    return written


def analyze_bag(bag: Path, plots_dir: Path | None = None, csv_dir: Path | None = None
                ) -> tuple[str, list[Path]]:
    """Metrics table (Markdown) of one bag, optionally with plots and CSV files.

    Parameters
    ----------
    bag
        Bag directory (or its ``.mcap``, or the run directory that holds it as ``bag/``).
    plots_dir
        Write the PNG figures there (``None``: no plots).
    csv_dir
        Write one CSV per topic there (``None``: no CSV).

    Returns
    -------
    tuple
        ``(markdown, plot paths)``.

    Raises
    ------
    crane_ros.bag.metadata.BagFormatError
        For a missing, truncated or corrupted bag.
    """
    data = _load(bag, ANALYSIS_TOPICS if csv_dir is None else None)
    rm = run_metrics(data)
    label = _label(bag)
    parts = [f'## {label}', '']
    scenario = data.run_info.get('scenario')
    if isinstance(scenario, dict) and scenario.get('name'):
        parts += [f"scenario: {scenario['name']}", '']
    elif isinstance(scenario, str):
        parts += [f'scenario: {scenario}', '']
    parts.append(metric_table({label: rm}))
    if rm.lockstep:
        parts += ['', 'note: lock-step run: the plant waits for every command, so none is '
                  "late; the receive lag is the recorder's (its receive times), not the "
                  "graph's"]
    if rm.target_source:
        parts += ['', f'targets from {rm.target_source}; settling times from the setpoint '
                  'change and from the end of its reference ramp; swing (spatial) = angle of '
                  'the cable from the vertical']
    if rm.faults:
        parts += ['', 'faults:'] + [f'- {f}' for f in rm.faults[:20]]
        if len(rm.faults) > 20:
            parts.append(f'- ... ({len(rm.faults) - 20} more)')
    if data.get(names.TOPIC_JOINT_STATES) is None:
        parts += ['', f'note: no {names.TOPIC_JOINT_STATES} messages: no step or timing metrics']
    empty = [t for t in ANALYSIS_TOPICS if t in data.topics and not len(data.topics[t])]
    if empty:
        parts += ['', 'empty topics: ' + ', '.join(empty)]
    plots: list[Path] = []
    if plots_dir is not None:
        from crane_ros.plots import plot_runs
        plots = plot_runs({label: data}, Path(plots_dir))
    if csv_dir is not None:
        export_csv(data, Path(csv_dir))
    return '\n'.join(parts) + '\n', plots


def compare_bags(bags: Sequence[Path], plots_dir: Path | None = None,
                 labels: Sequence[str] | None = None) -> tuple[str, list[Path]]:
    """Side-by-side metrics of several bags, deviations from the first, overlay plots."""
    if labels and len(labels) != len(bags):
        raise ParameterError(f'--labels: {len(labels)} labels for {len(bags)} bags')
    labs = list(labels) if labels else [_label(b) for b in bags]
    if len(set(labs)) != len(labs):
        labs = [f'{i + 1}:{lab}' for i, lab in enumerate(labs)]
    datas = {lab: _load(b) for lab, b in zip(labs, bags)}
    mets = {lab: run_metrics(d) for lab, d in datas.items()}
    parts = ['## comparison', '', metric_table(mets)]
    if len(datas) > 1:
        base = labs[0]
        parts += ['', f'### deviation from {base} (same stamps)', '',
                  '| state | unit | ' + ' | '.join(f'{lab} max | {lab} RMS' for lab in labs[1:])
                  + ' |', '|---|---|' + '---|---|' * (len(labs) - 1)]
        devs = {lab: run_deviation(datas[lab], datas[base]) for lab in labs[1:]}
        units = {'trolley_x': 'm', 'bridge_y': 'm', 'drum_psi': 'rad', 'swing_x': 'rad',
                 'swing_y': 'rad', 'cable_delta': 'm'}
        for j in names.ACTUATED_JOINTS + names.SWING_JOINTS:
            cells = []
            for lab in labs[1:]:
                mx, rms = devs[lab].get(j, (math.nan, math.nan))
                cells += [_num(mx), _num(rms)]
            parts.append(f'| {j} | {units[j]} | ' + ' | '.join(cells) + ' |')
    plots: list[Path] = []
    if plots_dir is not None:
        from crane_ros.plots import plot_runs
        plots = plot_runs(datas, Path(plots_dir), prefix='compare_')
    return '\n'.join(parts) + '\n', plots


def _num(v: float) -> str:
    return 'n/a' if not math.isfinite(v) else f'{v:.4g}'


def info_text(bag: Path) -> tuple[str, bool]:
    """``bag info``: path, graph duration, counts per topic, run info, check of the file.

    Returns
    -------
    tuple
        ``(text, ok)``; ``ok`` is False when the file does not match ``metadata.yaml``
        (truncated, corrupted, other counts).
    """
    info = bag_info(bag)
    check = check_bag(bag, info)
    start = info.start_ns * 1e-9
    graph_ns = check.graph_duration_ns()
    mode = info.run_info.get('mode')
    lines = [f'bag:       {info.path}', f'file:      {info.mcap.name} '
             f'({info.mcap.stat().st_size / 1e6:.2f} MB)',
             'duration:  ' + (f'{graph_ns * 1e-9:.3f} s of graph time (header stamps'
                              + (f', {mode}' if mode else '') + ')'
                              if graph_ns is not None else 'n/a (no stamped message)'),
             f'recorded:  {info.duration_ns * 1e-9:.3f} s of wall time (receive times)',
             f"start:     {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(start))} UTC "
             f'({info.start_ns} ns)',
             f'messages:  {info.message_count}',
             f"version:   crane_ros {info.run_info.get('crane_ros_version', '?')}"]
    scen = info.run_info.get('scenario')
    if scen:
        lines.append(f"scenario:  {scen.get('name', scen) if isinstance(scen, dict) else scen}")
    lines.append('topics:')
    width = max((len(t) for t in info.topics), default=10)
    for t, ty in info.topics.items():
        lines.append(f'  {t:<{width}}  {info.counts[t]:>9}  {ty}')
    if check.problems:
        lines.append(f'check:     FAILED, the file does not match {info.path.name}/'
                     'metadata.yaml:')
        lines += [f'  - {p}' for p in check.problems]
        if not check.complete:
            lines.append(f'  recover what is readable with: crane-sil bag reindex {info.path}')
    else:
        lines.append('check:     ok (the file is complete; its counts match metadata.yaml)')
    return '\n'.join(lines) + '\n', not check.problems


#: History depth of replay publishers on volatile topics: a local setting, compatible with any
#: subscriber, deep enough that a briefly starved subscriber can still NACK-recover samples.
REPLAY_DEPTH = 1000


def _rclpy_qos(specs: list[QosSpec]) -> Any:
    """rclpy QoS for a replay publisher: the recorded offered QoS (volatile: deeper history)."""
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    q = specs[0] if specs else QosSpec()
    kw: dict[str, Any] = {
        'history': HistoryPolicy.KEEP_ALL if q.history == 'keep_all' else
        HistoryPolicy.KEEP_LAST,
        'depth': max(1, q.depth) if q.durability == 'transient_local' else
        max(q.depth, REPLAY_DEPTH),
        'reliability': ReliabilityPolicy.BEST_EFFORT if q.reliability == 'best_effort' else
        ReliabilityPolicy.RELIABLE,
        'durability': DurabilityPolicy.TRANSIENT_LOCAL if q.durability == 'transient_local'
        else DurabilityPolicy.VOLATILE,
        'liveliness': LivelinessPolicy.AUTOMATIC,
    }
    for name, ns in (('deadline', q.deadline_ns), ('lifespan', q.lifespan_ns)):
        if ns:
            kw[name] = Duration(nanoseconds=ns)
    return QoSProfile(**kw)


def replay(bag: Path, *, rate: float = 1.0, topics: Sequence[str] | None = None,
           loop: bool = False, wait_subscribers: float = 0.0,
           progress: Callable[[str], None] | None = None, domain_id: int | None = None) -> int:
    """Republish a bag's messages with their recorded timing and QoS.

    Parameters
    ----------
    rate
        Time scale (2.0: twice as fast); 0 publishes as fast as possible.
    topics
        Only these topics (default: all recorded).
    loop
        Start over at the end until interrupted.
    wait_subscribers
        Wait up to this long [s] until every publisher has a subscriber.
    domain_id
        ``ROS_DOMAIN_ID`` to publish on (default: the environment's).

    Returns
    -------
    int
        Messages published.
    """
    import rclpy
    from rclpy.node import Node

    from crane_ros.nodes.recorder_node import msg_class

    info = bag_info(bag)
    chosen = list(topics) if topics else list(info.topics)
    unknown = [t for t in chosen if t not in info.topics]
    if unknown:
        raise ParameterError(f'--topics: not in the bag: {unknown}')
    qos_text = {t['topic_metadata']['name']: t['topic_metadata'].get('offered_qos_profiles', '')
                for t in info.metadata.get('topics_with_message_count') or []}
    msgs = [(m.log_time, m.topic, m.data) for m in read_raw(bag, chosen)]
    msgs.sort(key=lambda m: m[0])
    if domain_id is not None and not 0 <= domain_id <= 232:
        raise ParameterError(f'--domain: ROS_DOMAIN_ID must be 0-232, got {domain_id}')
    rclpy.init(args=None, domain_id=domain_id)
    published = 0
    try:
        node = Node('crane_replay')
        pubs = {}
        for t in chosen:
            try:
                cls = msg_class(info.topics[t])
            except (ImportError, AttributeError, ValueError):
                raise BagFormatError(f'{t}: message type {info.topics[t]} is not installed') \
                    from None
            pubs[t] = node.create_publisher(cls, t, _rclpy_qos(qos_from_yaml(qos_text.get(t, ''))))
        if wait_subscribers > 0:
            deadline = time.monotonic() + wait_subscribers
            while time.monotonic() < deadline and not all(
                    p.get_subscription_count() for p in pubs.values()):
                time.sleep(0.05)
            time.sleep(0.2)
        if progress:
            progress(f'replaying {len(msgs)} messages on {len(pubs)} topics')
        while True:
            if not msgs:
                break
            first = msgs[0][0]
            t0 = time.monotonic()
            for log, topic, data in msgs:
                if rate > 0:
                    delay = t0 + (log - first) * 1e-9 / rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                pubs[topic].publish(data)
                published += 1
            if not loop:
                break
        time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()
    return published


# ---------------------------------------------------------------------------------------------
# argparse wiring
# ---------------------------------------------------------------------------------------------
def _guard(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except (BagFormatError, ParameterError, FileNotFoundError, FileExistsError,
                PermissionError, IsADirectoryError) as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 1
        except OSError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 1
    return run


def _cmd_analyze(args: argparse.Namespace) -> int:
    text, plots = analyze_bag(Path(args.bag), args.plots, args.csv)
    print(text, end='')
    for p in plots:
        print(f'plot: {p}')
    if args.csv:
        print(f'csv:  {args.csv}')
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    text, plots = compare_bags([Path(b) for b in args.bags], args.plots, args.labels)
    print(text, end='')
    for p in plots:
        print(f'plot: {p}')
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    if args.rate < 0 or not math.isfinite(args.rate):
        raise ParameterError(f'--rate must be >= 0, got {args.rate}')
    n = replay(Path(args.bag), rate=args.rate, topics=args.topics, loop=args.loop,
               wait_subscribers=args.wait_subscribers,
               progress=lambda s: print(s, flush=True), domain_id=args.domain)
    print(f'published {n} messages', flush=True)
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    text, ok = info_text(Path(args.bag))
    print(text, end='')
    return 0 if ok else 1


def _cmd_reindex(args: argparse.Namespace) -> int:
    from crane_ros.bag.reindex import reindex
    resolve_bag(Path(args.bag))
    report = reindex(Path(args.bag), compression=args.compression)
    print(report.summary())
    return 0


def _first_line(fn: Callable[..., Any]) -> str:
    return (fn.__doc__ or '').strip().split('\n')[0]


def _cmd_animate(args: argparse.Namespace) -> int:
    """``animate``: refused input (path, bag without states, options) is exit code 2."""
    from crane_ros.animate import animate, AnimationError
    from crane_ros.bag.dataset import load_bag as load_run

    try:
        if not math.isfinite(args.speed) or args.speed <= 0:
            raise AnimationError(f'--speed must be a finite number > 0, got {args.speed}')
        run = load_run(Path(args.bag), topics=[
            names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_PAYLOAD,
            names.TOPIC_SETPOINT, names.TOPIC_TARGET])
        res = animate(run, Path(args.out), speed=args.speed, fps=args.fps)
    except (AnimationError, BagFormatError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    print(f'animation: {res.path} ({res.frames} frames, {res.fps} fps, x{res.speed:g}, '
          f'{res.duration:.1f} s of graph time, {res.size_bytes / 1e6:.2f} MB)')
    return 0


def register(subparsers: Any) -> None:
    """Add ``analyze``, ``compare``, ``replay`` and ``bag {info,reindex}`` to ``crane-sil``."""
    p = subparsers.add_parser('analyze', help='metrics table, plots and CSV of a run or bag',
                              description=_first_line(analyze_bag))
    p.add_argument('bag', help='bag directory (or its .mcap), or a run directory (uses its bag/)')
    p.add_argument('--plots', type=Path, metavar='DIR', help='write PNG figures here')
    p.add_argument('--csv', type=Path, metavar='DIR', help='write one CSV per topic here')
    p.set_defaults(func=_guard(_cmd_analyze))

    p = subparsers.add_parser('compare', help='side-by-side metrics and overlay plots of bags',
                              description=_first_line(compare_bags))
    p.add_argument('bags', nargs='+', help='bag directories')
    p.add_argument('--plots', type=Path, metavar='DIR', help='write overlay PNGs here')
    p.add_argument('--labels', nargs='+', help='run labels (default: bag names)')
    p.set_defaults(func=_guard(_cmd_compare))

    p = subparsers.add_parser(
        'animate', help='GIF/MP4 of a bag: crane and payload from above and from the side',
        description='Animate a recorded run: a top view (x-y) and a side view (x-z) of crane '
        'and payload, with the graph time and the setpoint in force. GIF via Pillow, MP4 via '
        'ffmpeg (if installed). Exit code 2 on refused input.')
    p.add_argument('bag', help='bag directory (or its .mcap, or a run directory)')
    p.add_argument('--out', required=True, metavar='FILE', help='output file, .gif or .mp4')
    p.add_argument('--speed', type=float, default=1.0, metavar='K',
                   help='graph seconds per video second (default 1)')
    p.add_argument('--fps', type=int, default=10, metavar='N',
                   help='frames per second, 1-60 (default 10)')
    p.set_defaults(func=_cmd_animate)

    p = subparsers.add_parser('replay', help='republish a bag with its timing and QoS (for '
                                             'RViz, Foxglove, your own nodes)',
                              description=_first_line(replay))
    p.add_argument('bag')
    p.add_argument('--rate', type=float, default=1.0, help='time scale (0: as fast as possible)')
    p.add_argument('--topics', nargs='+', help='only these topics')
    p.add_argument('--loop', action='store_true', help='repeat until Ctrl-C')
    p.add_argument('--wait-subscribers', type=float, default=0.0, metavar='S',
                   help='wait up to S seconds for a subscriber on every topic')
    p.add_argument('--domain', type=int, metavar='ID',
                   help='ROS_DOMAIN_ID to publish on (default: $ROS_DOMAIN_ID, else 0); keep '
                        'it apart from a running graph, or its nodes get both streams')
    p.set_defaults(func=_guard(_cmd_replay))

    p = subparsers.add_parser('bag', help='bag tools: info (with a file check), reindex (repair '
                                          'a killed recording)')
    sub = p.add_subparsers(dest='bag_command', metavar='{info,reindex}')
    q = sub.add_parser('info', help='graph duration, counts per topic, run info, file check',
                       description='Print what a bag holds: its graph-time duration (header '
                                   'stamps), message counts per topic, the run it comes from, '
                                   'and a check of the file against metadata.yaml (exit 1 '
                                   'when the file is truncated or its counts differ).')
    q.add_argument('bag')
    q.set_defaults(func=_guard(_cmd_info))
    q = sub.add_parser('reindex', help='rebuild index and metadata.yaml of a killed recording')
    q.add_argument('bag')
    q.add_argument('--compression', choices=['none', 'lz4', 'zstd'], default='zstd')
    q.set_defaults(func=_guard(_cmd_reindex))
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
