"""BHSMC vs AFBHSMC on the paper's 5.1, 5.2 and 5.3 scenarios, in pure closed-loop simulation.

Runs :func:`crane_ros.control.simulate.simulate` (crane model + controller, 1 kHz, ZOH, lambda1
from
step k-1 applied at step k as in lock-step) for each scenario and variant, computes metrics
with :mod:`crane_ros.metrics`, and writes ``docs/study_afbhsmc.md`` (Markdown tables) and
``docs/study_afbhsmc_<scenario>.png``.

Variants:

* ``bhsmc``: fixed gains (the shipped ``tuned`` set).
* ``afbhsmc``: the paper's eq (46) (``afbhsmc_variant: paper``): the fuzzy lambda1 of
  Table 1 (``config/fuzzy_tuner.yaml`` sets) scales alpha1, alpha2 and lambda2 with it.
* ``afbhsmc-slope``: the controller's default tuner variant (``afbhsmc_variant: slope``):
  the fuzzy factor scales the slope L2 of the actuated first-layer surfaces.
* Beyond the paper (labelled ``X-``), script-local schedules (the controller is not changed;
  the script swaps ``crane_ros.control.bhsmc.scheduled_gains`` for the run):

  * ``X-ratio``: the fuzzy factor scales alpha2 only, i.e. it turns the sliding surface
    ``S = alpha1 s1 + alpha2 s2`` (more weight on the swing surface when the error diverges).
  * ``X-ratio-inv``: alpha2 divided by the factor (less weight on the swing surface).
  * ``X-ratio-0.1``, ``X-ratio-inv-0.1``: the same with the factor to the power +-0.1.
  * ``X-wide``: eq (46) with wider output sets (Z S B = 1, 4, 8) and 5x finer input scales,
    so that the tuner acts during most of the move.

Usage: ``python scripts/study_afbhsmc.py [--out docs] [--variants bhsmc,afbhsmc,...]
[--scenarios paper_5_1_step,...] [--duration S]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator, Sequence
import contextlib
import dataclasses
import math
from pathlib import Path
import sys
import time
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np
import yaml

from crane_ros import metrics
from crane_ros.analysis.plots import decimate
from crane_ros.contract.names import ACTUATED_JOINTS
from crane_ros.control import bhsmc, simulate
from crane_ros.control.bhsmc import BhsmcGains, GAIN_SETS
from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner
from crane_ros.parameters.fields import from_dict
from crane_ros.plant.disturbance import effort_at, Pulse
from crane_ros.runconfig.paths import config_file, scenario_file
from crane_ros.runconfig.scenario import load_scenario


@dataclasses.dataclass(frozen=True)
class Case:
    """A scenario file, optionally with a plant that differs from the controller's model."""

    key: str
    scenario: str
    label: str
    plant: dict[str, float] = dataclasses.field(default_factory=dict)


CASES = {c.key: c for c in (
    Case('5.1', 'paper_5_1_step', '5.1 set-point'),
    Case('5.2', 'paper_5_2_trapezoid', '5.2 trapezoid'),
    Case('5.3', 'paper_5_3_disturbed', '5.3 trapezoid + disturbance'),
    Case('X-5.3-m_c+30%', 'paper_5_3_disturbed',
         "beyond paper: 5.3 with the payload 30 % heavier than the controller's model",
         {'m_c': 6500.0}),
)}
AXES = ('x', 'y', 'psi')
UNITS = ('m', 'm', 'rad')


# ------------------------------------------------------------------------------- variants
@dataclasses.dataclass(frozen=True)
class Variant:
    """One controller variant of the study."""

    name: str
    description: str
    adaptive: bool
    fuzzy: dict[str, Any] = dataclasses.field(default_factory=dict)
    schedule: Callable[[BhsmcGains, Sequence[float]], tuple] | None = None
    beyond_paper: bool = False
    law_variant: str = 'paper'     # the controller's afbhsmc_variant


def _ratio_schedule(power: float):
    def schedule(g: BhsmcGains, lambda1: Sequence[float]):
        c = [float(lambda1[i]) / g.lambda1[i] for i in range(3)]
        a2 = tuple(g.alpha2[i] * c[i] ** power for i in range(3))
        return g.alpha1, a2, g.lambda1, g.lambda2
    return schedule


VARIANTS = {
    'bhsmc': Variant('bhsmc', 'BHSMC, fixed gains', adaptive=False),
    'afbhsmc': Variant('afbhsmc', 'AFBHSMC: Table 1 FLS, eq (46)', adaptive=True),
    'afbhsmc-slope': Variant('afbhsmc-slope', 'AFBHSMC default (slope): the FLS factor '
                             'scales the first-layer slope L2 of x, y, psi', adaptive=True,
                             law_variant='slope'),
    'X-ratio': Variant('X-ratio', 'beyond paper: FLS factor scales alpha2 only',
                       adaptive=True, schedule=_ratio_schedule(1.0), beyond_paper=True),
    'X-ratio-inv': Variant('X-ratio-inv', 'beyond paper: alpha2 divided by the FLS factor',
                           adaptive=True, schedule=_ratio_schedule(-1.0), beyond_paper=True),
    'X-ratio-0.1': Variant('X-ratio-0.1', 'beyond paper: alpha2 times c^0.1 (mild turn)',
                           adaptive=True, schedule=_ratio_schedule(0.1), beyond_paper=True),
    'X-ratio-inv-0.1': Variant('X-ratio-inv-0.1', 'beyond paper: alpha2 times c^-0.1',
                               adaptive=True, schedule=_ratio_schedule(-0.1),
                               beyond_paper=True),
    'X-wide': Variant('X-wide', 'beyond paper: eq (46), outputs 1/4/8, inputs 5x finer',
                      adaptive=True, beyond_paper=True,
                      fuzzy={'output_centres': (1.0, 4.0, 8.0), 'scale_factor': 0.2}),
}


@contextlib.contextmanager
def _patched_schedule(schedule) -> Iterator[None]:
    """Swap the law's (46) schedule for the duration of one run (script-local)."""
    if schedule is None:
        yield
        return
    original = bhsmc.scheduled_gains
    bhsmc.scheduled_gains = schedule
    try:
        yield
    finally:
        bhsmc.scheduled_gains = original


# ------------------------------------------------------------------------------- config
def _shipped_fuzzy(gains: BhsmcGains, overrides: dict[str, Any]) -> FuzzyParams:
    doc = yaml.safe_load(config_file('fuzzy_tuner.yaml').read_text())
    values = dict(doc['crane_fuzzy_tuner']['ros__parameters'])
    values = {k: v for k, v in values.items()
              if k in {f.name for f in dataclasses.fields(FuzzyParams)}}
    values['lambda1'] = list(gains.lambda1)
    overrides = dict(overrides)
    factor = overrides.pop('scale_factor', None)
    if factor is not None:
        values['error_scale'] = [v * factor for v in values['error_scale']]
        values['rate_scale'] = [v * factor for v in values['rate_scale']]
    values.update(overrides)
    return from_dict(FuzzyParams, values)


def _gains(gain_set: str) -> BhsmcGains:
    """The shipped gain set: config/gains_<set>.yaml (falls back to the module constant)."""
    base = GAIN_SETS[gain_set]
    try:
        doc = yaml.safe_load(config_file(f'gains_{gain_set}.yaml').read_text())
    except FileNotFoundError:
        return base
    values = dict(doc.get('crane_controller', {}).get('ros__parameters', {}))
    values.pop('gain_set', None)
    shared = (doc.get('/**') or {}).get('ros__parameters', {})
    if 'lambda1' in shared:
        values['lambda1'] = shared['lambda1']
    names = {f.name for f in dataclasses.fields(BhsmcGains)}
    return from_dict(BhsmcGains, {k: v for k, v in values.items() if k in names})


_INPUTS = ('crane_ros/control/bhsmc.py', 'crane_ros/control/bhsmc_gains.py',
           'crane_ros/control/law_terms.py',
           'crane_ros/control/pipeline.py', 'crane_ros/control/simulate.py',
           'crane_ros/plant/model.py', 'crane_ros/plant/_model_generated.py',
           'crane_ros/control/trajectory.py',
           'crane_ros/control/flat_reference.py', 'crane_ros/control/smooth_move.py',
           'crane_ros/control/fuzzy.py', 'config/gains_tuned.yaml', 'config/fuzzy_tuner.yaml',
           'config/controller.yaml', 'config/scenarios')


def _git_state() -> str:
    """HEAD and any uncommitted change to the study's inputs."""
    import subprocess
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=root, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--', *_INPUTS], cwd=root,
                               text=True, capture_output=True, check=True).stdout.split('\n')
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    changed = [line[3:] for line in dirty if line.strip()]
    return head + (f' + uncommitted {", ".join(changed)}' if changed else '')


# ------------------------------------------------------------------------------- one run
@dataclasses.dataclass
class Run:
    """A finished simulation with the tuner's output."""

    variant: Variant
    res: simulate.SimResult
    lam: np.ndarray            # (N, 3) lambda1 used at each step (nominal where fixed)
    nominal: tuple[float, float, float]
    pulses: list[Pulse]
    wall_s: float


def run_one(case: Case, variant: Variant, duration: float | None,
            gains: BhsmcGains | None = None) -> Run:
    sc = load_scenario(scenario_file(case.scenario))
    gains = gains if gains is not None else _gains(sc.controller.gain_set)
    kw = {'afbhsmc_variant': variant.law_variant} if variant.adaptive else {}
    ctl = simulate.make_controller('afbhsmc' if variant.adaptive else 'bhsmc', gains=gains,
                                   trajectory=sc.controller.trajectory, **kw)
    x0 = np.zeros(12)
    x0[:6] = sc.initial_state
    x0[6:] = sc.initial_velocity
    index = {j: i for i, j in enumerate(ACTUATED_JOINTS)}
    setpoints = [(s.t, {index[j]: v for j, v in s.targets}) for s in sc.setpoints]
    pulses = [Pulse(p.joint, p.start, p.width, p.amplitude) for p in sc.disturbance.pulses]
    dist = (lambda t: effort_at(pulses, t)) if pulses else None
    plant = dataclasses.replace(ctl.crane, **case.plant) if case.plant else None
    n = round((duration or sc.duration) / simulate.DT) + 1
    lam = np.tile(np.asarray(gains.lambda1, float), (n + 1, 1))
    tuner = FuzzyTuner(_shipped_fuzzy(gains, variant.fuzzy)) if variant.adaptive else None

    def tuner_fn(k: int, x: np.ndarray, ref_pos: list) -> tuple[float, float, float]:
        # simulate passes ref_pos only; the reference velocity of step k is resampled from
        # the (deterministic) generator at the same instant.
        _, ref_vel, _ = ctl.reference.sample(k * simulate.DT)
        out = tuner.step_from_states(x[:3], x[6:9], ref_pos, ref_vel)
        lam[k + 1] = out  # applies at step k + 1
        return out
    t0 = time.perf_counter()
    with _patched_schedule(variant.schedule):
        res = simulate.simulate(ctl, x0, (duration or sc.duration), setpoints=setpoints,
                                crane=plant, disturbance=dist,
                                lambda1=tuner_fn if tuner is not None else None)
    return Run(variant, res, lam[:len(res.t)], gains.lambda1, pulses,
               time.perf_counter() - t0)


# ------------------------------------------------------------------------------- metrics
def _segments(res: simulate.SimResult) -> list[tuple[float, float]]:
    """Time windows between reference changes (for settling after each change)."""
    moving = np.any(np.abs(np.diff(res.ref_pos, axis=0)) > 1e-12, axis=1)
    edges = np.flatnonzero(np.diff(moving.astype(int)) == -1) + 1  # reference stops
    return [(float(res.t[i]), float(res.t[-1])) for i in edges]


def run_metrics(run: Run, case: Case) -> dict[str, float]:
    """Flat metric dict of one run (keys carry the unit)."""
    r = run.res
    m: dict[str, float] = {}
    m['fault'] = 0.0 if r.fault is None else 1.0
    err = r.x[:, :3] - r.ref_pos
    if case.scenario == 'paper_5_1_step':
        targets = r.ref_pos[-1]
        for i, a in enumerate(AXES):
            sm = metrics.step_metrics(r.t, r.x[:, i], float(targets[i]))
            m[f'{a} overshoot [%]'] = sm.overshoot_pct
            m[f'{a} settling 2% [s]'] = sm.settling_time
    else:
        for i, a in enumerate(AXES):
            mx, rms = metrics.abs_stats(err[:, i])
            m[f'{a} tracking error max [{UNITS[i]}]'] = float(mx)
            m[f'{a} tracking error RMS [{UNITS[i]}]'] = float(rms)
    for i, a in enumerate(AXES):
        m[f'{a} final error [{UNITS[i]}]'] = float(abs(err[-1, i]))
    swing = np.degrees(r.x[:, 3:5])
    m['swing max [deg]'] = float(np.max(np.abs(swing)))
    m['swing RMS [deg]'] = float(np.sqrt(np.mean(np.sum(swing ** 2, axis=1))))
    m['swing final [deg]'] = float(np.max(np.abs(swing[-1])))
    m['delta max [mm]'] = 1e3 * float(np.max(np.abs(r.x[:, 5])))
    m['delta RMS [mm]'] = 1e3 * float(np.sqrt(np.mean(r.x[:, 5] ** 2)))
    tv = metrics.total_variation(r.u)
    for i, a in enumerate(('u_t [kN]', 'u_b [kN]', 'u_d [kN m]')):
        m[f'{a} total variation'] = float(tv[i]) * 1e-3
    sat = np.abs(r.u) >= np.asarray(r.u_max) * (1 - 1e-9)
    m['saturated steps [%]'] = 100.0 * float(np.mean(np.any(sat, axis=1)))
    norms = metrics.manhattan_norms(r.surfaces)
    c = run.lam / np.asarray(run.nominal)
    m['S 1-norm mean'] = float(np.mean(norms['S']))
    if run.variant.schedule is None:
        # Under (46) S = c S_nominal-surface: divide by c to compare with BHSMC.
        m['S / c 1-norm mean (S on the nominal scale)'] = float(
            np.mean(np.sum(np.abs(r.surfaces[:, 6:9]) / c, axis=1)))
    else:
        m['S / c 1-norm mean (S on the nominal scale)'] = math.nan
    m['s1 1-norm mean'] = float(np.mean(norms['s1']))
    m['lambda1/nominal max'] = float(np.max(c))
    m['lambda1/nominal min'] = float(np.min(c))
    active = np.any(c > 1.05, axis=1)
    m['steps with lambda1 > 1.05 nominal [%]'] = 100.0 * float(np.mean(active))
    return m


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return 'n/a'
    a = abs(v)
    if a != 0 and (a >= 1e5 or a < 1e-3):
        return f'{v:.2e}'
    return f'{v:.4g}'


def table(rows: dict[str, dict[str, float]]) -> str:
    labels = list(rows)
    keys = list(next(iter(rows.values())))
    out = ['| metric | ' + ' | '.join(labels) + ' |', '|---|' + '---|' * len(labels)]
    for k in keys:
        out.append(f'| {k} | ' + ' | '.join(_fmt(rows[lab].get(k, math.nan))
                                            for lab in labels) + ' |')
    return '\n'.join(out)


# ------------------------------------------------------------------------------- plots
COLORS = {'bhsmc': 'tab:red', 'afbhsmc': 'tab:blue', 'X-ratio': 'tab:green',
          'X-ratio-inv': 'tab:purple', 'X-wide': 'tab:orange', 'X-ratio-0.1': 'tab:olive',
          'X-ratio-inv-0.1': 'tab:cyan'}
STYLES = {'bhsmc': '--', 'afbhsmc': '-'}


def plot(runs: dict[str, Run], case: Case, path: Path) -> None:
    fig = Figure(figsize=(14, 13))
    FigureCanvasAgg(fig)
    axs = fig.subplots(5, 3)
    fig.suptitle(f'{case.label}: BHSMC (red dashed) vs AFBHSMC (blue) '
                 '[orange dotted: X-wide, beyond the paper]')
    for name, run in runs.items():
        r = run.res
        kw = dict(color=COLORS.get(name, 'k'), ls=STYLES.get(name, ':'), lw=1.0, label=name)
        for i in range(3):
            axs[0, i].plot(*decimate(r.t, r.x[:, i]), **kw)
            axs[1, i].plot(*decimate(r.t, r.x[:, i] - r.ref_pos[:, i]), **kw)
            lab = ('u_t [kN]', 'u_b [kN]', 'u_d [kN m]')[i]
            axs[3, i].plot(*decimate(r.t, r.u[:, i] * 1e-3), **kw)
            axs[3, i].set_ylabel(lab)
            axs[4, i].plot(*decimate(r.t, run.lam[:, i] / run.nominal[i]), **kw)
            axs[4, i].set_ylabel(f'{"abc"[i]} / nominal')
        axs[2, 0].plot(*decimate(r.t, np.degrees(r.x[:, 3])), **kw)
        axs[2, 1].plot(*decimate(r.t, np.degrees(r.x[:, 4])), **kw)
        axs[2, 2].plot(*decimate(r.t, 1e3 * r.x[:, 5]), **kw)
    ref = next(iter(runs.values())).res
    for i in range(3):
        axs[0, i].plot(*decimate(ref.t, ref.ref_pos[:, i]), color='k', lw=0.6, label='ref')
        axs[0, i].set_ylabel(f'{AXES[i]} [{UNITS[i]}]')
        axs[1, i].set_ylabel(f'e_{AXES[i]} [{UNITS[i]}]')
    axs[2, 0].set_ylabel('theta_x [deg]')
    axs[2, 1].set_ylabel('theta_y [deg]')
    axs[2, 2].set_ylabel('delta [mm]')
    for ax in axs.ravel():
        ax.grid(True, lw=0.3)
    for ax in axs[-1]:
        ax.set_xlabel('t [s]')
    axs[0, 0].legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=80)


def plot_zoom(runs: dict[str, Run], case: Case, path: Path, window: tuple[float, float]
              ) -> None:
    """Zoom on the differences: AFBHSMC minus BHSMC for the states and inputs."""
    if 'bhsmc' not in runs:
        return
    base = runs['bhsmc'].res
    fig = Figure(figsize=(12, 6))
    FigureCanvasAgg(fig)
    axs = fig.subplots(2, 3)
    fig.suptitle(f'{case.label}: difference to BHSMC (variant - BHSMC), eq (46) variants')
    for name, run in runs.items():
        if name == 'bhsmc' or run.variant.schedule is not None:
            continue  # eq (46) variants only: the surface-turning ones dwarf the differences
        r = run.res
        n = min(len(r.t), len(base.t))
        sel = (r.t[:n] >= window[0]) & (r.t[:n] <= window[1])
        kw = dict(color=COLORS.get(name, 'k'), lw=1.0, label=name)
        for i in range(3):
            axs[0, i].plot(r.t[:n][sel], (r.x[:n, i] - base.x[:n, i])[sel], **kw)
            axs[0, i].set_ylabel(f'd{AXES[i]} [{UNITS[i]}]')
        axs[1, 0].plot(r.t[:n][sel], np.degrees(r.x[:n, 3] - base.x[:n, 3])[sel], **kw)
        axs[1, 0].set_ylabel('d theta_x [deg]')
        axs[1, 1].plot(r.t[:n][sel], np.degrees(r.x[:n, 4] - base.x[:n, 4])[sel], **kw)
        axs[1, 1].set_ylabel('d theta_y [deg]')
        axs[1, 2].plot(r.t[:n][sel], 1e3 * (r.x[:n, 5] - base.x[:n, 5])[sel], **kw)
        axs[1, 2].set_ylabel('d delta [mm]')
    for ax in axs.ravel():
        ax.grid(True, lw=0.3)
        ax.set_xlabel('t [s]')
    axs[0, 0].legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=80)


# ------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', type=Path, default=Path(__file__).resolve().parent.parent / 'docs')
    ap.add_argument('--variants', default=','.join(VARIANTS))
    ap.add_argument('--cases', default=','.join(CASES), help='of ' + ', '.join(CASES))
    ap.add_argument('--duration', type=float, default=None, help='cut runs short [s]')
    args = ap.parse_args(argv)
    variants = [VARIANTS[v] for v in args.variants.split(',')]
    args.out.mkdir(parents=True, exist_ok=True)
    gains = _gains('tuned')  # one snapshot for the whole study (the scenarios all use it)
    tree = _git_state()
    sections = []
    for key in args.cases.split(','):
        case = CASES[key]
        runs: dict[str, Run] = {}
        for v in variants:
            run = run_one(case, v, args.duration, gains)
            runs[v.name] = run
            print(f'{key} {v.name}: {len(run.res.t)} steps in {run.wall_s:.1f} s'
                  f'{"" if run.res.fault is None else " FAULT " + run.res.fault}',
                  file=sys.stderr, flush=True)
        rows = {name: run_metrics(run, case) for name, run in runs.items()}
        stem = 'study_afbhsmc_' + key.replace('.', '_').replace('%', 'pct').replace('+', 'p')
        # plots: eq (46) variants without a fault (the surface-turning X-ratio* variants
        # swamp the figures; their numbers are in the table)
        ok = {n: r for n, r in runs.items()
              if r.res.fault is None and r.variant.schedule is None}
        if ok:
            plot(ok, case, args.out / f'{stem}.png')
            plot_zoom(ok, case, args.out / f'{stem}_diff.png',
                      (0.0, float(next(iter(ok.values())).res.t[-1])))
        faults = [f'- {n}: {r.res.fault} at {r.res.fault_time:.3f} s'
                  for n, r in runs.items() if r.res.fault]
        sections.append(f'### {case.label} (`{case.scenario}`)\n\n{table(rows)}\n\n'
                        + ('\n'.join(faults) + '\n\n' if faults else '')
                        + f'![{key}]({stem}.png)\n\n![{key} diff]({stem}_diff.png)\n')
    legend = '\n'.join(f'- `{v.name}`: {v.description}' for v in variants)
    shown = ('Gamma1', 'Gamma2', 'xi', 'alpha1', 'alpha2', 'lambda1', 'lambda2', 'phi')
    provenance = (f'Tree at start: `{tree}`. Gains (`tuned`): '
                  + '; '.join(f'{k} = {list(getattr(gains, k))}' for k in shown)
                  + f'. Fuzzy: {dataclasses.asdict(_shipped_fuzzy(gains, {}))}.')
    text = ('<!-- generated by scripts/study_afbhsmc.py; do not edit by hand -->\n'
            '# BHSMC vs AFBHSMC: pure-simulation study (generated)\n\n'
            'Summary and discussion: `fuzzy.md`, section "Study". Pure closed loop '
            '(`crane_ros.control.simulate`, 1 kHz, RK4, ZOH; lambda1 of step k-1 applies at '
            'step k), '
            'gain set `tuned`, fuzzy sets of `config/fuzzy_tuner.yaml`. `c` = lambda1 / '
            'nominal. Faulted runs stop at the fault; their metrics cover the run up to it. '
            'Plots show the variants that do not turn the surface (`bhsmc`, `afbhsmc`, '
            '`afbhsmc-slope`, `X-wide`).'
            '\n\n' + provenance + '\n\nVariants:\n\n' + legend + '\n\n'
            + '\n'.join(sections))
    (args.out / 'study_afbhsmc.md').write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
