"""Worked example of the bag API: rebuild the paper's Fig. 6 (Section 5.1) from a bag.

Positions x, y, psi against reference and setpoint, and the swing angles, from a recorded run:

    crane-sil run paper_5_1_step --out runs
    python scripts/fig_5_1_from_bag.py runs/paper_5_1_step-*/bag --out fig6.png

Everything comes from :func:`crane_ros.bag.load_bag`: one row per recorded state, signals
joined on the state stamps (``run.t``, ``run.x`` (N, 12), ``run.reference``, ``run.setpoint``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from crane_ros.bag import BagFormatError, load_bag


def figure_5_1(bag: Path, out: Path) -> Path:
    """Write the figure of ``bag`` to ``out`` (PNG) and return the path."""
    run = load_bag(bag)
    fig = Figure(figsize=(10, 6), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    fig.suptitle(f'{run.scenario or run.path.name}: {run.controller or "?"} (paper Fig. 6)')
    for i, label in enumerate(('x [m]', 'y [m]', 'psi [rad]')):
        ax = axes[0, i]
        ax.plot(run.t, run.x[:, i], label='state')
        ax.plot(run.t, run.reference[:, i], '--', label='reference')
        ax.step(run.t, run.setpoint[:, i], ':k', where='post', label='setpoint')
        ax.set_ylabel(label)
    for i, label in enumerate(('theta_x [deg]', 'theta_y [deg]')):
        axes[1, i].plot(run.t, run.x[:, 3 + i] * 180 / math.pi)
        axes[1, i].set_ylabel(label)
    axes[1, 2].plot(run.t, run.x[:, 5] * 1e3)
    axes[1, 2].set_ylabel('delta [mm]')
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.set_xlabel('t [s]')
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line: ``fig_5_1_from_bag.py BAG [--out PNG]``."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('bag', type=Path, help='bag directory (or run directory)')
    ap.add_argument('--out', type=Path, default=Path('fig_5_1.png'), help='PNG to write')
    args = ap.parse_args(argv)
    try:
        print(figure_5_1(args.bag, args.out))
    except BagFormatError as exc:        # refused input: exit 2, as crane-sil's
        print(f'{ap.prog}: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
