"""A recorded run as arrays joined on the state stamps: the bag API for your own scripts.

:func:`load_bag` reads a bag with :func:`crane_ros.bag.reader.read_bag` (the one reader) and
aligns every contract topic on the stamps of ``/crane/joint_states``: one row per recorded
state, ``x`` the plant state (N, 12) as in :mod:`crane_ros.plant.model`, commands and references
matched on equal stamps (NaN where a state got none), setpoints, disturbance and lambda1 held
(zero-order hold) from their stamps on. With pandas installed, :meth:`RunArrays.frames` gives
one ``DataFrame`` per topic and :meth:`RunArrays.dataframe` the joined table.

Example
-------
>>> from crane_ros.bag import load_bag
>>> run = load_bag('runs/paper_5_1_step-.../bag')          # doctest: +SKIP
>>> run.t.shape, run.x.shape, run.controller, run.scenario  # doctest: +SKIP
((20001,), (20001, 12), 'afbhsmc', 'paper_5_1_step')

The run's parameters come from the run info embedded in the bag (:func:`run_parameter`,
:func:`effort_limits`, :func:`initial_target`), so a bag alone explains its run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from crane_ros.bag.arrays import BagData, hold, join_on_stamp, TopicData
from crane_ros.bag.metadata import BagFormatError
from crane_ros.bag.reader import bag_info, read_bag
from crane_ros.contract import names

__all__ = [
    'STATE_COLUMNS',
    'TOPIC_TARGET',
    'RunArrays',
    'controller_name',
    'crane_params',
    'disturbance_windows',
    'effort_limits',
    'initial_target',
    'load_bag',
    'payload_path',
    'run_parameter',
    'scenario_name',
    'setpoint_steps',
]

#: Columns of :attr:`RunArrays.x`: positions then velocities (``crane_ros.plant.model`` order).
STATE_COLUMNS: tuple[str, ...] = tuple(
    list(names.ACTUATED_JOINTS) + list(names.SWING_JOINTS)
    + [f'{j}_dot' for j in names.ACTUATED_JOINTS + names.SWING_JOINTS])

#: The controller's accepted target (``sensor_msgs/JointState``, added to the contract this
#: round); used when a bag has it, never required.
TOPIC_TARGET = getattr(names, 'TOPIC_TARGET', '/crane/target')


# ------------------------------------------------------------------------------ run info

def run_parameter(run_info: Mapping[str, Any], node: str, name: str) -> Any:
    """A parameter of ``node`` (``crane_plant``, ...) from a bag's run info, else ``None``."""
    params = run_info.get('parameters')
    if not isinstance(params, Mapping):
        return None
    section = params.get(node)
    if not isinstance(section, Mapping):
        return None
    values = section.get('ros__parameters', section)
    return values.get(name) if isinstance(values, Mapping) else None


def _triple(value: Any) -> tuple[float, float, float] | None:
    try:
        v = [float(a) for a in value]
    except (TypeError, ValueError):
        return None
    if len(v) != 3 or not all(np.isfinite(v)):
        return None
    return (v[0], v[1], v[2])


def effort_limits(run_info: Mapping[str, Any]) -> tuple[float, float, float] | None:
    """Saturation limits [N, N, N m]: the tighter of the plant's ``effort_limit`` and the
    controller's ``u_max`` (``None`` if the run info names neither)."""
    lims = [t for t in (_triple(run_parameter(run_info, 'crane_plant', 'effort_limit')),
                        _triple(run_parameter(run_info, 'crane_controller', 'u_max')))
            if t is not None]
    if not lims:
        return None
    a = np.min(np.abs(np.asarray(lims)), axis=0)
    return (float(a[0]), float(a[1]), float(a[2]))


def initial_target(run_info: Mapping[str, Any]) -> tuple[float, float, float] | None:
    """The t = 0 target (x, y, psi): the controller's ``initial_target``, else the first
    setpoint at t = 0 of the scenario (joints it leaves out keep the initial state)."""
    t = _triple(run_parameter(run_info, 'crane_controller', 'initial_target'))
    if t is not None:
        return t
    sc = run_info.get('scenario')
    if not isinstance(sc, Mapping):
        return None
    sps = sc.get('setpoints') or []
    first = sps[0] if sps and isinstance(sps[0], Mapping) else None
    if first is None or float(first.get('t', 1.0)) > 0.0:
        return None
    chi0 = list(sc.get('initial_state') or [0.0, 0.0, 0.0])
    out = []
    for i, j in enumerate(names.ACTUATED_JOINTS):
        short = next((k for k, v in names.JOINT_ALIASES.items() if v == j and k in first), j)
        value = first.get(j, first.get(short, chi0[i] if i < len(chi0) else np.nan))
        try:
            out.append(float(value))
        except (TypeError, ValueError):
            return None
    return _triple(out)


def scenario_name(run_info: Mapping[str, Any]) -> str:
    """The scenario's name from the run info ('' if unknown)."""
    sc = run_info.get('scenario')
    if isinstance(sc, Mapping):
        return str(sc.get('name') or '')
    return str(sc) if isinstance(sc, str) else ''


def controller_name(run_info: Mapping[str, Any]) -> str:
    """``afbhsmc``/``bhsmc``/``lqr`` (with ``/paper`` for the paper's gain set; '' unknown)."""
    ctype = run_parameter(run_info, 'crane_controller', 'controller_type')
    gains = run_parameter(run_info, 'crane_controller', 'gain_set')
    sc = run_info.get('scenario')
    if ctype is None and isinstance(sc, Mapping) and isinstance(sc.get('controller'), Mapping):
        ctype = sc['controller'].get('type')
        gains = gains or sc['controller'].get('gain_set')
    if not ctype:
        return ''
    return f'{ctype}/{gains}' if gains and gains != 'tuned' and ctype != 'lqr' else str(ctype)


def crane_params(run_info: Mapping[str, Any]) -> Any:
    """The plant's :class:`crane_ros.plant.model.CraneParams` of the run (defaults where the run
    info has none or refuses them)."""
    import dataclasses as dc
    import typing

    from crane_ros.parameters.fields import from_dict, ParameterError, unset_to_none
    from crane_ros.plant.model import CraneParams

    hints = typing.get_type_hints(CraneParams)
    values = {}
    for f in dc.fields(CraneParams):
        v = run_parameter(run_info, 'crane_plant', f.name) if f.init else None
        if v is not None:
            values[f.name] = unset_to_none(hints[f.name], v)
    try:
        return from_dict(CraneParams, values, strict=False)
    except (ParameterError, TypeError, ValueError):
        return CraneParams()


def payload_path(run: RunArrays) -> np.ndarray:
    """(N, 3) payload position [m] (z down): ``/crane/payload`` where recorded, else from the
    state by the model's kinematics (eqs (2)-(4))."""
    from crane_ros.plant.model import payload_position

    out = np.array(run.payload, dtype=float, copy=True)
    missing = ~np.isfinite(out).all(axis=1) & np.isfinite(run.x[:, :6]).all(axis=1)
    if missing.any():
        p = crane_params(run.run_info)
        out[missing] = [payload_position(q, p) for q in run.x[missing, :6]]
    return out


# ------------------------------------------------------------------------------ topic helpers

def setpoint_steps(data: BagData, run_info: Mapping[str, Any] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Target changes ``(stamps [ns] (K,), values (K, 3))`` from t = 0 on.

    From ``/crane/target`` where the bag has it, else ``/crane/setpoint``; a row 0 stamped at
    the first state holds the run info's initial target when no message is stamped that early.
    NaN in a row: that joint keeps its previous target.
    """
    info = data.run_info if run_info is None else run_info
    stamps: list[int] = []
    rows: list[Sequence[float]] = []
    for topic in (TOPIC_TARGET, names.TOPIC_SETPOINT):
        td = data.get(topic)
        if td is None or td.msgtype != 'sensor_msgs/msg/JointState':
            continue
        cols = [td.column('position', j) if j in td.names else np.full(len(td), np.nan)
                for j in names.ACTUATED_JOINTS]
        mat = np.column_stack(cols)
        keep = np.isfinite(mat).any(axis=1)
        stamps, rows = list(td.stamp[keep]), list(mat[keep])
        if stamps:
            break
    first = data.t0_ns
    init = initial_target(info)
    if init is not None and (not stamps or min(stamps) > first):
        stamps.insert(0, first)
        rows.insert(0, init)
    if not stamps:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    order = np.argsort(np.asarray(stamps, np.int64), kind='stable')
    st = np.maximum(np.asarray(stamps, np.int64)[order], first)
    return st, np.asarray(rows, float)[order]


def disturbance_windows(data: BagData) -> dict[str, list[tuple[float, float]]]:
    """Joint -> ``[(t_on, t_off), ...]`` [s since t0] where its disturbance is non-zero.

    Built from the ``/crane/disturbance`` edges; a window still open at the end closes at the
    last state.
    """
    d = data.get(names.TOPIC_DISTURBANCE)
    out: dict[str, list[tuple[float, float]]] = {j: [] for j in names.ACTUATED_JOINTS}
    if d is None:
        return out
    js = data.get(names.TOPIC_JOINT_STATES)
    t_end = float(data.t(names.TOPIC_JOINT_STATES)[-1]) if js is not None else float(
        data.t(names.TOPIC_DISTURBANCE)[-1])
    order = np.argsort(d.stamp, kind='stable')
    t = ((d.stamp - data.t0_ns) * 1e-9)[order]
    for j in names.ACTUATED_JOINTS:
        if j not in d.names:
            continue
        col = d.column('effort', j)[order]
        on: float | None = None
        for tk, v in zip(t, col):
            if not np.isfinite(v):
                continue
            if v != 0.0 and on is None:
                on = max(float(tk), 0.0)
            elif v == 0.0 and on is not None:
                out[j].append((on, float(tk)))
                on = None
        if on is not None:
            out[j].append((on, t_end))
    return out


# ------------------------------------------------------------------------------ the dataset

@dataclasses.dataclass
class RunArrays:
    """One recorded run, every signal on the state stamps (row ``k`` = state ``k``).

    Attributes
    ----------
    path
        The bag directory.
    stamp, t
        int64 header stamps [ns] of ``/crane/joint_states`` and seconds since the first.
    x
        (N, 12) plant state: x, y, psi, thx, thy, delta, then their rates
        (:data:`STATE_COLUMNS`; swing columns NaN where a stamp has no swing state).
    u
        (N, 3) command answering each state [N, N, N m] (NaN: none recorded).
    u_applied
        (N, 3) effort the plant applied (``joint_states.effort``, after limits).
    reference, reference_velocity
        (N, 3) reference of the actuated joints (NaN: none).
    setpoint
        (N, 3) target in force (held; from ``/crane/target``, ``/crane/setpoint`` or the run
        info's initial target).
    lambda1
        (N, 3) fuzzy-tuned ``a, b, c`` in force (NaN without a tuner).
    disturbance
        (N, 3) disturbance effort in force (0 before the first edge).
    payload
        (N, 3) payload position [m], z down (NaN: none).
    surfaces
        (N, 9) s1, s2, S (NaN: none).
    faults
        ``(t [s], text)`` of every ``/crane/fault`` message.
    run_info
        Scenario, parameters, version embedded in the bag.
    scenario, controller
        Names from the run info ('' if unknown).
    effort_limit
        Saturation limits (:func:`effort_limits`) or ``None``.
    topics
        The per-topic arrays (:class:`crane_ros.bag.arrays.BagData`).
    """

    path: Path
    stamp: np.ndarray
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    reference: np.ndarray
    reference_velocity: np.ndarray
    setpoint: np.ndarray
    lambda1: np.ndarray
    disturbance: np.ndarray
    payload: np.ndarray
    surfaces: np.ndarray
    faults: list[tuple[float, str]]
    run_info: dict[str, Any]
    scenario: str
    controller: str
    effort_limit: tuple[float, float, float] | None
    topics: BagData

    def __len__(self) -> int:
        return int(self.stamp.shape[0])

    # BagData's accessors, so code written for the per-topic form keeps working
    def __getitem__(self, topic: str) -> TopicData:
        return self.topics[topic]

    def get(self, topic: str) -> TopicData | None:
        """The topic's per-topic arrays, or None if it has no messages."""
        return self.topics.get(topic)

    @property
    def t0_ns(self) -> int:
        """Stamp [ns] of ``t = 0``."""
        return self.topics.t0_ns

    def columns(self) -> dict[str, np.ndarray]:
        """Every joined signal as a flat column: ``t``, ``trolley_x``, ..., ``u_trolley_x``."""
        act = names.ACTUATED_JOINTS
        cols: dict[str, np.ndarray] = {'t': self.t, 'stamp_ns': self.stamp}
        cols.update({c: self.x[:, i] for i, c in enumerate(STATE_COLUMNS)})
        for prefix, arr, labels in (
                ('u', self.u, act), ('u_applied', self.u_applied, act),
                ('reference', self.reference, act),
                ('reference_velocity', self.reference_velocity, act),
                ('setpoint', self.setpoint, act), ('lambda1', self.lambda1, ('a', 'b', 'c')),
                ('disturbance', self.disturbance, act),
                ('payload', self.payload, ('x', 'y', 'z'))):
            cols.update({f'{prefix}_{lab}': arr[:, i] for i, lab in enumerate(labels)})
        for i in range(self.surfaces.shape[1]):
            cols[f'surface_{i}'] = self.surfaces[:, i]
        return cols

    def dataframe(self) -> Any:
        """The joined signals as a ``pandas.DataFrame`` indexed by ``t`` (needs pandas)."""
        pd = _pandas()
        return pd.DataFrame(self.columns()).set_index('t')

    def frames(self) -> dict[str, Any]:
        """One ``pandas.DataFrame`` per non-empty topic: ``log_time_ns, stamp_ns, t`` and
        one column per value (``position_trolley_x``, ``point_0``, ``text``, ...)."""
        pd = _pandas()
        out = {}
        for topic, td in self.topics.topics.items():
            if not len(td):
                continue
            cols: dict[str, Any] = {'log_time_ns': td.log_time, 'stamp_ns': td.stamp,
                                    't': (td.stamp - self.t0_ns) * 1e-9}
            for field, arr in td.fields.items():
                if field == 'text':
                    cols['text'] = list(arr)
                elif isinstance(arr, np.ndarray) and arr.ndim == 2:
                    labels = list(td.names) if td.msgtype.endswith('JointState') else []
                    for i in range(arr.shape[1]):
                        cols[f'{field}_{labels[i] if i < len(labels) else i}'] = arr[:, i]
                elif isinstance(arr, np.ndarray):
                    cols[field] = arr
            out[topic] = pd.DataFrame(cols)
        return out


def _pandas() -> Any:
    try:
        import pandas
    except ImportError:
        raise ImportError('RunArrays.frames()/dataframe() need pandas: pip install pandas') \
            from None
    return pandas


def _matched(td: TopicData | None, stamps: np.ndarray, field: str, joints: Sequence[str]
             ) -> np.ndarray:
    """Rows of ``td.<field>[:, joints]`` at equal stamps (NaN where absent)."""
    out = np.full((len(stamps), len(joints)), np.nan)
    if td is None or field not in td.fields:
        return out
    ia, ib = join_on_stamp(stamps, td.stamp)
    for c, j in enumerate(joints):
        if j in td.names:
            out[ia, c] = td.column(field, j)[ib]
    return out


def _held(td: TopicData | None, stamps: np.ndarray, field: str, joints: Sequence[str],
          initial: float | Sequence[float] = np.nan) -> np.ndarray:
    if td is None or field not in td.fields:
        out: np.ndarray = np.broadcast_to(np.asarray(initial, float),
                                          (len(stamps), len(joints))).copy()
        return out
    cols = [td.column(field, j) if j in td.names else np.full(len(td), np.nan) for j in joints]
    return np.asarray(hold(td.stamp, np.column_stack(cols), stamps, np.asarray(initial, float)))


def load_bag(bag: Path | str, *, topics: Sequence[str] | None = None) -> RunArrays:
    """Load a recorded run as arrays joined on the state stamps.

    Parameters
    ----------
    bag
        Bag directory, its ``.mcap`` file, or a run directory holding ``bag/``.
    topics
        Topics to read (default: every recorded topic with an array form).

    Returns
    -------
    RunArrays
        One row per ``/crane/joint_states`` message.

    Raises
    ------
    crane_ros.bag.metadata.BagFormatError
        For a missing, truncated or corrupted bag, or one without ``/crane/joint_states``.
    """
    bag = Path(bag)
    if bag.is_dir() and not any(bag.glob('*.mcap')) and (bag / 'bag').is_dir():
        bag = bag / 'bag'
    info = bag_info(bag)
    wanted = [t for t in (topics or info.topics) if t in info.topics
              and info.topics[t] != 'visualization_msgs/msg/MarkerArray']
    data = read_bag(bag, wanted)
    js = data.get(names.TOPIC_JOINT_STATES)
    if js is None:
        raise BagFormatError(f'{info.path}: no {names.TOPIC_JOINT_STATES} messages: the bag '
                             f'holds no states (topics: {", ".join(info.topics) or "none"})')
    order = np.argsort(js.stamp, kind='stable')
    stamp = js.stamp[order]
    keep = np.concatenate([[True], np.diff(stamp) > 0]) if len(stamp) else np.zeros(0, bool)
    stamp = stamp[keep]
    act, sw = names.ACTUATED_JOINTS, names.SWING_JOINTS
    x = np.full((len(stamp), 12), np.nan)
    x[:, 0:3] = _matched(js, stamp, 'position', act)
    x[:, 6:9] = _matched(js, stamp, 'velocity', act)
    swing = data.get(names.TOPIC_SWING_STATES)
    x[:, 3:6] = _matched(swing, stamp, 'position', sw)
    x[:, 9:12] = _matched(swing, stamp, 'velocity', sw)
    cmd = data.get(names.TOPIC_EFFORT_COMMAND)
    ref = data.get(names.TOPIC_REFERENCE)
    sp_stamps, sp_rows = setpoint_steps(data)
    setpoint = (np.asarray(hold(sp_stamps, sp_rows, stamp)) if len(sp_stamps)
                else np.full((len(stamp), 3), np.nan))
    lam = data.get(names.TOPIC_LAMBDA1)
    lambda1 = np.full((len(stamp), 3), np.nan)
    if lam is not None and 'vector' in lam.fields:
        lambda1 = np.asarray(hold(lam.stamp, lam.fields['vector'], stamp))
    payload = np.full((len(stamp), 3), np.nan)
    pl = data.get(names.TOPIC_PAYLOAD)
    if pl is not None and 'point' in pl.fields:
        ia, ib = join_on_stamp(stamp, pl.stamp)
        payload[ia] = pl.fields['point'][ib]
    surfaces = np.full((len(stamp), 9), np.nan)
    s = data.get(names.TOPIC_SURFACES)
    if s is not None and s.fields.get('data') is not None and s.fields['data'].ndim == 2 \
            and s.fields['data'].shape[1] == 9:
        ia, ib = join_on_stamp(stamp, s.stamp)
        surfaces[ia] = s.fields['data'][ib]
    f = data.get(names.TOPIC_FAULT)
    faults = [] if f is None else [(float((st - data.t0_ns) * 1e-9), str(txt))
                                   for st, txt in zip(f.stamp, f.fields.get('text', []))]
    return RunArrays(
        path=data.path, stamp=stamp, t=(stamp - data.t0_ns) * 1e-9, x=x,
        u=_matched(cmd, stamp, 'effort', act), u_applied=_matched(js, stamp, 'effort', act),
        reference=_matched(ref, stamp, 'position', act),
        reference_velocity=_matched(ref, stamp, 'velocity', act), setpoint=setpoint,
        lambda1=lambda1,
        disturbance=_held(data.get(names.TOPIC_DISTURBANCE), stamp, 'effort', act, 0.0),
        payload=payload, surfaces=surfaces, faults=faults, run_info=dict(data.run_info),
        scenario=scenario_name(data.run_info), controller=controller_name(data.run_info),
        effort_limit=effort_limits(data.run_info), topics=data)
