"""The closed loop's step kernel, free of rclpy: what the nodes run and what a study runs.

One step of the loop is: the plant steps (:class:`crane_ros.plant.simulator.PlantSim`: ZOH command,
stamped disturbance edges, watchdog, faults) and emits the state in two halves (joint and
swing states); :class:`ControlKernel` joins the halves by stamp, arbitrates lambda1 (the value
stamped k-1 for state k; in lock-step it waits for it, with a wall-time timeout and the
nominal gains as fallback; values outside the accepted bounds are ignored) and runs
:class:`crane_ros.control.pipeline.Controller`; :class:`TunerKernel` joins a state with the
reference that answered it and computes the next lambda1
(:class:`crane_ros.control.fuzzy.FuzzyTuner`).

The nodes (``crane_plant``, ``crane_controller``, ``crane_fuzzy_tuner``) only convert messages
and call these classes; :class:`ClosedLoop` wires the same classes together without any
middleware, in the order a lock-step graph runs them, and
:func:`crane_ros.control.simulate.simulate`
drives it. So a study and a lock-step graph run the same code and give the same states, bit
for bit (``test/test_kernel.py`` compares a lock-step graph's bag with ``simulate``).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
import math
import time
from typing import TypeVar

import numpy as np

from crane_ros.contract.decode import lambda1_vector, Rejected
from crane_ros.control.fuzzy import FuzzyTuner
from crane_ros.control.pipeline import Controller, ControllerFault, StepOutput
from crane_ros.plant.simulator import DT_NS, PlantSim, StepResult

__all__ = ['ClosedLoop', 'ControlKernel', 'LoopStep', 'StampJoin', 'TunerKernel']

Vec3 = tuple[float, float, float]
#: ``log(level, key, text)``: level ``'info'`` | ``'warning'``; key names a throttle class.
LogFn = Callable[[str, str, str], None]
Sample = tuple[Vec3, Vec3]
#: one half of a state: (positions, velocities) of the joint or the swing joints
Half = tuple[list[float], list[float]]
T = TypeVar('T')

_MAX_PENDING = 32


def _no_log(level: str, key: str, text: str) -> None:
    return None


class ControlKernel:
    """State join + lambda1 arbitration + :meth:`Controller.step` for one controller.

    Parameters
    ----------
    ctl
        The controller pipeline.
    lockstep
        Lock-step time (graph time from the plant): wait for lambda1 k-1; else real time
        (use the latest valid lambda1 not older than ``lambda1_timeout``).
    emit
        ``emit(stamp, out)``: called once per computed command.
    on_fault
        ``on_fault(code, text)``: a control-law fault; commanding stops for good.
    log
        ``log(level, key, text)`` for warnings and notes (the node throttles by key).
    lambda1_publishers
        Number of lambda1 publishers (a graph query in a node; a composed tuner counts 1).
    clock
        Wall clock [s] of the lambda1 wait.
    """

    def __init__(self, ctl: Controller, *, lockstep: bool,
                 emit: Callable[[int, StepOutput], None],
                 on_fault: Callable[[str, str], None] | None = None, log: LogFn = _no_log,
                 lambda1_publishers: Callable[[], int] = lambda: 1,
                 clock: Callable[[], float] = time.monotonic):
        self.ctl = ctl
        self.lockstep = lockstep
        self.emit = emit
        self.on_fault = on_fault or (lambda code, text: None)
        self.log = log
        self.lambda1_publishers = lambda1_publishers
        self.clock = clock
        self._adaptive = ctl.adaptive           # fixed with the law: read once, not per state
        self.nominal: Vec3 = tuple(ctl.gains.lambda1)  # type: ignore[assignment]
        self.lam_lo, self.lam_hi = ctl.config.lambda1_bounds(ctl.gains.lambda1)
        self.timeout = ctl.config.lambda1_timeout
        # state join: stamp -> [joint (pos, vel) | None, swing (pos, vel) | None]
        self._pending: OrderedDict[int, list[tuple[list[float], list[float]] | None]] = \
            OrderedDict()
        self.last_stamp: int | None = None     # stamp of the last state computed
        self.last_x: list[float] = []          # that state (12,)
        self.fault_code: str | None = None     # latched control-law fault
        self._lam_valid: tuple[int, Vec3] | None = None
        self._lam_seen = -1                    # stamp of the latest lambda1 (valid or not)
        self.waiting: tuple[int, list[float], float] | None = None  # (stamp, x, since)
        self._lam_stalled = False              # lock-step: the tuner missed lambda1_timeout
        self._nominal_since = False
        self.n_nominal_fallbacks = 0
        self.n_skipped = 0                     # states seen, never answered (a newer one was)

    # ----------------------------------------------------------------- states
    def add_half(self, side: int, stamp: int, pos: list[float], vel: list[float]) -> None:
        """Add the joint (``side`` 0) or swing (1) half of the state stamped ``stamp``.

        The state is computed once both halves are in; halves older than the last computed
        state are dropped (in real time with a warning). After a control-law fault nothing is
        joined (no state is answered any more).
        """
        if self.fault_code is not None:
            return
        entry = self._join(side, stamp, pos, vel)
        if entry is not None:
            joint, swing = entry
            assert joint is not None and swing is not None
            del self._pending[stamp]
            self._drop_older(stamp)
            self.add_state(stamp, joint[0] + swing[0] + joint[1] + swing[1])

    def add_halves(self, halves: Sequence[tuple[int, int, T]],
                   decode: Callable[[int, T], Half | None]) -> None:
        """Add a batch of halves ``(side, stamp, payload)`` queued at once (a backlog taken
        from the middleware in one go): answer only the newest complete state.

        The newest stamp whose joint and swing halves are both there (in the batch or pending
        from before) is computed; every older state seen (pending or in the batch) is dropped
        and counted in :attr:`n_skipped`: it could only be answered stale. Halves newer than
        it stay pending (the partner may be on its way). A state is always the two halves of
        one stamp. ``decode(side, payload)`` gives ``(pos, vel)`` or None (an invalid half,
        left out); only the halves that are kept are decoded, so a long backlog costs little.
        """
        if self.fault_code is not None:   # commanding stopped: nothing to answer or count
            return
        fresh = [h for h in halves if self._is_new(h[1])]
        have: tuple[set[int], set[int]] = (set(), set())
        for stamp, entry in self._pending.items():
            for side in (0, 1):
                if entry[side] is not None:
                    have[side].add(stamp)
        for side, stamp, _ in fresh:
            have[side].add(stamp)
        chosen: int | None = None
        for cand in sorted(have[0] & have[1], reverse=True):
            if all(self._decode_into(h, decode) for h in fresh if h[1] == cand):
                chosen = cand
                break
        for h in fresh:
            if chosen is None or h[1] > chosen:
                self._decode_into(h, decode)
        if chosen is None:
            return
        entry = self._pending.pop(chosen) if chosen in self._pending else [None, None]
        if entry[0] is None or entry[1] is None:   # evicted by a batch over _MAX_PENDING
            return
        self.n_skipped += len({h[1] for h in fresh if h[1] < chosen} - set(self._pending))
        self._drop_older(chosen)
        self.add_state(chosen, entry[0][0] + entry[1][0] + entry[0][1] + entry[1][1])

    def _decode_into(self, half: tuple[int, int, T],
                     decode: Callable[[int, T], Half | None]) -> bool:
        """Decode a half of a batch into the join; False if it is invalid."""
        side, stamp, payload = half
        entry = self._pending.get(stamp)
        if entry is not None and entry[side] is not None:
            return True
        value = decode(side, payload)
        if value is None:
            return False
        self._join(side, stamp, value[0], value[1])
        return True

    def _is_new(self, stamp: int) -> bool:
        """Whether a half stamped ``stamp`` can still be answered (newer than the last one
        computed); an older one is dropped, in real time with a warning."""
        if self.last_stamp is None or stamp > self.last_stamp:
            return True
        if stamp < self.last_stamp and not self.lockstep:
            self.log('warning', 'old', f'state stamped {stamp} ns older than the last '
                     f'computed one ({self.last_stamp} ns) ignored')
        return False

    def _join(self, side: int, stamp: int, pos: list[float], vel: list[float]
              ) -> list[tuple[list[float], list[float]] | None] | None:
        """Put a half into the join; the entry of ``stamp`` once both halves are in, else None.

        Halves not newer than the last computed state are dropped (in real time with a
        warning when older).
        """
        if not self._is_new(stamp):
            return None
        entry = self._pending.get(stamp)
        if entry is None:
            entry = [None, None]
            self._pending[stamp] = entry
            while len(self._pending) > _MAX_PENDING:
                self._pending.popitem(last=False)
                self.n_skipped += 1
        entry[side] = (pos, vel)
        return entry if entry[0] is not None and entry[1] is not None else None

    def _drop_older(self, stamp: int) -> None:
        """Forget the pending states older than ``stamp`` (counted as skipped)."""
        old = [s for s in self._pending if s < stamp]
        for s in old:
            del self._pending[s]
        self.n_skipped += len(old)

    def add_state(self, stamp: int, x: list[float]) -> None:
        """A complete state ``x`` (12,) stamped ``stamp``: compute now or wait for lambda1."""
        if self.fault_code is not None:
            return
        if self.waiting is not None:
            # a newer state overtook the one waiting for lambda1: answer it with what we have
            self._compute_waiting(reason='a newer state arrived')
        if not self._adaptive or self.last_stamp is None:
            self._compute(stamp, x, None)
            return
        lam = self._lambda1_for(stamp)
        if lam is not None or not self.lockstep:
            self._compute(stamp, x, lam if lam is not None else self._nominal(stamp))
            return
        if self._lam_stalled or (self._lam_seen >= 0 and self.lambda1_publishers() == 0):
            # The tuner left the graph, or it stalled beyond lambda1_timeout (also when it
            # never came): nominal gains at full speed until a lambda1 arrives again, instead
            # of a wall-clock wait at every step. Before the first lambda1 the kernel waits,
            # so a tuner discovered late does not change a lock-step run.
            self._compute(stamp, x, self._nominal(stamp))
            return
        self.waiting = (stamp, x, self.clock())

    def _compute(self, stamp: int, x: list[float], lam: Sequence[float] | None) -> None:
        self.last_stamp = stamp
        self.last_x = x
        try:
            out = self.ctl.step(stamp, x, lam)
        except ControllerFault as exc:
            self.fault_code = exc.code
            self.on_fault(exc.code, f'{exc.message}; commanding stopped at stamp {stamp} ns')
            return
        self.emit(stamp, out)

    # ----------------------------------------------------------------- lambda1
    def add_lambda1(self, stamp: int, values: Sequence[float]) -> None:
        """A lambda1 ``(a, b, c)`` stamped ``stamp`` (the state it was computed from)."""
        self._lam_seen = max(self._lam_seen, stamp)
        self._lam_stalled = False
        try:
            lam = lambda1_vector(values, self.lam_lo, self.lam_hi)
        except Rejected as exc:
            self.log('warning', 'lambda1', f'lambda1 ignored: {exc}')
        else:
            if self._lam_valid is None or stamp >= self._lam_valid[0]:
                self._lam_valid = (stamp, lam)
        if self.waiting is not None and self._lam_seen >= self._prev_stamp():
            self._compute_waiting()

    def poll(self) -> None:
        """Lock-step: answer a state that waited ``lambda1_timeout`` (wall) with nominal gains."""
        if self.waiting is not None and self.clock() - self.waiting[2] > self.timeout:
            self.expire()

    def expire(self) -> None:
        """Stop waiting for lambda1 now (as after the timeout) until a lambda1 arrives."""
        if self.waiting is not None:
            self._lam_stalled = True
            self._compute_waiting(reason='timeout')

    def _prev_stamp(self) -> int:
        return self.last_stamp if self.last_stamp is not None else -1

    def _lambda1_for(self, stamp: int) -> Vec3 | None:
        """lambda1 for the state at ``stamp`` (the one stamped k-1), or None (not yet)."""
        if self.lockstep:
            if self._lam_seen < self._prev_stamp():
                return None
            return self._fresh_lambda1(stamp) or self._nominal(stamp)
        return self._fresh_lambda1(stamp)

    def _fresh_lambda1(self, stamp: int) -> Vec3 | None:
        if self._lam_valid is None:
            return None
        lam_stamp, lam = self._lam_valid
        if stamp - lam_stamp > self.timeout * 1e9:
            return None
        if self._nominal_since:
            self._nominal_since = False
            self.log('info', 'lambda1', 'lambda1 is back: fuzzy-tuned gains in force')
        return lam

    def _nominal(self, stamp: int) -> Vec3:
        self.n_nominal_fallbacks += 1
        if not self._nominal_since:
            self._nominal_since = True
            self.log('warning', 'nominal', f'no valid lambda1 within lambda1_timeout '
                     f'{self.timeout} s at {stamp * 1e-9:.3f} s: nominal gains in force')
        return self.nominal

    def _compute_waiting(self, reason: str | None = None) -> None:
        assert self.waiting is not None
        stamp, x, _ = self.waiting
        self.waiting = None
        lam = self._fresh_lambda1(stamp) if reason is None else None
        self._compute(stamp, x, lam if lam is not None else self._nominal(stamp))


class StampJoin:
    """Join two in-order streams by integer stamp.

    ``add(side, stamp, value)`` returns ``(state, reference)`` when the partner with the same
    stamp is already there, else stores the value (at most ``max_pending`` per side, oldest
    dropped). Since each stream arrives in order, a match at stamp k discards everything
    older than k on both sides: those can never match.
    """

    def __init__(self, max_pending: int):
        self.max_pending = int(max_pending)
        self.pending: tuple[OrderedDict[int, Sample], OrderedDict[int, Sample]] = (
            OrderedDict(), OrderedDict())
        self.unmatched = 0
        self.last: list[int | None] = [None, None]

    def clear(self) -> None:
        """Forget everything pending (e.g. after the clock went back)."""
        self.unmatched += len(self.pending[0]) + len(self.pending[1])
        self.pending[0].clear()
        self.pending[1].clear()
        self.last = [None, None]

    def add(self, side: int, stamp: int, value: Sample) -> tuple[Sample, Sample] | None:
        """Add a state (``side`` 0) or a reference (``side`` 1); return a joined pair or None.

        Returns ``None`` also for a repeated stamp (once per state).
        """
        last = self.last[side]
        if last is not None and stamp <= last:
            if stamp == last:
                return None
            self.clear()  # the stream went back in time: a new run
        self.last[side] = stamp
        other = self.pending[1 - side]
        if stamp in other:
            partner = other.pop(stamp)
            self._drop_older(stamp)
            return (value, partner) if side == 0 else (partner, value)
        mine = self.pending[side]
        mine[stamp] = value
        while len(mine) > self.max_pending:
            mine.popitem(last=False)
            self.unmatched += 1
        return None

    def _drop_older(self, stamp: int) -> None:
        for buf in self.pending:
            while buf and next(iter(buf)) < stamp:
                buf.popitem(last=False)
                self.unmatched += 1


class TunerKernel:
    """The fuzzy tuner's step: join state k with reference k, lambda1 k (finite) or None.

    Parameters
    ----------
    tuner
        The fuzzy system.
    max_pending
        Unmatched samples kept per side.
    log
        ``log(level, key, text)``.
    """

    def __init__(self, tuner: FuzzyTuner, max_pending: int = 64, log: LogFn = _no_log):
        self.tuner = tuner
        self.join = StampJoin(max_pending)
        self.log = log

    def add(self, side: int, stamp: int, sample: Sample) -> Vec3 | None:
        """A state (``side`` 0: actuated positions, velocities) or a reference (1)."""
        pair = self.join.add(side, stamp, sample)
        if pair is None:
            return None
        (pos, vel), (ref_pos, ref_vel) = pair
        try:
            a, b, c = self.tuner.step_from_states(pos, vel, ref_pos, ref_vel)
        except ValueError as exc:  # cannot happen after validation; never publish garbage
            self.log('warning', 'compute', f'lambda1 not computed: {exc}')
            return None
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            self.log('warning', 'compute', f'lambda1 not finite ({a}, {b}, {c}); not published')
            return None
        return a, b, c


def state_sample(x: Sequence[float]) -> Sample:
    """The tuner's view of a state (12,): actuated positions and velocities."""
    return (float(x[0]), float(x[1]), float(x[2])), (float(x[6]), float(x[7]), float(x[8]))


class LoopStep:
    """What one :meth:`ClosedLoop.step` produced (state k, the command answering it)."""

    __slots__ = ('fault', 'out', 'plant', 'stamp', 'x')

    def __init__(self, stamp: int, x: np.ndarray, out: StepOutput | None,
                 plant: StepResult | None, fault: str | None) -> None:
        self.stamp = stamp
        self.x = x
        self.out = out
        self.plant = plant
        self.fault = fault


class ClosedLoop:
    """Plant + controller (+ tuner) in the order of a lock-step graph, no middleware.

    Per step k: the controller answers state k (stamp ``k * 1 ms``) with the lambda1 stamped
    k-1; the tuner computes lambda1 k from state k and reference k; the plant holds the
    command over ``[t_k, t_k+1)`` with the disturbance edges whose stamp has come.

    Parameters
    ----------
    plant
        The plant (its ``cfg.mode`` is not used here).
    controller
        A fresh controller.
    tuner
        Optional tuner kernel (afbhsmc); or ``lambda1(k, x, ref_pos) -> (a, b, c) | None``.
    log
        ``log(level, key, text)`` of the controller kernel.
    """

    def __init__(self, plant: PlantSim, controller: Controller,
                 tuner: TunerKernel | Callable[[int, np.ndarray, list[float]],
                                               Sequence[float] | None] | None = None,
                 log: LogFn = _no_log):
        self.plant = plant
        self.tuner = tuner
        self._out: StepOutput | None = None
        self.fault: str | None = None
        self.kernel = ControlKernel(controller, lockstep=tuner is not None,
                                    emit=self._emit, on_fault=self._on_fault, log=log)

    def _emit(self, stamp: int, out: StepOutput) -> None:
        self._out = out

    def _on_fault(self, code: str, text: str) -> None:
        self.fault = f'crane_controller: {code}: {text}'

    def step(self) -> LoopStep:
        """Answer the current state, feed the tuner, advance the plant one step."""
        sim = self.plant
        kernel = self.kernel
        x = sim.x
        stamp = sim.k * DT_NS                  # sim.stamp_ns
        self._out = None
        xl = x.tolist()
        kernel.add_state(stamp, xl)
        if kernel.waiting is not None:         # the tuner published nothing for k-1
            kernel.expire()
        out = self._out
        if out is None:
            return LoopStep(stamp, x, None, None, self.fault)
        tuner = self.tuner
        if tuner is None:
            lam = None
        elif isinstance(tuner, TunerKernel):
            tuner.add(0, stamp, state_sample(xl))
            lam = tuner.add(1, stamp, ((out.ref_pos[0], out.ref_pos[1], out.ref_pos[2]),
                                       (out.ref_vel[0], out.ref_vel[1], out.ref_vel[2])))
        else:
            lam = tuner(stamp // DT_NS, x, out.ref_pos)
        if lam is not None:
            kernel.add_lambda1(stamp, lam)
        sim.set_command(stamp, out.u)          # the plant takes its own float64 copy
        res = sim.advance(command_fresh=True)
        return LoopStep(stamp, x, out, res,
                        None if res.fault is None else f'crane_plant: {res.fault}')
