"""The SIL's own share of a step with a user's Python law, this tree against another.

Per 1 ms step of :meth:`crane_ros.control.closed_loop.ClosedLoop.step` with a plugin law
(``file.py:Class``) through the real controller pipeline: state join, setpoint check,
``Reference`` built, the law runner's checks and saturation, the command handed to the
compiled plant kernel, bookkeeping. Four cases, the 5.1 step (10 m, 10 m, 15 rad) after
0.3 s of it:

- ``join + command + plant``: the controller pipeline replaced by one fixed answer, as the
  "SIL share" row of ``bench_kernels.py`` measures it (state join, command, plant);
- ``share``: the law answers a constant command at no cost (:class:`FreeLaw`) and the flat
  reference planner's maths is left out (its ``sample`` / ``swing`` return fixed lists, as
  a planner at zero cost): everything the SIL adds around a law's ``step``;
- ``share + flat planner``: the same with the real flat reference (``flat_reference.py``);
- ``pd_antisway``: ``examples/pd_antisway.py:PdAntiSway`` with the flat reference, the
  whole step.

Each measurement is a child process, timed in its CPU time (``time.thread_time``: the time
it waited for a core on a shared machine does not count) and in wall time; trees and cases
alternate round by round, medians are shown (compare within one table).

    python bench/bench_plugin_share.py [--old DIR] [--rounds 5] [--steps 3000]

``--old`` is a source tree holding another ``crane_ros`` package, e.g. one made with
``git archive <commit> | tar -x -C /tmp/old``; without it only this tree is measured.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import time

from _util import table
import numpy as np

HERE = Path(__file__).resolve()
ROOT = HERE.parent.parent
CASES = ('join + command + plant', 'share', 'share + flat planner', 'pd_antisway')


class FreeLaw:
    """A user's law at no cost: the holding command every step."""

    def __init__(self, model: object) -> None:
        self.u = (0.0, 0.0, float(model.holding_torque))  # type: ignore[attr-defined]

    def step(self, t: float, x: object, ref: object) -> tuple[float, float, float]:
        return self.u


class _Fixed:
    """The controller answering every state with one fixed output (no pipeline, no law)."""

    def __init__(self, ctl: object) -> None:
        from crane_ros.control.pipeline import StepOutput
        self._ctl = ctl
        u = (0.0, 0.0, float(ctl.model.holding_torque))  # type: ignore[attr-defined]
        self._out = StepOutput(u=u, demand=u, saturated=(False, False, False),
                               ref_pos=[0.0, 0.0, 15.0], ref_vel=[0.0, 0.0, 0.0],
                               s1=(0.0,) * 3, s2=(0.0,) * 3, S=(0.0,) * 3,
                               applied_setpoints=[])

    def __getattr__(self, name: str) -> object:
        return getattr(self._ctl, name)

    def step(self, t_ns: int, x: object, lambda1: object = None) -> object:
        return self._out


def _fixed_planner(gen: object) -> None:
    """Make the flat generator ``gen`` answer fixed lists (its planning still runs)."""
    from crane_ros.control.flat_reference import FlatReferenceGenerator

    class Fixed(FlatReferenceGenerator):
        def sample(self, t: float) -> tuple[list[float], list[float], list[float]]:
            return [1.0, 2.0, 3.0], [0.1, 0.2, 0.3], [0.01, 0.02, 0.03]

        def swing(self, t: float) -> tuple[list[float], list[float], list[float]]:
            return [0.001, 0.002, 0.01], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]

    gen.__class__ = Fixed


def child(case: str, steps: int) -> tuple[float, float]:
    """(CPU, wall) us per step of ``case`` in this process (``crane_ros`` from ``sys.path``)."""
    from crane_ros.control.closed_loop import ClosedLoop
    from crane_ros.control.simulate import make_controller, paper_initial_state
    from crane_ros.plant.simulator import PlantConfig, PlantSim

    law = (f'{ROOT / "examples" / "pd_antisway.py"}:PdAntiSway' if case == 'pd_antisway'
           else f'{HERE}:FreeLaw')
    ctl = make_controller(law)
    loop_ctl: object = ctl
    if case == 'join + command + plant':
        loop_ctl = _Fixed(ctl)
    if case == 'share':
        _fixed_planner(ctl.reference)
    x0 = paper_initial_state()
    sim = PlantSim(ctl.crane, PlantConfig(mode='lockstep', effort_limit=ctl.config.u_max,
                                          initial_state=tuple(x0[:6].tolist())))
    assert sim.compiled, 'compiled plant kernel unavailable'
    ctl.push_setpoint(0, {0: 10.0, 1: 10.0, 2: 15.0})
    loop = ClosedLoop(sim, loop_ctl)  # type: ignore[arg-type]
    step = loop.step
    for _ in range(300):
        step()
    t, w = time.thread_time(), time.perf_counter()
    for _ in range(steps):
        step()
    cpu, wall = time.thread_time() - t, time.perf_counter() - w
    assert loop.fault is None and sim.faulted is None, (loop.fault, sim.faulted)
    return cpu / steps * 1e6, wall / steps * 1e6


def _run_child(tree: Path, case: str, steps: int) -> tuple[float, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, str(HERE), '--child', case, '--steps', str(steps)],
                         env=env, check=True, capture_output=True, text=True).stdout
    cpu, wall = out.split()[-2:]
    return float(cpu), float(wall)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--old', type=Path, help='another source tree to compare with')
    ap.add_argument('--rounds', type=int, default=5, help='alternating rounds')
    ap.add_argument('--steps', type=int, default=3000, help='timed steps per measurement')
    ap.add_argument('--child', choices=CASES, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(*child(args.child, args.steps))
        return
    trees = {'this tree': ROOT}
    if args.old is not None:
        trees = {'old': args.old.resolve(), 'this tree': ROOT}
    for tree in trees.values():            # compile / load the kernels outside the timing
        _run_child(tree, 'share', 10)
    got: dict[tuple[str, str], list[tuple[float, float]]] = {
        (n, c): [] for n in trees for c in CASES}
    for _ in range(args.rounds):
        for case in CASES:
            for name, tree in trees.items():
                got[name, case].append(_run_child(tree, case, args.steps))
    print(f'machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; '
          f'{time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}; {args.rounds} rounds of '
          f'{args.steps} steps\n')
    for i, kind in enumerate(('CPU', 'wall')):
        rows = []
        for case in CASES:
            med = [float(np.median([v[i] for v in got[n, case]])) for n in trees]
            cells = ' | '.join(f'{m:.1f}' for m in med)
            ratio = f' | {med[0] / med[1]:.1f}x' if len(med) == 2 else ''
            rows.append(f'| {case} | {cells}{ratio} |')
        head = [f'{kind} us per step', *trees]
        head += ['old / this tree'] if len(trees) == 2 else []
        print(table(head, rows), '\n')

if __name__ == '__main__':
    main()
