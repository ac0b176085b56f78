#!/usr/bin/env python3
"""Run the benchmarks and fill their tables into ``docs/performance.md``.

One entry point: the step costs are measured here in process; the component benchmarks
(``bench_model``, ``bench_plant``, ``bench_controller``, ``bench_fuzzy``, ``bench_recorder``,
``bench_analysis``) and the graph benchmarks (``bench_graph``, and ``bench_graph --targets``
for the target table quiet and with one core busy) run as child processes and their tables
are copied.

The page is prose with named blocks: each table goes between ``<!-- BEGIN table:NAME -->``
and ``<!-- END table:NAME -->`` (names: ``machine``, ``targets``, ``steps``, the component
names, ``graph``, ``graph-priority``, ``sil-targets``). Only the blocks of the benchmarks that
ran are replaced; everything outside the markers is left as it is. Each block ends with the
time and load of its measurement (the numbers are only comparable under the same load).

    python bench/run_all.py [--quick] [--out docs/performance.md | --no-write]
                            [--only steps,model,...,graph,sil-targets] [--repeat 3]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import datetime as _dt
import json
import os
from pathlib import Path
import platform
import subprocess
import sys
import tempfile
import time
from typing import Any

from _util import table, time_calls
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
__all__ = ['busy_processes', 'machine_facts', 'main', 'step_costs']

#: name -> (script, full arguments, --quick arguments)
COMPONENTS: dict[str, tuple[str, list[str], list[str]]] = {
    'model': ('bench_model.py', [], ['-n', '2000']),
    'plant': ('bench_plant.py', ['--seconds', '10'], ['--seconds', '5']),
    'controller': ('bench_controller.py', [], ['-n', '2000']),
    'fuzzy': ('bench_fuzzy.py', [], ['--n', '5000']),
    'recorder': ('bench_recorder.py', ['--seconds', '10'], ['--seconds', '5']),
    'analysis': ('bench_analysis.py', ['--seconds', '100'], ['--seconds', '20']),
}


def machine_facts() -> dict[str, Any]:
    """Cores, CPU model, memory, kernel, Python, load average."""
    model = platform.processor() or '?'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    mem = '?'
    try:
        for line in Path('/proc/meminfo').read_text().splitlines():
            if line.startswith('MemTotal'):
                mem = f'{int(line.split()[1]) / 2 ** 20:.1f} GiB'
    except OSError:
        pass
    return {'nproc': os.cpu_count(), 'cpu': model, 'memory': mem,
            'kernel': platform.release(), 'python': platform.python_version(),
            'load': os.getloadavg()}


def _cpu_ticks() -> dict[int, tuple[int, str]]:
    out = {}
    for d in os.listdir('/proc'):
        if not d.isdigit():
            continue
        try:
            text = Path(f'/proc/{d}/stat').read_text()
        except OSError:
            continue
        name = text[text.index('(') + 1:text.rindex(')')]
        try:
            argv = Path(f'/proc/{d}/cmdline').read_bytes().split(b'\0')
            words = [Path(a.decode(errors='replace')).name for a in argv[:3] if a]
            if words:
                name = ' '.join(words)[:40]
        except OSError:
            pass
        fields = text.rsplit(')', 1)[1].split()
        out[int(d)] = (int(fields[11]) + int(fields[12]), name)
    return out


def busy_processes(seconds: float = 2.0, threshold: float = 5.0) -> list[tuple[str, float]]:
    """Other processes using more than ``threshold`` % of a core over ``seconds``."""
    mine = {os.getpid()}
    a = _cpu_ticks()
    time.sleep(seconds)
    b = _cpu_ticks()
    tck = os.sysconf('SC_CLK_TCK')
    busy: dict[str, float] = {}
    for pid, (ticks, name) in b.items():
        if pid in mine or pid not in a:
            continue
        pct = 100.0 * (ticks - a[pid][0]) / tck / seconds
        if pct > 0:
            busy[name] = busy.get(name, 0.0) + pct
    return sorted(((n, p) for n, p in busy.items() if p >= threshold), key=lambda x: -x[1])


def step_costs(n: int = 3000) -> dict[str, np.ndarray]:
    """The step costs the targets table names, per call [us]."""
    from crane_ros.control.bhsmc import TUNED_GAINS
    from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner
    from crane_ros.control.pipeline import Controller, ControllerConfig
    from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
    from crane_ros.plant import model
    from crane_ros.plant.model import CraneParams
    from crane_ros.plant.simulator import PlantConfig, PlantSim

    p = CraneParams()
    run = simulate(make_controller('afbhsmc'), paper_initial_state(), 2.0,
                   setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0})])
    xs = [x.tolist() for x in run.x]
    m = len(xs)
    x0 = run.x[m // 4]
    sim = PlantSim(p, PlantConfig(initial_state=tuple(x0[:6]),
                                  initial_velocity=tuple(x0[6:])))
    sim.set_command(0, run.u[m // 4])
    k = [0]

    def plant_step() -> None:
        sim.set_command(sim.stamp_ns, run.u[m // 4])
        sim.advance()
        k[0] += 1
        if k[0] % 500 == 0:   # stay near the recorded state
            sim.x = run.x[m // 4].copy()

    out = {'plant step (PlantSim.advance: RK4 + checks)': time_calls(plant_step, n),
           'model.step (RK4 1 ms)': time_calls(lambda: model.step(x0, run.u[m // 4], 1e-3, p),
                                               n)}
    for ctype in ('bhsmc', 'afbhsmc', 'lqr'):
        lam = list(TUNED_GAINS.lambda1) if ctype == 'afbhsmc' else None
        state: dict[str, Any] = {'i': 0, 'ctl': None}

        def ctl_step(ctype=ctype, la=lam, state=state) -> None:
            k = state['i'] % m
            if k == 0:   # replay from the start with a fresh controller (integral states)
                state['ctl'] = Controller(ControllerConfig(controller_type=ctype),
                                          TUNED_GAINS, p)
                state['ctl'].push_setpoint(0, {0: 10.0, 1: 10.0, 2: 15.0})
            state['ctl'].step(k * 1_000_000, xs[k], la)
            state['i'] += 1
        out[f'controller step ({ctype}: Controller.step)'] = time_calls(ctl_step, n)
    tuner = FuzzyTuner(FuzzyParams())
    rng = np.random.default_rng(0)
    ins = [(tuple(rng.normal(size=3)), tuple(rng.normal(size=3))) for _ in range(256)]
    j = [0]

    def tuner_step() -> None:
        e, de = ins[j[0] % 256]
        tuner.step(e, de)
        j[0] += 1
    out['tuner step (FuzzyTuner.step)'] = time_calls(tuner_step, n)
    return out


def _run_script(script: str, args: list[str], timeout: float) -> str:
    t = time.monotonic()
    try:
        res = subprocess.run([sys.executable, str(HERE / script), *args], capture_output=True,
                             text=True, timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return f'*{script} timed out after {timeout:.0f} s*'
    text = res.stdout.strip()
    if res.returncode != 0:
        text += f'\n\n*{script} failed ({res.returncode}):*\n```\n{res.stderr[-1500:]}\n```'
    return text + f'\n\n*({script} {" ".join(args)}: {time.monotonic() - t:.0f} s)*'


def _targets(costs: dict[str, np.ndarray], graph: dict[str, Any] | None) -> str:
    def ok(good: bool) -> str:
        return 'yes' if good else '**no**'

    rows = []
    limits = {'plant step': 100.0, 'controller step (afbhsmc': 150.0, 'tuner step': 30.0}
    for name, us in costs.items():
        for prefix, lim in limits.items():
            if name.startswith(prefix):
                p50 = float(np.percentile(us, 50))
                rows.append(f'| {name} p50 | {p50:.1f} us | <= {lim:.0f} us | {ok(p50 <= lim)} |')
    if graph:
        rt = graph.get('realtime')
        if rt:
            cpu = sum(p['cpu_pct'] for p in rt['procs'].values()) / 100
            rows += [
                f"| real time: mean rate | {rt['rate_hz']:.1f} Hz | >= 999 Hz | "
                f"{ok(rt['rate_hz'] >= 999)} |",
                f"| real time: period p99 | {rt['period_p99_ms']:.3f} ms | <= 1.1 ms | "
                f"{ok(rt['period_p99_ms'] <= 1.1)} |",
                f"| real time: late commands | {rt['late_pct']:.3f} % | <= 0.1 % | "
                f"{ok(rt['late_pct'] <= 0.1)} |",
                f'| real time: total CPU (graph + launcher) | {cpu:.2f} cores | <= 1.2 cores | '
                f'{ok(cpu <= 1.2)} |',
            ]
        reps = graph.get('lockstep')
        if reps:
            full = float(np.median([r['full']['rate_hz'] for r in reps]))
            ratio = float(np.median([r['full']['rate_hz'] / r['echo']['rate_hz']
                                     for r in reps]))
            rows += [f'| lock-step: full graph with recording | {full:.0f} steps/s | >= 2000 | '
                     f'{ok(full >= 2000)} |',
                     f'| lock-step: full / bare echo graph | {ratio:.2f} | >= 0.75 | '
                     f'{ok(ratio >= 0.75)} |']
    rows.append('| RSS growth over 10 min (bench/soak.py, not run here) | see the soak '
                'section | < 5 % | - |')
    return table(['target', 'measured', 'target', 'met'], rows)


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--quick', action='store_true', help='shorter runs (noisier numbers)')
    ap.add_argument('--out', type=Path, default=ROOT / 'docs' / 'performance.md')
    ap.add_argument('--no-write', action='store_true', help='print only')
    ap.add_argument('--only', default='',
                    help='comma-separated subset of: steps,' + ','.join(COMPONENTS)
                         + ',graph,sil-targets')
    ap.add_argument('--repeat', type=int, default=3, help='lock-step graph repeats')
    ap.add_argument('--realtime-seconds', type=float, default=None)
    ap.add_argument('--lockstep-seconds', type=float, default=None)
    ap.add_argument('--priority', type=int, default=0,
                    help='graph benchmark: also run it with CRANE_SCHED_PRIORITY=N (SCHED_FIFO)')
    return ap.parse_args(argv)


def _component_sections(args: argparse.Namespace, wanted: Callable[[str], bool],
                        costs: dict[str, np.ndarray]) -> list[tuple[str, str]]:
    """Step costs (into ``costs``) and the component benchmarks' tables, each stamped."""
    sections: list[tuple[str, str]] = []
    if wanted('steps'):
        costs.update(step_costs(2000 if args.quick else 5000))
        rows = [f'| {k} | {np.percentile(v, 50):.1f} | {np.percentile(v, 99):.1f} | '
                f'{v.max():.0f} |' for k, v in costs.items()]
        sections.append(('steps', _stamped(table(['step', 'p50 [us]', 'p99 [us]', 'max [us]'],
                                                 rows))))
    for name, (script, full, quick) in COMPONENTS.items():
        if wanted(name):
            print(f'running {script} ...', file=sys.stderr, flush=True)
            text = _run_script(script, quick if args.quick else full, 900)
            sections.append((name, _stamped(text)))
    return sections


def _graph_sections(args: argparse.Namespace) -> tuple[list[tuple[str, str]], Any]:
    """bench_graph.py at normal priority (and ``--priority``); its tables and raw numbers."""
    sections: list[tuple[str, str]] = []
    graph = None
    rt_s = args.realtime_seconds or (20.0 if args.quick else 60.0)
    ls_s = args.lockstep_seconds or (10.0 if args.quick else 20.0)
    for prio in ([0, args.priority] if args.priority else [0]):
        print(f'running bench_graph.py (priority {prio}) ...', file=sys.stderr, flush=True)
        with tempfile.TemporaryDirectory() as d:
            js = Path(d) / 'graph.json'
            text = _run_script('bench_graph.py', [
                '--realtime-seconds', str(rt_s), '--lockstep-seconds', str(ls_s),
                '--repeat', str(1 if args.quick else args.repeat), '--json', str(js),
                '--priority', str(prio)], 1800)
            if js.is_file() and prio == 0:
                graph = json.loads(js.read_text())
        sections.append(('graph-priority' if prio else 'graph', _stamped(text)))
    return sections, graph


def _sil_targets(args: argparse.Namespace) -> str:
    """``bench_graph.py --targets``: the target table quiet and with one core busy."""
    print('running bench_graph.py --targets ...', file=sys.stderr, flush=True)
    rt_s, ls_s = ('8', '5') if args.quick else ('15', '8')
    return _run_script('bench_graph.py', ['--targets', '--realtime-seconds', rt_s,
                                          '--lockstep-seconds', ls_s], 1800)


BEGIN, END = '<!-- BEGIN table:{} -->', '<!-- END table:{} -->'


def fill_blocks(page: str, blocks: dict[str, str]) -> str:
    """``page`` with the text between each named block's markers replaced by ``blocks[name]``.

    Raises
    ------
    ValueError
        If a block's markers are missing, repeated or out of order (nothing is written then).
    """
    for name, text in blocks.items():
        begin, end = BEGIN.format(name), END.format(name)
        if page.count(begin) != 1 or page.count(end) != 1:
            raise ValueError(f'table:{name}: the page needs exactly one {begin!r} and one '
                             f'{end!r}')
        i, j = page.index(begin) + len(begin), page.index(end)
        if j < i:
            raise ValueError(f'table:{name}: {end!r} comes before {begin!r}')
        page = page[:i] + '\n' + text.strip('\n') + '\n' + page[j:]
    return page


def _machine(args: argparse.Namespace, facts: dict[str, Any], started: _dt.datetime,
             seconds: float, others: list[str], names: list[str]) -> str:
    la, lb = facts['load'], os.getloadavg()
    lines = [
        f'Last run: `python bench/run_all.py{" --quick" if args.quick else ""}'
        f'{" --only " + args.only if args.only else ""}` on {started:%Y-%m-%d %H:%M} UTC in '
        f'{seconds:.0f} s, for the tables {", ".join(names)}.', '',
        f"Machine: {facts['nproc']} cores, {facts['cpu']}, {facts['memory']} RAM, Linux "
        f"{facts['kernel']}, Python {facts['python']}, rclpy (Jazzy wheels) with "
        'rmw_fastrtps_cpp. Load average (1 min) before {:.2f}, after {:.2f}.'.format(la[0], lb[0]),
    ]
    if others:
        lines += ['', '**Other processes were running** (> 5 % of a core before or after the '
                  'benchmarks: ' + ', '.join(f'`{n}`' for n in others) + '); the numbers '
                  'include their interference.']
    else:
        lines += ['', 'No other busy processes were seen before or after the benchmarks.']
    return '\n'.join(lines)


def _stamped(text: str) -> str:
    """A block's table with the time and load of its measurement."""
    return (f'{text.rstrip()}\n\n*(measured {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M}'
            f' UTC, load average {os.getloadavg()[0]:.1f})*')


def _write(blocks: dict[str, str], out: Path) -> None:
    """Fill the blocks into the page ``out``; the prose around them is kept."""
    page = fill_blocks(out.read_text(encoding='utf-8'), blocks)
    out.write_text(page, encoding='utf-8')
    print(f'written to {out}: ' + ', '.join(f'table:{n}' for n in blocks), file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks, print their tables, fill them into the page (unless
    ``--no-write``); exit 2 when the page lacks a block's markers."""
    args = _parse_args(argv)
    only = {s.strip() for s in args.only.split(',') if s.strip()}

    def wanted(name: str) -> bool:
        return not only or name in only

    if not args.no_write:   # refuse a page without the blocks before measuring for minutes
        names = ['machine'] + [n for n in ['steps', *COMPONENTS, 'graph', 'sil-targets']
                               if wanted(n)]
        names += ['graph-priority'] if args.priority and wanted('graph') else []
        names += ['targets'] if wanted('steps') and wanted('graph') else []
        try:
            fill_blocks(args.out.read_text(encoding='utf-8'), dict.fromkeys(names, ''))
        except (OSError, ValueError) as exc:
            print(f'run_all: error: {exc}', file=sys.stderr)
            return 2
    facts = machine_facts()
    started = _dt.datetime.now(_dt.timezone.utc)
    busy_before = busy_processes()
    t0 = time.monotonic()
    costs: dict[str, np.ndarray] = {}
    blocks = dict(_component_sections(args, wanted, costs))
    graph = None
    if wanted('graph'):
        more, graph = _graph_sections(args)
        blocks.update(more)
    if wanted('sil-targets'):
        blocks['sil-targets'] = _stamped(_sil_targets(args))
    if costs and graph:
        blocks['targets'] = _stamped(_targets(costs, graph))
    others = sorted({n for n, _ in busy_before + busy_processes()})
    blocks = {'machine': _machine(args, facts, started, time.monotonic() - t0, others,
                                  sorted(blocks)), **blocks}
    for name, text in blocks.items():
        print(f'\n{BEGIN.format(name)}\n{text}\n{END.format(name)}')
    if not args.no_write:
        try:
            _write(blocks, args.out)
        except ValueError as exc:
            print(f'run_all: error: {exc}', file=sys.stderr)
            return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
