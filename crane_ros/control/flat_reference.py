"""Swing-aware reference (trajectory mode ``flat``, pure, no rclpy).

The payload's motion is planned within the limits (swing bound, velocity, effort) with
:class:`crane_ros.control.smooth_move.SmoothMove`; the trolley, bridge and drum references and the
swing references follow by differential flatness of the pendulum with the hoist's
time-varying cable length (:func:`flat_outputs`, :func:`flat_stretch`, in
:mod:`crane_ros.control.flat_outputs`). :class:`FlatReferenceGenerator` has the interface of
:class:`crane_ros.control.trajectory.ReferenceGenerator` plus :meth:`FlatReferenceGenerator.swing`;
:meth:`FlatReferenceGenerator.rows` samples both at many times at once (NumPy).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crane_ros.control.flat_brake import brake_coefficients as _brake_coefficients
from crane_ros.control.flat_brake import brake_duration as _brake_duration
from crane_ros.control.flat_brake import brake_shape as _brake_shape
from crane_ros.control.flat_brake import drum_brake_duration as _drum_brake_duration
from crane_ros.control.flat_brake import measured_load as _measured_load
from crane_ros.control.flat_brake import settle_shape as _settle_shape
from crane_ros.control.flat_brake import stop_shape as _stop_shape
from crane_ros.control.flat_outputs import (
    flat_output_rows,
    flat_outputs,
    flat_stretch,
    flat_stretch_rows,
)
from crane_ros.control.flat_replan import effort_cap, plan_axis, plan_pair, PolyMove, ramp_time
from crane_ros.control.smooth_move import (
    plan_smooth,
    S5_AT_PEAK_ACC,
    S5_PEAK_ACC,
    S5_PEAK_RATE,
    SmoothMove,
)

__all__ = ['FlatLimits', 'FlatReferenceGenerator', 'flat_outputs', 'flat_stretch']


@dataclass(frozen=True)
class FlatLimits:
    """What the swing-aware (``flat``) reference is computed from.

    Attributes
    ----------
    swing_limit
        Planned bound of the spatial swing ``hypot(thx, thy)`` [rad].
    effort_share
        Share of ``u_max`` the reference may use (the rest is left to the feedback) [-].
    u_max
        Actuator limits trolley [N], bridge [N], drum [N m].
    v_max, a_max
        Per-axis velocity / acceleration limits (the drum's ``a_max`` is used as is; the
        payload's acceleration comes from ``swing_limit``).
    m_t, m_b, m_c, r, dd, g, rho, eta_t, eta_b, J
        The controller's model of the crane (see :class:`crane_ros.plant.model.CraneParams`).
    tau_min
        Shortest acceleration ramp [s].
    throw_share
        Bound of the vertical acceleration of the load from a swing onset (the tangent point
        of the drum moves with the swing), as a share of ``g`` [-].
    """

    swing_limit: float
    effort_share: float
    u_max: tuple[float, float, float]
    v_max: tuple[float, float, float]
    a_max: tuple[float, float, float]
    m_t: float
    m_b: float
    m_c: float
    r: float
    dd: float
    g: float
    rho: float
    eta_t: float
    eta_b: float
    J: float = 180.0
    tau_min: float = 0.25
    throw_share: float = 0.1


class _Component:
    """One planned move: ``dist`` per axis times a normalised shape from 0 to 1.

    ``move`` (a normalised :class:`SmoothMove`, or a :class:`PolyMove` in absolute units:
    a re-plan from a moving state), or a closed-form ``shape`` over ``(t0, duration)``:
    ``'stop'`` (braking from a measured speed, restart) or ``'settle'`` (from rest with a
    given acceleration back to rest: the start from a stretched cable).
    """

    __slots__ = ('coef', 'dist', 'end', 'move', 'shape', 'window')

    def __init__(self, move: SmoothMove | PolyMove | None, dist: Sequence[float],
                 window: tuple[float, float] | None = None, shape: str = 'stop',
                 coef: Sequence[float] = ()):
        self.move = move
        self.dist = tuple(float(d) for d in dist)
        self.window = window    # (t0, duration) of a closed-form shape
        self.shape = shape
        self.coef = tuple(coef)   # 'brake': polynomial in u (metres), see _brake_shape
        self.end = sum(self.coef) if shape == 'brake' and window is not None else (
            move.end if move is not None else 1.0)

    @property
    def t_end(self) -> float:
        if self.window is not None:
            return self.window[0] + self.window[1]
        assert self.move is not None
        return self.move.t_end

    def sample(self, t: float) -> tuple[float, float, float, float, float]:
        if self.window is not None:
            t0, dur = self.window
            u = min(max((t - t0) / dur, 0.0), 1.0)
            if self.shape == 'brake':
                return _brake_shape(self.coef, u, dur)
            return (_stop_shape if self.shape == 'stop' else _settle_shape)(u, dur)
        assert self.move is not None
        return self.move.sample(t)

    def sample_many(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`sample` at every time of ``t``: shape ``(5, len(t))``."""
        if self.window is not None:
            t0, dur = self.window
            u = np.minimum(np.maximum((t - t0) / dur, 0.0), 1.0)
            if self.shape == 'brake':
                return np.array(_brake_shape(self.coef, u, dur))
            return np.array((_stop_shape if self.shape == 'stop' else _settle_shape)(u, dur))
        assert self.move is not None
        return self.move.sample_many(t)


class FlatReferenceGenerator:
    """Swing-aware references (trajectory mode ``flat``), same interface as
    :class:`ReferenceGenerator` plus :meth:`swing`.

    A setpoint plans the *payload*: the moving horizontal axes together on a straight line
    (so the spatial swing, not each axis's, is bounded), peak acceleration
    ``(g - r a_psi) tan(swing_limit)``, ramp time from the effort share (trolley/bridge force
    ``~ m_act l p''''/g + (m_c + m_act) p''`` within ``effort_share u_max``), the speed within
    ``v_max`` per axis; the drum with its own ``a_max``, ``v_max`` and ramps of one axial
    period. The trolley and bridge references follow from the payload plan and the drum plan
    by :func:`flat_outputs` (time-varying cable length), and the swing references
    (:meth:`swing`) go to the control law. A setpoint that arrives during a move of its group
    re-plans the group from its present state (:meth:`_replan_xy`, :meth:`_replan_drum`;
    :attr:`replan_moving`).
    """

    mode = 'flat'
    settle_fraction = 0.25
    """Duration of the start from a stretched cable, in axial periods."""

    def __init__(self, limits: FlatLimits):
        self.flat = limits
        self._base: list[float] | None = None
        self._comps: list[list[_Component]] = [[], [], []]   # per group: xy -> [0], psi -> [2]
        self._cache_t: float | None = None
        self._cache: tuple[list[float], list[float], list[float], list[float], list[float],
                           list[float]] | None = None

    @property
    def initialised(self) -> bool:
        """Whether :meth:`reset` has set a starting position."""
        return self._base is not None

    def reset(self, t: float, positions: Sequence[float], stretch: float = 0.0) -> None:
        """Hold ``positions`` from ``t`` on, from a cable stretched ``stretch`` [m] beyond the
        static stretch (the measured ``delta``).

        A stretched cable pulls the load up with ``rho delta / m_c``: the reference starts
        there (``delta_d(t) = delta q(u)``, a :func:`_settle_shape` of the cable plan) and the
        drum pays out the stretch while it relaxes, so the cable plan starts at the measured
        cable length (``psi_plan(t0) = psi + delta / r``) and the drum reference at the
        measured drum angle. A reference that starts at ``delta_d = 0`` asks the law to take
        the stretch out of the cable at a constant drum angle: the load rises by up to twice
        the stretch (1.3 cm of a 12.4 cm start-up cable for the paper's chi0).
        """
        self._base = [float(p) for p in positions]
        self._comps = [[], [], []]
        self._cache_t = None
        f = self.flat
        if stretch != 0.0 and math.isfinite(stretch):
            # a quarter axial period, longer where the drum's acceleration at the start,
            # 60 |delta| / (r dur^2), would ask more than effort_share u_max of the drum
            j_eff = f.J + f.m_c * f.r * f.r
            dur = max(self.settle_fraction * 2.0 * math.pi * math.sqrt(f.m_c / f.rho),
                      math.sqrt(60.0 * abs(stretch) * j_eff / (f.r * f.effort_share
                                                               * f.u_max[2])))
            self._base[2] += stretch / f.r
            # psi_plan''(t0) = -rho delta / (m_c r): flat_stretch gives delta_d(t0) = delta
            dist = -f.rho * stretch * dur * dur / (14.0 * f.m_c * f.r)
            self._comps[2].append(_Component(None, (0.0, 0.0, dist), (t, dur), 'settle'))

    @property
    def targets(self) -> tuple[float, ...]:
        """Current final targets of the axes."""
        assert self._base is not None, 'reset() first'
        out = list(self._base)
        for comps in self._comps:
            for c in comps:
                for i in range(3):
                    out[i] += c.dist[i] * c.end
        return tuple(out)

    def _fold(self, t: float) -> None:
        assert self._base is not None
        for comps in self._comps:
            for c in [c for c in comps if c.t_end <= t]:
                for i in range(3):
                    self._base[i] += c.dist[i] * c.end
                comps.remove(c)

    def _cable(self, t0: float, t1: float) -> float:
        """Longest planned cable [m] over ``[t0, t1]`` (drum plan, delta = 0)."""
        f = self.flat
        n = max(2, int((t1 - t0) / 0.1) + 1)
        psi = max(self._drum(t0 + (t1 - t0) * k / (n - 1))[0] for k in range(n))
        return f.dd + f.r * psi

    def _a_path(self, t0: float, t1: float) -> float:
        """Payload acceleration [m/s^2] that keeps the swing within ``swing_limit`` while the
        drum plan accelerates the load downwards by at most ``r psi''`` over ``[t0, t1]``."""
        f = self.flat
        n = max(2, int((t1 - t0) / 0.05) + 1)
        a_z = max(0.0, max(f.r * self._drum(t0 + (t1 - t0) * k / (n - 1))[2]
                           for k in range(n)))
        return (f.g - min(a_z, 0.5 * f.g)) * math.tan(f.swing_limit)

    def _plan_xy(self, t: float, dx: float, dy: float) -> _Component | None:
        f = self.flat
        dist = math.hypot(dx, dy)
        if dist <= 1e-12:
            return None
        # the load hangs at atan(a / (g - a_z)): a_z = r psi'' of the drum plan (already
        # planned) over the move's horizon, pass 1 with the drum's a_max
        a_path = self._a_path(t, t + 30.0)
        shares = (abs(dx) / dist, abs(dy) / dist)
        v_path = min(f.v_max[i] / shares[i] for i in range(2) if shares[i] > 1e-12)
        coef = 0.0    # squared ramp time per metre of cable (effort)
        lin = 0.0     # ramp time per metre of cable (trolley / bridge speed)
        for i, (m_act, eta) in enumerate(((f.m_t, f.eta_t), (f.m_t + f.m_b, f.eta_b))):
            if shares[i] <= 1e-12:
                continue
            budget = f.effort_share * f.u_max[i] - eta * f.v_max[i]
            a_i = a_path * shares[i]
            if (f.m_c + m_act) * a_i > 0.9 * budget:      # the effort, not the swing, binds
                a_path *= 0.9 * budget / ((f.m_c + m_act) * a_i)
                a_i = a_path * shares[i]
            room = budget - (f.m_c + m_act) * a_i * S5_AT_PEAK_ACC
            coef = max(coef, m_act * S5_PEAK_ACC * a_i / (f.g * room))
            # the trolley leads the load by l sin(thx): at the start and the end of a move
            # (load nearly at rest) it moves at about l thx' <= 0.8 v_max
            lin = max(lin, S5_PEAK_RATE * a_i / (f.g * 0.8 * f.v_max[i]))

        # the model's load hangs from the drum's tangent point, r from the axis: a trailing
        # swing lowers it by r sin(thx) at a constant cable length, so the swing onset throws
        # the load vertically by about r thx'' = r a_x S5''/(g tau^2): that and the tension
        # change it makes (m_c r thx'' / rho of stretch, which the drum must pay out) stay
        # within throw_share g (the first ramp on a short start-up cable)
        throw = math.sqrt(f.r * a_path * shares[0] * S5_PEAK_ACC / (f.throw_share * f.g * f.g))

        def tau(length: float) -> float:
            length = max(length, 0.0)    # a drum plan winding in past the end (restart)
            return max(f.tau_min, throw, math.sqrt(coef * length), lin * length)

        # pass 1: every ramp for the longest cable; pass 2: each ramp for the longest cable
        # around its own window (the windows move by less than the padding)
        horizon = self.moving_until(t) + 30.0
        move = plan_smooth(t, dist, a_path, v_path, tau(self._cable(t, horizon)))
        a_path = min(a_path, self._a_path(t, move.t_end + 0.5))
        move = plan_smooth(t, dist, a_path, v_path, tau(self._cable(t, horizon)))
        taus = [tau(self._cable(max(t, t0 - 0.5), t1 + 0.5)) for t0, t1 in move.ramp_windows()]
        if len(taus) == 4:
            move = plan_smooth(t, dist, a_path, v_path, taus)
        return _Component(move, (dx, dy, 0.0))

    def moving_until(self, t: float) -> float:
        """End of the last planned move (``t`` if none)."""
        return max([t] + [c.t_end for comps in self._comps for c in comps])

    def _plan_psi(self, t: float, dpsi: float) -> _Component | None:
        f = self.flat
        if abs(dpsi) <= 1e-12:
            return None
        tau = max(f.tau_min, 2.0 * math.pi * math.sqrt(f.m_c / f.rho))
        return _Component(plan_smooth(t, abs(dpsi), f.a_max[2], f.v_max[2], tau),
                          (0.0, 0.0, dpsi))

    def set_targets(self, t: float, targets: Mapping[int, float]) -> None:
        """Plan moves from ``t`` to ``targets`` (axis index -> position).

        A group (x-y or drum) that is moving at ``t`` is re-planned from its present value,
        rate, acceleration, jerk and snap to the new targets (:attr:`replan_moving`); a group
        at rest starts a move from its end point. Without re-planning, a move superposes on
        the running ones while fewer than :attr:`max_overlap` run in its group; otherwise the
        group's plan brakes from where it is at ``t`` (:meth:`_brake_group`) and the move
        starts once it is at rest. Superposition adds the accelerations: a target replaced
        3 s into a 15 m x 10 m move swung the load by 10.4 deg and overshot by 57 %.
        """
        assert self._base is not None, 'reset() first'
        self._fold(t)
        ends = self.targets
        d = [float(targets[i]) - ends[i] if i in targets else 0.0 for i in range(3)]
        goals = [ends[i] + d[i] for i in range(3)]
        replan_psi = abs(d[2]) > 1e-12 and self._running(t, 2)
        replan_xy = math.hypot(d[0], d[1]) > 1e-12 and self._running(t, 0)
        if replan_psi:
            self._replan_drum(t, goals[2])
        elif abs(d[2]) > 1e-12:
            t_psi = self._brake_group(t, 2) if self._crowded(t, 2) else t
            comp = self._plan_psi(t_psi, goals[2] - self.targets[2])
            if comp is not None:
                self._comps[2].append(comp)
        if replan_xy:
            self._replan_xy(t, goals)
        elif math.hypot(d[0], d[1]) > 1e-12:
            t_xy = self._brake_group(t, 0) if self._crowded(t, 0) else t
            ends = self.targets
            comp = self._plan_xy(t_xy, goals[0] - ends[0], goals[1] - ends[1])
            if comp is not None:
                self._comps[0].append(comp)
        self._cache_t = None

    replan_moving = True
    """Whether a target for a moving group re-plans it from its present state (False: the
    move superposes, :attr:`max_overlap`)."""

    def _running(self, t: float, group: int) -> bool:
        """Whether ``group`` re-plans at ``t``: a move or a brake of it runs (the settling of
        a stretched cable at the start is left to run: its drum moves superpose)."""
        return self.replan_moving and any(c.t_end > t and c.shape != 'settle'
                                          for c in self._comps[group])

    def _replan_drum(self, t: float, goal: float) -> None:
        """Replace the drum plan by one from its present state to ``goal`` at rest (a
        settling start that still runs goes on beside it)."""
        assert self._base is not None
        f = self.flat
        row = self._drum(t)
        settle = [c for c in self._comps[2] if c.shape == 'settle' and c.t_end > t]
        for c in settle:      # the new move takes the drum plan without them
            s = c.sample(t)
            row = [row[k] - c.dist[2] * s[k] for k in range(5)]
        self._base[2] = row[0]
        end = row[0] + sum(c.dist[2] * c.end for c in settle)
        tau = max(f.tau_min, 2.0 * math.pi * math.sqrt(f.m_c / f.rho))
        move = plan_axis(t, row[1:5], goal - end, f.a_max[2], f.v_max[2], tau)
        self._comps[2] = [*settle, _Component(move, (0.0, 0.0, 1.0))]

    def _replan_xy(self, t: float, goals: Sequence[float]) -> None:
        """Replace the payload plan by one from its present state (value to snap) to
        ``goals`` at rest: x and y share the swing bound's acceleration (``plan_pair``), the
        ramps as the straight-line plan sizes them on the longest planned cable."""
        assert self._base is not None
        f = self.flat
        rows = self._raw(t)
        self._base[0], self._base[1] = rows[0][0], rows[1][0]
        self._comps[0] = []
        a_lim = self._a_path(t, t + 30.0)
        cable = self._cable(t, self.moving_until(t) + 30.0)
        moves = plan_pair(t, [rows[0][1:5], rows[1][1:5]],
                          [goals[0] - rows[0][0], goals[1] - rows[1][0]], a_lim, f.v_max[:2],
                          lambda i, a_i: ramp_time(f, i, a_i, cable),
                          (effort_cap(f, 0), effort_cap(f, 1)))
        for i, move in enumerate(moves):
            if move is not None:
                dist = [0.0, 0.0, 0.0]
                dist[i] = 1.0
                self._comps[0].append(_Component(move, dist))

    max_overlap = 2
    """Moves that may run at once in a group before a new one brakes the plan first."""

    def _crowded(self, t: float, group: int) -> bool:
        running = [c for c in self._comps[group] if c.move is not None and c.t_end > t]
        return len(running) >= self.max_overlap

    def _brake_group(self, t: float, group: int) -> float:
        """Replace the plan of ``group`` (0: x-y payload, 2: drum) by a brake to rest from
        its value, rate, acceleration and jerk at ``t``; returns when it is at rest."""
        assert self._base is not None
        f = self.flat
        rows = self._raw(t)
        axes = (0, 1) if group == 0 else (2,)
        for i in axes:
            self._base[i] = rows[i][0]
        self._comps[group] = []
        if group == 0:
            dur = _brake_duration([rows[0][:4], rows[1][:4]], f, f.dd + f.r * rows[2][0])
        else:
            dur = _drum_brake_duration(rows[2][1:4], f)
        if dur <= 0.0:
            return t
        for i in axes:
            coef = _brake_coefficients(rows[i][1:4], dur)
            if any(c != 0.0 for c in coef):
                dist = [0.0, 0.0, 0.0]
                dist[i] = 1.0
                self._comps[group].append(_Component(None, dist, (t, dur), 'brake', coef))
        return t + dur

    def restart(self, t: float, positions: Sequence[float], velocities: Sequence[float],
                state: Sequence[float] | None = None) -> None:
        """Re-plan from the measured state (see :meth:`ReferenceGenerator.restart`).

        With the full ``state`` (12,): the payload plan starts at the measured *payload*
        (position, velocity, and the acceleration and jerk its swing angle and rate imply:
        ``thx_d = thx``, ``thx_d' = thx'`` at ``t``) and brakes to rest
        (:func:`_brake_shape`, duration such that the deceleration stays within the swing
        bound and the efforts within ``effort_share``); the drum plan starts at the measured
        cable and stops from its rate; the moves to the targets follow once everything is
        at rest. Without ``state``: as if the load hung still under the trolley.
        """
        assert self._base is not None, 'reset() first'
        targets = self.targets
        f = self.flat
        x = [float(v) for v in state] if state is not None else (
            [float(v) for v in positions] + [0.0] * 3 + [float(v) for v in velocities]
            + [0.0] * 3)
        load = _measured_load(x, f)
        self._base = [load[0][0], load[1][0], x[2] + x[3]]
        self._comps = [[], [], []]
        t_move = t
        dur = _brake_duration(load, f, f.dd + f.r * self._base[2])
        if dur > 0.0:
            for i in range(2):
                coef = _brake_coefficients(load[i][1:], dur)
                if any(c != 0.0 for c in coef):
                    dist = [0.0, 0.0, 0.0]
                    dist[i] = 1.0
                    self._comps[0].append(_Component(None, dist, (t, dur), 'brake', coef))
            t_move = t + dur
        v = max(-f.v_max[2], min(f.v_max[2], x[8] + x[9]))
        if abs(v) > 1e-9:
            # peak deceleration 2.1 |v| / dur; at least 4 tau_min: a slow drum stopped in
            # a few ms would jerk the cable plan (psi''' = -20 v / dur^2 tilts the swing)
            dur_psi = max(3.0 * abs(v) / f.a_max[2], 4.0 * f.tau_min)
            self._comps[2].append(_Component(None, (0.0, 0.0, v * dur_psi / 3.0),
                                             (t, dur_psi)))
            t_move = max(t_move, t + dur_psi)
        ends = self.targets
        comp = self._plan_psi(t_move, targets[2] - ends[2])
        if comp is not None:
            self._comps[2].append(comp)
        comp = self._plan_xy(t_move, targets[0] - ends[0], targets[1] - ends[1])
        if comp is not None:
            self._comps[0].append(comp)
        self._cache_t = None

    def _drum(self, t: float) -> list[float]:
        """:meth:`_raw`'s drum row from the drum's components only (restart 30 -> 9 ms)."""
        assert self._base is not None
        row = [self._base[2], 0.0, 0.0, 0.0, 0.0]
        for c in (c for c in self._comps[2] if c.dist[2] != 0.0):
            s = c.sample(t)
            for k in range(5):
                row[k] += c.dist[2] * s[k]
        return row

    def _raw(self, t: float) -> list[list[float]]:
        """Payload/drum plans per axis, 5 derivatives each (x, y; the drum's row: _drum)."""
        assert self._base is not None
        out = [[self._base[i], 0.0, 0.0, 0.0, 0.0] for i in range(2)]
        for comps in self._comps[:2]:
            for c in comps:
                s = c.sample(t)
                for i in range(2):
                    di = c.dist[i]
                    if di != 0.0:
                        row = out[i]
                        for k in range(5):
                            row[k] += di * s[k]
        return [*out, self._drum(t)]

    def _eval(self, t: float) -> tuple[list[float], list[float], list[float], list[float],
                                       list[float], list[float]]:
        if self._cache_t == t and self._cache is not None:
            return self._cache
        px, py, psi = self._raw(t)
        f = self.flat
        x, y, drum, thx, thy = flat_outputs(px, py, psi, f.r, f.dd, f.g)
        dl = flat_stretch(px, py, psi, f.r, f.g, f.m_c, f.rho)
        # the drum also takes up the stretch, so that the cable stays dd + r psi_plan
        drum = (drum[0] - dl[0] / f.r, drum[1] - dl[1] / f.r, drum[2] - dl[2] / f.r)
        res = ([x[0], y[0], drum[0]], [x[1], y[1], drum[1]], [x[2], y[2], drum[2]],
               [thx[0], thy[0], dl[0]], [thx[1], thy[1], dl[1]], [thx[2], thy[2], dl[2]])
        self._cache_t, self._cache = t, res
        return res

    def sample(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Return ``(position, velocity, acceleration)`` lists (3 each) at ``t``."""
        assert self._base is not None, 'reset() first'
        pos, vel, acc, _, _, _ = self._eval(t)
        return list(pos), list(vel), list(acc)

    def swing(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Reference ``(thx, thy, delta)``: values, rates, accelerations at ``t``."""
        assert self._base is not None, 'reset() first'
        _, _, _, th, thd, thdd = self._eval(t)
        return list(th), list(thd), list(thdd)

    def rows(self, times: ArrayLike) -> NDArray[np.float64]:
        """:meth:`sample` and :meth:`swing` at every time of ``times`` at once, shape
        ``(len(times), 18)``: position, velocity, acceleration (3 each), then the swing's
        values, rates and accelerations (3 each); the same arithmetic, vectorised."""
        assert self._base is not None, 'reset() first'
        t = np.asarray(times, dtype=np.float64)
        raw = np.zeros((3, 5, t.size))
        raw[:, 0] = np.array(self._base)[:, None]
        for comps in self._comps[:2]:
            for c in comps:
                s = c.sample_many(t)
                for i in range(2):
                    if c.dist[i] != 0.0:
                        raw[i] += c.dist[i] * s
        for c in (c for c in self._comps[2] if c.dist[2] != 0.0):
            raw[2] += c.dist[2] * c.sample_many(t)
        f = self.flat
        x, y, drum, thx, thy = flat_output_rows(raw[0], raw[1], raw[2], f.r, f.dd, f.g)
        dl = flat_stretch_rows(raw[0], raw[1], raw[2], f.r, f.g, f.m_c, f.rho)
        out = np.empty((t.size, 18))
        for k in range(3):        # the drum also takes up the stretch, as in _eval
            out[:, 3 * k:3 * k + 3] = np.stack((x[k], y[k], drum[k] - dl[k] / f.r), axis=1)
            out[:, 9 + 3 * k:12 + 3 * k] = np.stack((thx[k], thy[k], dl[k]), axis=1)
        return out

    def payload(self, t: float) -> list[list[float]]:
        """The payload and drum plans (5 derivatives per axis) at ``t`` (for analysis)."""
        return self._raw(t)

    def moving(self, t: float) -> bool:
        """Whether any planned move is still running at ``t``."""
        return any(t < c.t_end for comps in self._comps for c in comps)
