"""Offline analysis of a recorded run (no rclpy): metrics table, plots, CSV, comparison, info.

What ``crane-sil analyze``, ``compare`` and ``bag info`` print, and what the launcher runs
after a completed run (:func:`analyze_bag`). Built on :mod:`crane_ros.bag`,
:mod:`crane_ros.metrics` and :mod:`crane_ros.analysis.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence
import csv
import logging
import math
from pathlib import Path
import time
from typing import Any

import numpy as np

from crane_ros.bag.arrays import BagData
from crane_ros.bag.reader import bag_info, check_bag, read_bag
from crane_ros.contract import names
from crane_ros.metrics import metric_table, run_deviation, run_metrics
from crane_ros.parameters.fields import ParameterError

__all__ = ['ANALYSIS_TOPICS', 'analyze_bag', 'compare_bags', 'export_csv', 'health_text',
           'info_text']

_LOG = logging.getLogger(__name__)

#: Topics the metrics and plots use (not ``/clock`` nor the scene; the target if recorded).
ANALYSIS_TOPICS = (
    names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_EFFORT_COMMAND,
    names.TOPIC_SETPOINT, names.TOPIC_REFERENCE, names.TOPIC_DISTURBANCE,
    names.TOPIC_SURFACES, names.TOPIC_FAULT, names.TOPIC_LAMBDA1, names.TOPIC_PAYLOAD,
    names.TOPIC_TARGET, names.TOPIC_CLOCK,
)


def _label(bag: Path) -> str:
    """The run directory's name for its ``bag/`` (or ``bag/bag_0.mcap``), else the bag's."""
    path = Path(bag).resolve()
    folder = path.parent if path.suffix == '.mcap' else path
    if folder.name == 'bag' and (folder.parent / 'run_info.yaml').is_file():
        return folder.parent.name
    return path.name.removesuffix('.mcap')


def _load(bag: Path, topics: Sequence[str] | None = ANALYSIS_TOPICS) -> BagData:
    info = bag_info(bag)
    wanted = [t for t in (topics or info.topics) if t in info.topics]
    return read_bag(bag, wanted)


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
                  'change and from the end of its reference ramp (negative: inside the band '
                  'before the ramp ended); residual swing from 1 s after the slowest axis '
                  'settled; swing (spatial) = angle of the cable from the vertical']
    if rm.faults:
        parts += ['', 'faults:'] + [f'- {f}' for f in rm.faults[:20]]
        if len(rm.faults) > 20:
            parts.append(f'- ... ({len(rm.faults) - 20} more)')
    if rm.refusals:
        parts += ['', 'setpoints refused (answers, not faults; the previous target was kept):']
        parts += [f'- {f}' for f in rm.refusals[:20]]
        if len(rm.refusals) > 20:
            parts.append(f'- ... ({len(rm.refusals) - 20} more)')
    if data.get(names.TOPIC_JOINT_STATES) is None:
        parts += ['', f'note: no {names.TOPIC_JOINT_STATES} messages: no step or timing metrics']
    empty = [t for t in ANALYSIS_TOPICS if t in data.topics and not len(data.topics[t])]
    if empty:
        parts += ['', 'empty topics: ' + ', '.join(empty)]
    health = health_text(bag)
    if health:
        parts += ['', health]
    plots: list[Path] = []
    if plots_dir is not None:
        from crane_ros.analysis.plots import plot_runs
        plots = plot_runs({label: data}, Path(plots_dir))
    if csv_dir is not None:
        export_csv(data, Path(csv_dir))
    return '\n'.join(parts) + '\n', plots


def health_text(bag: Path) -> str:
    """Node health over the run: per ``/diagnostics`` status, the worst level seen with its
    message and time ('' when the bag has no ``/diagnostics``)."""
    from crane_ros.bag.reader import read_raw
    from crane_ros.contract.diagnostics import format_health, worst_statuses

    if names.TOPIC_DIAGNOSTICS not in bag_info(bag).topics:
        return ''
    t0: list[int] = []

    def diagnostics() -> Any:
        for m in read_raw(bag, [names.TOPIC_DIAGNOSTICS, names.TOPIC_JOINT_STATES]):
            if not t0:
                t0.append(m.log_time)
            if m.topic == names.TOPIC_DIAGNOSTICS:
                yield m.log_time, m.data

    statuses, bad = worst_statuses(diagnostics(), None)
    if not statuses and not bad:
        return f'node health: no {names.TOPIC_DIAGNOSTICS} messages'
    return ('node health (/diagnostics: the worst level of each status, first at, in s of '
            "receive time after the bag's first state or report):\n\n"
            + format_health(statuses, bad))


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
        from crane_ros.analysis.plots import plot_runs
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
        sha = ' and SHA-256' if check.sha256_checked else ''
        lines.append(f'check:     ok (the file is complete; its counts{sha} match '
                     'metadata.yaml)')
    return '\n'.join(lines) + '\n', not check.problems
