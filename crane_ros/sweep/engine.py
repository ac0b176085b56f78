"""Run one sweep case: scenario document -> closed loop (or full graph) -> metrics (no rclpy).

:func:`run_case` is the one mapping from a scenario document to a run, used by the sweep, by
``scripts/study_afbhsmc.py`` and by anyone who wants a scenario without ROS:

* ``engine='simulate'``: the pure closed loop (:func:`crane_ros.control.simulate.simulate`) on the
  scenario's run configuration (``sc.config``, the parameter classes the graph's nodes are
  given): the plant model and configuration of ``crane_plant``, the controller's model,
  config, gains and LQR weights of ``crane_controller``, the tuner of ``crane_fuzzy_tuner``,
  the pulses of ``crane_disturbance``. So ``parameters./**.m_c`` changes plant and
  controller model, ``parameters.crane_plant.m_c`` the plant only.
* ``engine='graph'``: ``crane-sil run CASE.yaml --mode lockstep`` in a subprocess (its own
  free ``ROS_DOMAIN_ID``, recording); metrics from the bag.

Both compute the figures with :func:`case_metrics` on a :class:`crane_ros.bag.arrays.BagData`
(a simulation is turned into one by :func:`sim_bag`), i.e. with the same
:func:`crane_ros.metrics.run_metrics` as ``crane-sil analyze``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import dataclasses
import math
import os
from pathlib import Path
import socket
import subprocess
import sys
import time
import traceback
import typing
from typing import Any

import numpy as np

from crane_ros import metrics
from crane_ros.contract import names
from crane_ros.contract.faults import is_refusal
from crane_ros.runconfig.scenario import parse_scenario, Scenario, scenario_to_dict

__all__ = [
    'ENGINES',
    'METRIC_COLUMNS',
    'CaseResult',
    'SimSetup',
    'case_metrics',
    'fault_code',
    'node_params',
    'run_case',
    'run_graph_case',
    'run_sim_case',
    'sim_bag',
    'sim_setup',
    'trim_bag',
    'worker_name',
]

ENGINES = ('simulate', 'graph')

_AX = ('x', 'y', 'psi')

#: Result columns of every case (units in the name), in CSV order.
METRIC_COLUMNS: tuple[str, ...] = (
    *(f'settling_{a}_s' for a in _AX),
    *(f'overshoot_{a}_pct' for a in _AX),
    *(f'final_error_{a}' for a in _AX),
    'swing_max_deg', 'swing_x_max_deg', 'swing_y_max_deg', 'swing_residual_deg',
    'delta_max_mm', 'delta_rms_mm',
    *(f'u_peak_{a}' for a in _AX),
    *(f'u_tv_{a}' for a in _AX),
    'graph_time_s', 'faults', 'fault_time_s',
)


@dataclasses.dataclass
class CaseResult:
    """Outcome of one case: ``status`` is ``ok``, a fault code, or ``error`` (an exception)."""

    status: str
    metrics: dict[str, float]
    fault: str = ''
    worker: str = ''
    wall_s: float = 0.0
    bag: str = ''


def worker_name() -> str:
    """The Dask worker's address inside a Dask worker, else ``host/pid``."""
    if 'distributed' in sys.modules:
        try:
            from distributed import get_worker
            return str(get_worker().address)
        except (ImportError, ValueError):
            pass
    return f'{socket.gethostname()}/{os.getpid()}'


def fault_code(text: str) -> str:
    """``'crane_controller: diverged: ...'`` -> ``'diverged'``."""
    parts = [p.strip() for p in str(text).split(':')]
    if len(parts) >= 2 and parts[0].startswith('crane_') and parts[1]:
        return parts[1]
    return parts[0] or 'fault'


# ----------------------------------------------------------------------------- parameters

def node_params(sc: Scenario) -> dict[str, dict[str, Any]]:
    """``{node: {param: value}}`` of a run of ``sc``: the graph's merged parameter file."""
    from crane_ros.launcher import graph

    merged = graph.build_params(sc, min_subscribers=0)
    return {n: dict(v.get('ros__parameters', {})) for n, v in merged.items()}


@dataclasses.dataclass
class SimSetup:
    """Everything a pure run of a scenario needs, built from the merged node parameters."""

    scenario: Scenario
    controller: Any                 # crane_ros.control.pipeline.Controller (fresh)
    plant: Any                      # crane_ros.plant.model.CraneParams of the plant
    x0: np.ndarray
    setpoints: list[tuple[float, dict[int, float]]]
    disturbance: Callable[[float], Sequence[float]] | None
    pulses: list[Any]
    tuner: Any | None               # crane_ros.control.fuzzy.FuzzyTuner (afbhsmc) or None
    substeps: int = 1
    plant_config: Any = None        # crane_ros.plant.simulator.PlantConfig (effort limit, ...)


def sim_setup(sc: Scenario) -> SimSetup:
    """Build the controller, plant model, tuner and pulses of ``sc`` from its run
    configuration (``sc.config``: the parameter classes the nodes are given)."""
    from crane_ros.control.fuzzy import FuzzyTuner
    from crane_ros.control.pipeline import Controller
    from crane_ros.control.simulate import DT
    from crane_ros.plant.disturbance import effort_at, schedule

    cfg = sc.config
    ctl = Controller(cfg.controller, cfg.gains, cfg.controller_model, lqr=cfg.lqr, dt=DT)
    x0 = np.concatenate([np.asarray(sc.initial_state, float),
                         np.asarray(sc.initial_velocity, float)])
    index = {j: i for i, j in enumerate(names.ACTUATED_JOINTS)}
    setpoints = [(s.t, {index[j]: v for j, v in s.targets}) for s in sc.setpoints]
    pulses = schedule(cfg.disturbance)

    def disturbance(t: float) -> Sequence[float]:
        return typing.cast(Sequence[float], effort_at(pulses, t))
    tuner = FuzzyTuner(cfg.tuner) if ctl.adaptive else None
    return SimSetup(sc, ctl, cfg.plant_model, x0, setpoints, disturbance if pulses else None,
                    pulses, tuner, cfg.plant.substeps, cfg.plant)


# ----------------------------------------------------------------------------- sim -> bag

def _topic(topic: str, msgtype: str, stamp: np.ndarray, names_: Sequence[str] = (),
           **fields: Any) -> Any:
    from crane_ros.bag.arrays import TopicData

    stamp = np.asarray(stamp, dtype=np.int64)
    return TopicData(topic, msgtype, stamp.copy(), stamp, tuple(names_), dict(fields))


def sim_bag(res: Any, sc: Scenario) -> Any:
    """A :class:`~crane_ros.bag.arrays.BagData` of a
    :class:`~crane_ros.control.simulate.SimResult`.

    Holds what a lock-step bag of the run would hold for the metrics: joint and swing states
    (stamp ``k`` ms), the applied efforts, the reference, the surfaces, the scenario's
    setpoints (stamped at their time) and the controller's answers to them on
    ``/crane/target`` (the full target: an axis no setpoint named yet holds its first
    position), and the fault text; log time = stamp (no latency).
    """
    from crane_ros.bag.arrays import BagData

    n = len(res.t)
    stamp = np.rint(np.asarray(res.t) * 1e9).astype(np.int64)
    act, sw = names.ACTUATED_JOINTS, names.SWING_JOINTS
    x = np.asarray(res.x).reshape(n, 12)
    topics = {
        names.TOPIC_JOINT_STATES: _topic(
            names.TOPIC_JOINT_STATES, 'sensor_msgs/msg/JointState', stamp, act,
            position=x[:, 0:3], velocity=x[:, 6:9], effort=np.asarray(res.u).reshape(n, 3)),
        names.TOPIC_SWING_STATES: _topic(
            names.TOPIC_SWING_STATES, 'sensor_msgs/msg/JointState', stamp, sw,
            position=x[:, 3:6], velocity=x[:, 9:12], effort=np.full((n, 3), math.nan)),
        names.TOPIC_EFFORT_COMMAND: _topic(
            names.TOPIC_EFFORT_COMMAND, 'sensor_msgs/msg/JointState', stamp, act,
            position=np.full((n, 3), math.nan), velocity=np.full((n, 3), math.nan),
            effort=np.asarray(res.u).reshape(n, 3)),
        names.TOPIC_REFERENCE: _topic(
            names.TOPIC_REFERENCE, 'sensor_msgs/msg/JointState', stamp, act,
            position=np.asarray(res.ref_pos).reshape(n, 3),
            velocity=np.asarray(res.ref_vel).reshape(n, 3), effort=np.full((n, 3), math.nan)),
        names.TOPIC_SURFACES: _topic(
            names.TOPIC_SURFACES, 'std_msgs/msg/Float64MultiArray', stamp,
            data=np.asarray(res.surfaces).reshape(n, 9)),
    }
    if sc.setpoints and n:
        pos = np.array([[s.as_dict.get(j, math.nan) for j in act] for s in sc.setpoints])
        sp_stamp = np.array([round(s.t * 1e9) for s in sc.setpoints], dtype=np.int64)
        topics[names.TOPIC_SETPOINT] = _topic(
            names.TOPIC_SETPOINT, 'sensor_msgs/msg/JointState', sp_stamp, act,
            position=pos, velocity=np.full(pos.shape, math.nan),
            effort=np.full(pos.shape, math.nan))
        # the controller's answer: the full target, an axis not named yet holding its
        # position of the first state (Controller.accepted_target)
        full = np.where(np.isnan(pos), math.nan, pos)
        held = x[0, 0:3].copy()
        for k in range(len(full)):
            held = np.where(np.isnan(full[k]), held, full[k])
            full[k] = held
        topics[names.TOPIC_TARGET] = _topic(
            names.TOPIC_TARGET, 'sensor_msgs/msg/JointState', sp_stamp, act,
            position=full, velocity=np.full(pos.shape, math.nan),
            effort=np.full(pos.shape, math.nan))
    if res.fault:
        t_f = round(float(res.fault_time or 0.0) * 1e9)
        topics[names.TOPIC_FAULT] = _topic(names.TOPIC_FAULT, 'std_msgs/msg/String',
                                           np.array([t_f]), text=[str(res.fault)])
    return BagData(Path('<simulation>'), topics, 0, {'scenario': scenario_to_dict(sc)})


# ----------------------------------------------------------------------------- metrics

def trim_bag(data: Any, t_end: float) -> Any:
    """A copy of a loaded bag without the messages stamped after ``t_end`` [s from t0].

    A graph runs a few steps past its duration while it stops; trimming both a bag and a
    simulation to the scenario's duration makes their figures comparable sample for sample.
    """
    from crane_ros.bag.arrays import BagData, TopicData

    limit = int(data.t0_ns) + round(t_end * 1e9)
    topics = {}
    for name, td in data.topics.items():
        keep = np.asarray(td.stamp) <= limit
        if keep.all():
            topics[name] = td
            continue
        fields = {k: ([v for v, ok in zip(arr, keep) if ok] if isinstance(arr, list)
                      else np.asarray(arr)[keep]) for k, arr in td.fields.items()}
        topics[name] = TopicData(td.topic, td.msgtype, td.log_time[keep], td.stamp[keep],
                                 td.names, fields)
    return BagData(data.path, topics, data.t0_ns, data.run_info, getattr(data, 'info', None))


def case_metrics(data: Any, t_end: float | None = None) -> dict[str, float]:
    """The sweep's figures of one run from its (loaded or simulated) bag.

    ``t_end`` [s]: ignore what was recorded after it (:func:`trim_bag`); the sweep passes the
    scenario's duration.

    Step figures, swing, delta and efforts come from :func:`crane_ros.metrics.run_metrics`;
    ``swing_max_deg`` is the spatial swing, the cable's angle from the vertical
    ``max arccos(cos theta_x cos theta_y)`` [deg] (:func:`crane_ros.metrics.spatial_swing`),
    ``swing_residual_deg`` the larger residual of the two axes from 1 s after the last axis
    settled; ``fault_time_s`` the time of the first fault (NaN: none).
    Settling times are NaN for an axis that never settles (or does not move).
    """
    out = dict.fromkeys(METRIC_COLUMNS, math.nan)
    if t_end is not None:
        data = trim_bag(data, t_end)
    out['fault_time_s'] = metrics.fault_time(data)
    js = data.get(names.TOPIC_JOINT_STATES)
    if js is None or len(js) < 2:
        out['faults'] = 0.0
        fault = data.get(names.TOPIC_FAULT)
        if fault is not None:
            out['faults'] = float(sum(not is_refusal(str(t)) for t in fault.fields['text']))
        return out
    rm = metrics.run_metrics(data)
    for a, j in zip(_AX, names.ACTUATED_JOINTS):
        m = rm.step.get(j)
        if m is not None:
            out[f'settling_{a}_s'] = m.settling_time
            out[f'overshoot_{a}_pct'] = m.overshoot_pct
            out[f'final_error_{a}'] = -m.steady_state_error
        out[f'u_peak_{a}'] = rm.input_peak.get(j, math.nan)
        out[f'u_tv_{a}'] = rm.input_tv.get(j, math.nan)
    sx, sy = names.SWING_JOINTS[:2]
    out['swing_x_max_deg'] = math.degrees(rm.swing_max.get(sx, math.nan))
    out['swing_y_max_deg'] = math.degrees(rm.swing_max.get(sy, math.nan))
    res = [v for v in rm.swing_residual.values() if math.isfinite(v)]
    out['swing_residual_deg'] = math.degrees(max(res)) if res else math.nan
    sw = data.get(names.TOPIC_SWING_STATES)
    if sw is not None and sx in sw.names and sy in sw.names:
        spatial = metrics.spatial_swing(sw.column('position', sx), sw.column('position', sy))
        out['swing_max_deg'] = math.degrees(float(np.nanmax(spatial)))
    out['delta_max_mm'] = 1e3 * rm.delta_max
    out['delta_rms_mm'] = 1e3 * rm.delta_rms
    out['graph_time_s'] = rm.duration_s
    out['faults'] = float(len(rm.faults))
    return {k: float(v) for k, v in out.items()}


# ----------------------------------------------------------------------------- engines

def run_sim_case(sc: Scenario) -> tuple[Any, Any]:
    """Run ``sc`` in the pure closed loop; returns ``(SimResult, BagData)``.

    ``SimResult.extra['law_cpu_ns']`` holds the thread CPU time of every call of the control
    law [ns], as :class:`crane_ros.control.runner.LawRunner` measures it around every law.
    """
    from crane_ros.control import simulate

    setup = sim_setup(sc)
    ctl = setup.controller
    if ctl.runner is not None:
        ctl.runner.keep_all_cpu_times()
    # the tuner runs as crane_fuzzy_tuner runs it: it joins state k with reference k and
    # the controller applies its lambda1 at step k + 1 (lock-step)
    res = simulate.simulate(ctl, setup.x0.tolist(), sc.duration,
                            setpoints=setup.setpoints, crane=setup.plant,
                            disturbance=setup.disturbance, tuner=setup.tuner,
                            substeps=setup.substeps, plant=setup.plant_config)
    cpu = list(ctl.runner.cpu_ns) if ctl.runner is not None else []
    res.extra['law_cpu_ns'] = np.asarray(cpu, dtype=np.int64)
    return res, sim_bag(res, sc)


def run_graph_case(sc: Scenario, out_dir: Path, *, timeout: float | None = None
                   ) -> tuple[str, Any, str]:
    """Run ``sc`` as a lock-step SIL graph with recording (``crane-sil run`` subprocess).

    The child picks its own free ``ROS_DOMAIN_ID`` (``ROS_DOMAIN_ID`` is removed from its
    environment). Returns ``(fault text or '', BagData or None, bag path)``.

    Raises
    ------
    RuntimeError
        If the run fails without a usable bag (the message has the tail of its output).
    """
    from crane_ros.analysis.report import ANALYSIS_TOPICS
    from crane_ros.bag.reader import bag_info, read_bag
    from crane_ros.launcher.graph import dump_yaml, executable

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    case_file = out_dir / 'case.yaml'
    case_file.write_text(dump_yaml(scenario_to_dict(sc.with_overrides(mode='lockstep'))),
                         encoding='utf-8')
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    argv = [*executable('crane-sil'), 'run', str(case_file), '--mode', 'lockstep',
            '--out', str(out_dir / 'runs'), '--progress', 'plain', '--no-analysis']
    try:
        proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout,
                              cwd=out_dir)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f'graph run timed out after {timeout} s') from None
    (out_dir / 'run.log').write_text(proc.stdout + proc.stderr, encoding='utf-8')
    bags = sorted((out_dir / 'runs').glob('*/bag'))
    if not bags:
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-5:]
        raise RuntimeError(f'crane-sil run exited {proc.returncode} without a bag: '
                           + ' | '.join(tail))
    bag = bags[-1]
    info = bag_info(bag)
    data = read_bag(bag, [t for t in ANALYSIS_TOPICS if t in info.topics])
    fault = data.get(names.TOPIC_FAULT)
    text = str(fault.fields['text'][0]) if fault is not None else ''
    if not text and proc.returncode != 0:
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-1:]
        text = f'crane_sil: exit_{proc.returncode}: {" ".join(tail)}'
    return text, data, str(bag)


def run_case(doc: Mapping[str, Any], engine: str = 'simulate', out_dir: str | None = None,
             timeout: float | None = None) -> CaseResult:
    """Run one scenario document and compute its figures; never raises for a bad run.

    Parameters
    ----------
    doc
        A scenario document (validated by :func:`crane_ros.runconfig.scenario.parse_scenario`).
    engine
        ``'simulate'`` (pure closed loop) or ``'graph'`` (lock-step SIL graph, bag kept).
    out_dir
        Graph engine: directory for the case file, the run directory and the bag.
    timeout
        Graph engine: wall-clock limit of the run [s].

    Returns
    -------
    CaseResult
        ``status`` ``'ok'``, the fault code (figures up to the fault), or ``'error'`` with
        the exception in ``fault``.
    """
    t0 = time.perf_counter()
    worker = worker_name()
    try:
        sc = parse_scenario(dict(doc), None)
        bag = ''
        if engine == 'simulate':
            res, data = run_sim_case(sc)
            fault = res.fault or ''
        elif engine == 'graph':
            if out_dir is None:
                raise ValueError('the graph engine needs out_dir')
            fault, data, bag = run_graph_case(sc, Path(out_dir), timeout=timeout)
        else:
            raise ValueError(f'unknown engine {engine!r} (engines: {", ".join(ENGINES)})')
        figures = case_metrics(data, sc.duration)
    except Exception as exc:  # a case that raises is a row, not a lost sweep
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return CaseResult('error', dict.fromkeys(METRIC_COLUMNS, math.nan), tb, worker,
                          time.perf_counter() - t0)
    return CaseResult(fault_code(fault) if fault else 'ok', figures, fault, worker,
                      time.perf_counter() - t0, bag)
