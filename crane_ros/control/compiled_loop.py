"""Run the segments between events of a :class:`ClosedLoop` in the compiled loop kernel.

:func:`crane_ros.control.simulate.simulate` asks :meth:`CompiledLoop.create` for a compiled runner
of its loop. There is one when the loop runs a built-in law (``bhsmc``, ``afbhsmc`` with the
fuzzy tuner, ``lqr``) without Python hooks and compiled kernels are available; anything else
(a user's law, a ``lambda1`` callable, ``CRANE_JIT=0``, a failed compile) gets None and
today's Python path, the reference the compiled loop is tested against.

The steps at events run through the Python objects (:meth:`ClosedLoop.step`): the first
step, a setpoint falling due or waiting for its re-plan slot, a disturbance edge, and any
step the kernel did not commit (a fault, a rejected ``lambda1``). Between them
:meth:`CompiledLoop.run` samples the reference of every step from the reference generator's
public ``sample`` / ``swing`` (and the disturbance callable, if any) into arrays, moves the
law's, tuner's and plant's state into arrays, runs
:func:`crane_ros.control.loop_kernel.run_steps` and moves the state back, so the next Python
step continues as if every step had been a Python one.

The payload estimate (``payload_estimation``, on by default) runs inside the kernel, per
step before the law as in :meth:`crane_ros.control.pipeline.Controller.step`, on the
estimator's own state array
(:attr:`crane_ros.control.payload_estimator.PayloadEstimator.state`). A step whose estimate
moves past the pipeline's ``model_update_tolerance`` is an event: the kernel stops before
it and Python runs it, which updates the law's model (``set_model``) and the flat
reference's mass as without compiled kernels; the next segment takes the updated model.

While the cable floor holds the trolley and bridge targets (``cable_floor.active``: a start
below the workspace's shortest cable, until the drum has paid out the clearance) every step
runs in Python: the release is decided per step from the estimates, and it is brief.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import time
from types import ModuleType

import numpy as np

from crane_ros.control import loop_kernel as lk_layout
from crane_ros.control.bhsmc import Bhsmc
from crane_ros.control.builtin import AfbhsmcLaw, BhsmcLaw, LqrLaw
from crane_ros.control.closed_loop import ClosedLoop, TunerKernel
from crane_ros.control.fuzzy import FuzzyTuner
from crane_ros.control.law_terms import LawOutput
from crane_ros.control.lqr import Lqr
from crane_ros.control.payload_estimator import N_CONST, N_EST
from crane_ros.plant import jit
from crane_ros.plant.model_kernel import kernel_params
from crane_ros.plant.simulator import DT_NS

__all__ = ['FIRST_CHUNK', 'MAX_CHUNK', 'MODULE', 'CompiledLoop', 'SegmentRows', 'fuzzy_array',
           'law_arrays', 'loop_kernel']

MODULE = 'crane_ros.control.loop_kernel'
DT = DT_NS * 1e-9

_BUILTIN = (BhsmcLaw, AfbhsmcLaw, LqrLaw)
_HOOKS = ('step', 'reset', 'restart', 'set_lambda1', 'surfaces')
#: Steps of the first kernel call of a segment, and the most of any (the chunks double).
FIRST_CHUNK, MAX_CHUNK = 64, 4096


def _probe(mod: ModuleType) -> None:
    """Compile :func:`run_steps` (or load it from the disk cache) with a zero-step call."""
    z = np.zeros
    mod.run_steps(0, z(12), z(14), z(3), 1, 1e-3, z((0, 3)), z((0, 18)), z(lk_layout.N_G),
                  z(14), z(lk_layout.N_STATE_ARRAY), z(2), z((2, 3, 15)), z(102),
                  z((0, 12)), z((0, 3)), z((0, 3)), z((0, 9)), z(lk_layout.N_EM), z(14),
                  z(N_CONST), z(N_EST))


def loop_kernel() -> ModuleType | None:
    """The compiled loop kernel module, or None (compiled kernels off or unavailable)."""
    return jit.load(MODULE, _probe)


def fuzzy_array(tuner: FuzzyTuner) -> np.ndarray:
    """The tuner's three fuzzy systems and output gains in the kernel's ``fz`` layout."""
    out: list[float] = []
    for system in tuner.systems:
        out += [system._k, system._inv_e, system._inv_r, *system.input_centres]
        for row in system.table:
            out += list(row)
    out += list(tuner._gain)
    return np.array(out, dtype=np.float64)


def law_arrays(law: Bhsmc | Lqr, adaptive: bool, bounds: tuple[Sequence[float],
               Sequence[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(g, grid, gains)`` of the kernel for ``law``: its gains and limits, LQR's schedule."""
    L = lk_layout
    g = np.zeros(L.N_G)
    g[L.G_UMAX:L.G_UMAX + 3] = law.u_max
    g[L.G_DIV], g[L.G_MAX_SWING], g[L.G_DT] = law.divergence_factor, law.max_swing, law.dt
    g[L.G_ADAPTIVE] = 1.0 if adaptive else 0.0
    g[L.G_LAM_LO:L.G_LAM_LO + 3], g[L.G_LAM_HI:L.G_LAM_HI + 3] = bounds
    if isinstance(law, Lqr):
        c = law.crane
        g[L.G_KIND] = L.KIND_LQR
        g[L.G_MX], g[L.G_MY], g[L.G_JPSI] = law.m_x, law.m_y, law.j_psi
        g[L.G_MC], g[L.G_G], g[L.G_R] = c.m_c, c.g, c.r
        return g, np.array(law.psi_grid), np.array(law.gains)
    gs = law.gains
    g[L.G_KIND] = L.KIND_BHSMC
    g[L.G_L1:L.G_L1 + 6], g[L.G_L2:L.G_L2 + 6] = law._l1, law._l2
    g[L.G_B1:L.G_B1 + 3], g[L.G_B2:L.G_B2 + 3] = law._b1, law._b2
    g[L.G_AL1:L.G_AL1 + 3], g[L.G_AL2:L.G_AL2 + 3] = gs.alpha1, gs.alpha2
    g[L.G_LAM1:L.G_LAM1 + 3], g[L.G_LAM2:L.G_LAM2 + 3] = gs.lambda1, gs.lambda2
    g[L.G_PHI:L.G_PHI + 3] = gs.phi
    g[L.G_OBS_TC] = law.observer_time_constant
    g[L.G_VARIANT] = L.VARIANT_PAPER if law.variant == 'paper' else L.VARIANT_SLOPE
    return g, np.zeros(2), np.zeros((2, 3, 15))


class SegmentRows:
    """The result rows :meth:`CompiledLoop.run` fills: state, command, demand, reference
    position and velocity, surfaces (the arrays of
    :class:`crane_ros.control.simulate.SimResult`)."""

    def __init__(self, xs: np.ndarray, us: np.ndarray, ds: np.ndarray, rp: np.ndarray,
                 rv: np.ndarray, sf: np.ndarray) -> None:
        self.xs, self.us, self.ds, self.rp, self.rv, self.sf = xs, us, ds, rp, rv, sf


class CompiledLoop:
    """The compiled runner of one :class:`ClosedLoop` (built by :meth:`create`)."""

    def __init__(self, loop: ClosedLoop, mod: ModuleType, law: Bhsmc | Lqr,
                 tuner: TunerKernel | None) -> None:
        self.loop = loop
        self.mod = mod
        self.law = law
        self.tuner = tuner
        ctl = loop.kernel.ctl
        self.ctl = ctl
        bounds = (loop.kernel.lam_lo, loop.kernel.lam_hi)
        self.g, self.grid, self.gains = law_arrays(law, tuner is not None, bounds)
        self.fz = fuzzy_array(tuner.tuner) if tuner is not None else np.zeros(102)
        self.steps = 0                      # steps run in the kernel
        self._no_estimator = (np.zeros(14), np.zeros(N_CONST), np.zeros(N_EST))

    @classmethod
    def create(cls, loop: ClosedLoop) -> CompiledLoop | None:
        """The compiled runner of ``loop``, or None (the loop takes the Python path)."""
        ctl = loop.kernel.ctl
        runner = ctl.runner
        if runner is None or type(runner.law) not in _BUILTIN:
            return None
        outer = runner.law
        if any(name in vars(outer) for name in _HOOKS):
            return None      # a hook replaced on the instance: only Python runs it
        law = outer.law      # type: ignore[attr-defined]
        if type(law) not in (Bhsmc, Lqr) or tuple(law.u_max) != runner.u_max:
            return None
        tuner = loop.tuner
        if runner.adaptive:
            if not isinstance(tuner, TunerKernel) or type(tuner.tuner) is not FuzzyTuner:
                return None
        elif tuner is not None:
            return None
        cfg = ctl.config
        if (cfg.resync_gap * 1e9 <= DT_NS or cfg.lambda1_timeout * 1e9 < DT_NS
                or ctl.dt != DT or law.dt != DT or not loop.plant.compiled):
            return None
        mod = loop_kernel()
        if mod is None:
            return None
        return cls(loop, mod, law, tuner if runner.adaptive else None)

    # ----------------------------------------------------------------- events
    def next_event(self) -> int:
        """Index of the next step that must run in Python (a setpoint, a re-plan slot, a
        disturbance edge); a large number if none is known."""
        ctl, sim = self.ctl, self.loop.plant
        stamps = [ctl.queue._heap[0][0]] if len(ctl.queue) else []
        if ctl._due:
            stamps.append(ctl._next_replan_ns)
        if sim._dist_times:
            stamps.append(sim._dist_times[0])
        if not stamps:
            return 1 << 62
        return max(0, -(-min(stamps) // DT_NS))

    def ready(self) -> bool:
        """Whether the loop is in the plain state the kernel continues from."""
        loop, kern, sim = self.loop, self.loop.kernel, self.loop.plant
        last = sim.stamp_ns - DT_NS
        if (loop.fault is not None or kern.fault_code is not None or kern.waiting is not None
                or sim.faulted is not None or sim.holding or kern.last_stamp != last
                or self.ctl._last_ns != last or kern._pending or self.ctl.cable_floor.active):
            return False
        if self.tuner is not None:
            lam = kern._lam_valid
            join = self.tuner.join
            if (lam is None or lam[0] != last or kern._lam_seen != last
                    or join.pending[0] or join.pending[1]):
                return False
        return True

    # ----------------------------------------------------------------- running
    def _references(self, k0: int, n: int) -> np.ndarray:
        """The reference rows of steps ``k0 .. k0 + n - 1`` (the reference's public API).

        Once no planned move runs (``moving(t)`` False, which stays so until the next
        re-plan, an event) the reference is at rest: that row is sampled once and repeated.
        """
        gen = self.ctl.reference
        times = (k0 + np.arange(n)) * DT_NS * 1e-9
        lo, hi = 0, n                 # first step at rest: binary search on moving(t)
        while lo < hi:
            mid = (lo + hi) // 2
            if gen.moving(float(times[mid])):
                lo = mid + 1
            else:
                hi = mid
        live = min(lo + 1, n)         # the moving steps and the first at rest, at once
        ref = np.empty((n, 18))
        ref[:live] = gen.rows(times[:live])
        if live < n:
            ref[live:] = ref[live - 1]
        return ref

    def run(self, k0: int, k1: int, rows: SegmentRows,
            disturbance: Callable[[float], Sequence[float]] | None = None) -> int:
        """Run steps ``k0 .. k1 - 1`` (the plant at ``k0``); the number committed.

        Fewer than ``k1 - k0``: the next step must run in Python (it faults, is unusual or
        updates the payload model). The kernel runs in chunks of :data:`FIRST_CHUNK`
        steps, doubling up to :data:`MAX_CHUNK`, each with its reference sampled just
        before it: a segment the payload estimate ends early samples few rows it never uses.
        """
        sim = self.loop.plant
        st = self._state_in()
        x = sim.x.copy()
        law = self.law
        if isinstance(law, Lqr):          # the payload estimate's model (set_model)
            L, c = lk_layout, law.crane
            self.g[L.G_MX], self.g[L.G_MY], self.g[L.G_JPSI] = law.m_x, law.m_y, law.j_psi
            self.g[L.G_MC], self.g[L.G_G], self.g[L.G_R] = c.m_c, c.g, c.r
        lk = kernel_params(law.params if isinstance(law, Bhsmc) else law.crane)
        em, ku, ec, es = self._estimator_in()
        done, cpu, chunk = 0, 0, FIRST_CHUNK
        last_dist = sim.disturbance
        while k0 + done < k1:
            a = k0 + done
            n = min(chunk, k1 - a)
            chunk = min(2 * chunk, MAX_CHUNK)
            ref = self._references(a, n)
            if disturbance is not None:
                dist = np.array([disturbance(k * DT) for k in range(a, a + n)],
                                dtype=np.float64)
            else:
                dist = np.tile(sim.disturbance, (n, 1))
            xs, us, ds, sf = (np.empty((n, 12)), np.empty((n, 3)), np.empty((n, 3)),
                              np.empty((n, 9)))
            cpu0 = time.thread_time_ns()
            got, _stop = self.mod.run_steps(
                n, x, sim._kp, sim.limit, sim.cfg.substeps, DT, dist, ref, self.g, lk, st,
                self.grid, self.gains, self.fz, xs, us, ds, sf, em, ku, ec, es)
            cpu += time.thread_time_ns() - cpu0
            if got:
                sl = slice(a, a + got)
                rows.xs[sl], rows.us[sl], rows.ds[sl] = xs[:got], us[:got], ds[:got]
                rows.sf[sl], rows.rp[sl], rows.rv[sl] = sf[:got], ref[:got, 0:3], ref[:got, 3:6]
                em[lk_layout.EM_U_PSI] = us[got - 1, 2]
                last_dist = dist[got - 1]
                done += got
            if got < n:
                break
        if done == 0:
            return 0
        sl = slice(k0, k0 + done)
        self._state_out(k0 + done - 1, x, rows.xs[k0 + done - 1], st, last_dist,
                        np.asarray(rows.us[sl]), np.asarray(rows.ds[sl]),
                        rows.sf[k0 + done - 1], cpu)
        self.steps += done
        return done

    def _estimator_in(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(em, ku, ec, es)`` of the kernel: the pipeline's payload estimate (its state
        array is updated in place, so the estimator object continues from the kernel's)."""
        ctl, payload = self.ctl, self.ctl.payload
        em = np.zeros(lk_layout.N_EM)
        if payload is None:
            return em, self._no_estimator[0], self._no_estimator[1], self._no_estimator[2]
        em[lk_layout.EM_ON] = 1.0
        em[lk_layout.EM_MODEL_MC] = ctl.model.m_c
        em[lk_layout.EM_TOL] = ctl.model_update_tolerance * ctl.crane.m_c
        em[lk_layout.EM_U_PSI] = ctl._u_psi
        return em, payload.unit_params, payload.constants, payload.state

    def _state_in(self) -> np.ndarray:
        """The law's (and tuner's) state in the kernel's ``st`` layout."""
        L = lk_layout
        st = np.zeros(L.N_STATE_ARRAY)
        law = self.law
        if isinstance(law, Lqr):
            st[L.S_LQR_INT:L.S_LQR_INT + 3] = law.integral
            return st
        st[L.S_INT_Z:L.S_INT_Z + 6], st[L.S_INT_XI:L.S_INT_XI + 6] = law.int_z, law.int_xi
        st[L.S_DIST:L.S_DIST + 3] = law.disturbance
        st[L.S_OBS_COUNT] = law._observations
        if law._prev is not None:
            s, m, nn, u = law._prev
            st[L.S_PREV_VALID] = 1.0
            st[L.S_PREV_S:L.S_PREV_S + 12] = s
            st[L.S_PREV_M:L.S_PREV_M + 36] = np.ravel(m)
            st[L.S_PREV_N:L.S_PREV_N + 6], st[L.S_PREV_U:L.S_PREV_U + 3] = nn, u
        lam = self.loop.kernel._lam_valid
        if self.tuner is not None and lam is not None:
            st[L.S_LAM:L.S_LAM + 3] = lam[1]
            st[L.S_LAM_VALID] = 1.0
        return st

    def _state_out(self, k_last: int, x: np.ndarray, x_last: np.ndarray, st: np.ndarray,
                   dist: np.ndarray, us: np.ndarray, ds: np.ndarray, surf: np.ndarray,
                   cpu_ns: int) -> None:
        """Put the state after step ``k_last`` back into the objects."""
        L = lk_layout
        kern, sim, ctl = self.loop.kernel, self.loop.plant, self.ctl
        stamp = k_last * DT_NS
        sim.x = x
        sim.k = k_last
        sim.set_command(stamp, us[-1].copy())
        sim.k = k_last + 1
        sim.disturbance = np.array(dist, dtype=np.float64)
        ctl._last_ns = stamp
        ctl._u_psi = float(us[-1][2])
        kern.last_stamp = stamp
        kern.last_x = x_last.tolist()
        runner = ctl.runner
        assert runner is not None
        n = len(us)
        runner.steps += n
        for i in range(3):
            runner.saturated_steps[i] += int(np.count_nonzero(us[:, i] != ds[:, i]))
        runner.cpu_ns.extend([cpu_ns // n] * n)
        law = self.law
        if isinstance(law, Lqr):
            law.integral = st[L.S_LQR_INT:L.S_LQR_INT + 3].tolist()
            return
        law.int_z = st[L.S_INT_Z:L.S_INT_Z + 6].tolist()
        law.int_xi = st[L.S_INT_XI:L.S_INT_XI + 6].tolist()
        law.disturbance = st[L.S_DIST:L.S_DIST + 3].tolist()
        law._observations = int(st[L.S_OBS_COUNT])
        if st[L.S_PREV_VALID]:
            m = st[L.S_PREV_M:L.S_PREV_M + 36].reshape(6, 6).tolist()
            law._prev = (st[L.S_PREV_S:L.S_PREV_S + 12].tolist(), m,
                         st[L.S_PREV_N:L.S_PREV_N + 6].tolist(),
                         st[L.S_PREV_U:L.S_PREV_U + 3].tolist())
        outer = runner.law
        if isinstance(outer, BhsmcLaw):
            d, u = ds[-1], us[-1]
            outer._out = LawOutput(
                u=(float(u[0]), float(u[1]), float(u[2])),
                demand=(float(d[0]), float(d[1]), float(d[2])),
                saturated=(bool(u[0] != d[0]), bool(u[1] != d[1]), bool(u[2] != d[2])),
                s1=(float(surf[0]), float(surf[1]), float(surf[2])),
                s2=(float(surf[3]), float(surf[4]), float(surf[5])),
                S=(float(surf[6]), float(surf[7]), float(surf[8])))
        if self.tuner is not None:
            lam = st[L.S_LAM:L.S_LAM + 3].tolist()
            kern._lam_valid = (stamp, (lam[0], lam[1], lam[2]))
            kern._lam_seen = stamp
            self.tuner.join.last = [stamp, stamp]

