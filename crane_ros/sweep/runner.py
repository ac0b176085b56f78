"""Run the cases of a sweep on a local process pool or a Dask cluster; resumable results.

``DIR/results.csv`` gets one row per case, appended and flushed as each case finishes (a
Ctrl-C keeps every finished row). Rerunning with the same ``DIR`` skips the cases whose hash
(:func:`crane_ros.sweep.spec.case_hash`) already has a row. ``DIR/results.parquet`` is written
at the end when pyarrow is installed. Executors: ``concurrent.futures`` process pool (local,
the default) or ``dask.distributed`` (``scheduler='tcp://host:port'``, or a ``Client``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
import concurrent.futures as cf
import csv
import dataclasses
import json
import math
import multiprocessing
import os
from pathlib import Path
import sys
import time
from typing import Any, TextIO

from crane_ros.sweep.engine import CaseResult, METRIC_COLUMNS, run_case
from crane_ros.sweep.spec import Case

__all__ = [
    'BASE_COLUMNS',
    'Progress',
    'SweepResult',
    'columns',
    'read_results',
    'run_cases',
    'write_parquet',
]

#: Columns before the varied values.
BASE_COLUMNS = ('case', 'hash', 'status')
#: Columns after the metrics.
TAIL_COLUMNS = ('fault', 'worker', 'wall_s', 'seed', 'bag')


def columns(varied: Sequence[str], metric_columns: Sequence[str] = METRIC_COLUMNS
            ) -> list[str]:
    """CSV header of a sweep varying ``varied`` (with the case function's figures)."""
    return [*BASE_COLUMNS, *varied, *metric_columns, *TAIL_COLUMNS]


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return '' if value is None else str(value)


def read_results(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and rows of a results CSV (``([], [])`` if absent). A torn last line (a kill
    mid-write) is dropped."""
    path = Path(path)
    if not path.is_file():
        return [], []
    with open(path, newline='', encoding='utf-8') as f:
        reader = csv.DictReader(f)
        header = list(reader.fieldnames or [])
        rows = [r for r in reader if None not in r and all(v is not None for v in r.values())]
    return header, rows


def write_parquet(rows: Sequence[Mapping[str, str]], header: Sequence[str], path: Path
                  ) -> Path | None:
    """Write the rows as Parquet (numbers typed) when pyarrow is installed; else None."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None

    def conv(values: list[str]) -> list[Any]:
        try:
            return [float(v) if v != '' else None for v in values]
        except ValueError:
            return values
    table = pa.table({h: conv([r.get(h, '') for r in rows]) for h in header})
    pq.write_table(table, path)
    return Path(path)


class Progress:
    """Cases done / total, rate and ETA: a bar on a tty, plain lines otherwise."""

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None,
                 tty: bool | None = None, interval: float = 5.0, label: str = 'sweep'):
        self.total, self.done, self.skipped = total, done, done
        self.label = label
        self.faults = 0
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval = interval
        self.t0 = time.monotonic()
        self._last = -math.inf

    def text(self) -> str:
        """``done/total (pct) rate ETA``."""
        ran = self.done - self.skipped
        dt = max(time.monotonic() - self.t0, 1e-9)
        rate = ran / dt
        left = self.total - self.done
        eta = left / rate if rate > 0 else math.inf
        eta_s = '?' if not math.isfinite(eta) else (f'{eta / 60:.1f} min' if eta >= 120
                                                     else f'{eta:.0f} s')
        pct = 100.0 * self.done / self.total if self.total else 100.0
        return (f'{self.done}/{self.total} cases ({pct:.0f} %), {rate:.2f} cases/s, '
                f'ETA {eta_s}, {self.faults} not ok')

    def update(self, status: str = 'ok', force: bool = False) -> None:
        """Count one finished case and show the progress."""
        if status:
            self.done += 1
            self.faults += status != 'ok'
        now = time.monotonic()
        if self.tty:
            width = 30
            filled = int(width * self.done / self.total) if self.total else width
            self.stream.write(f'\r[{"#" * filled}{"." * (width - filled)}] {self.text()}  ')
            if self.done >= self.total:
                self.stream.write('\n')
        elif force or self.done >= self.total or now - self._last >= self.interval:
            self.stream.write(f'{self.label}: {self.text()}\n')
            self._last = now
        self.stream.flush()


@dataclasses.dataclass
class SweepResult:
    """Outcome of :func:`run_cases`."""

    results_csv: Path
    total: int
    skipped: int
    ran: int
    interrupted: bool
    rows: list[dict[str, str]]
    header: list[str]
    wall_s: float
    broken: bool = False             # a local pool process died: the sweep stopped early


def _row(case: Case, varied: Sequence[str], res: CaseResult) -> dict[str, Any]:
    row: dict[str, Any] = {'case': case.case_id, 'hash': case.hash, 'status': res.status}
    row.update({k: case.values.get(k) for k in varied})
    row.update(res.metrics)
    row.update(fault=res.fault, worker=res.worker, wall_s=round(res.wall_s, 4),
               seed=case.doc.get('seed', 0), bag=res.bag)
    return row


_Done = Iterator[tuple[Case, Any, Callable[[], CaseResult]]]
_Jobs = Sequence[tuple[Case, tuple[Any, ...]]]


def _local_futures(fn: Callable[..., CaseResult], jobs: _Jobs, workers: int, threads: bool
                   ) -> _Done:
    """Submit on a process pool (threads for subprocess-bound graph cases)."""
    ex: cf.Executor
    if threads:
        ex = cf.ThreadPoolExecutor(max_workers=workers)
    else:
        ctx = multiprocessing.get_context('fork' if sys.platform.startswith('linux')
                                          else 'spawn')
        ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    futs = {ex.submit(fn, *args): case for case, args in jobs}
    try:
        for fut in cf.as_completed(futs):
            yield futs[fut], fut, fut.result
    finally:
        for f in futs:
            f.cancel()
        ex.shutdown(wait=True, cancel_futures=True)


def _dask_futures(fn: Callable[..., CaseResult], jobs: _Jobs, client: Any) -> _Done:
    from distributed import as_completed

    futs = {}
    for case, args in jobs:
        fut = client.submit(fn, *args, key=f'crane-case-{case.index}-{case.hash}', pure=False)
        futs[fut.key] = (case, fut)
    try:
        for fut in as_completed([f for _, f in futs.values()]):  # type: ignore[no-untyped-call]
            case, _ = futs[fut.key]
            yield case, fut, fut.result
    finally:
        client.cancel([f for _, f in futs.values()])


def run_cases(cases: Sequence[Case], varied: Sequence[str], out_dir: Path, *,
              engine: str = 'simulate', workers: int | None = None,
              scheduler: str | Any | None = None, stream: TextIO | None = None,
              tty: bool | None = None, timeout: float | None = None,
              on_row: Callable[[dict[str, Any]], None] | None = None,
              case_fn: Callable[..., CaseResult] = run_case,
              metric_columns: Sequence[str] = METRIC_COLUMNS,
              label: str = 'sweep') -> SweepResult:
    """Run ``cases`` (skipping those already in ``out_dir/results.csv``), appending rows.

    Parameters
    ----------
    cases
        Expanded cases (:func:`crane_ros.sweep.spec.expand`).
    varied
        Varied paths (result columns).
    out_dir
        Results directory (created).
    engine
        ``simulate`` or ``graph``.
    workers
        Local pool size (default: CPU count for simulate, 1 for graph).
    scheduler
        ``tcp://host:port`` of a Dask scheduler, or a ``distributed.Client``; None: local.
    on_row
        Called with each row after it is written (tests interrupt a sweep with it).
    case_fn
        ``fn(doc, engine, out_dir, timeout, *case.extra) -> CaseResult`` (a module-level
        function: the pool and Dask pickle it by name); default :func:`run_case`.
    metric_columns
        The figures ``case_fn`` returns (the CSV columns between varied values and tail).
    label
        Name in the progress lines.

    Raises
    ------
    ValueError
        If ``results.csv`` exists with other columns (another sweep).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / 'results.csv'
    header = columns(varied, metric_columns)
    old_header, old_rows, todo = _resume(path, header, cases)
    skipped = len(cases) - len(todo)
    prog = Progress(len(cases), skipped, stream, tty, label=label)
    if skipped:
        prog.stream.write(f'{label}: {skipped} of {len(cases)} cases already in {path}: '
                          'skipped\n')
    if old_rows and path.read_bytes()[-1:] != b'\n':
        with open(path, 'a', encoding='utf-8') as f:   # a torn line: end it
            f.write('\n')
    t0 = time.monotonic()
    sink = _Sink(varied, prog, list(old_rows), on_row, metric_columns)
    interrupted = False
    jobs = _jobs(todo, engine, out_dir, timeout)
    new_file = not old_header
    with open(path, 'a', newline='', encoding='utf-8') as f:
        writer = csv.DictWriter(f, fieldnames=header)
        if new_file:
            writer.writeheader()
            f.flush()
        if not todo:
            prog.update('', force=True)
        own_client = None
        try:
            it, own_client = _executor(jobs, engine, workers, scheduler, case_fn)
            sink.take(it, writer, f)
        except KeyboardInterrupt:
            interrupted = True
            prog.stream.write(f'\n{label}: interrupted: {sink.ran} cases done in this run, '
                              f'{len(sink.rows)} rows kept in {path}\n')
        finally:
            if own_client is not None:
                own_client.close()
    write_parquet(sink.rows, header, out_dir / 'results.parquet')
    return SweepResult(path, len(cases), skipped, sink.ran, interrupted, sink.rows, header,
                       time.monotonic() - t0, sink.broken)


def _resume(path: Path, header: list[str], cases: Sequence[Case]
            ) -> tuple[list[str], list[dict[str, str]], list[Case]]:
    """The rows already in ``path`` and the cases that have none (equal random draws: equal
    hashes, so each row covers one case of its hash)."""
    old_header, old_rows = read_results(path)
    if old_header and old_header != header:
        raise ValueError(f'{path} has other columns (another sweep?): use another --out')
    done = Counter(r['hash'] for r in old_rows)
    todo = []
    for c in cases:
        if done[c.hash] > 0:
            done[c.hash] -= 1
        else:
            todo.append(c)
    return old_header, old_rows, todo


def _executor(jobs: _Jobs, engine: str, workers: int | None, scheduler: str | Any | None,
              fn: Callable[..., CaseResult] = run_case) -> tuple[_Done, Any]:
    """The cases as they finish, and the Dask client this sweep opened (None: none to close)."""
    if jobs and scheduler is not None:
        if isinstance(scheduler, str):
            from distributed import Client
            client = Client(scheduler)  # type: ignore[no-untyped-call]
            return _dask_futures(fn, jobs, client), client
        return _dask_futures(fn, jobs, scheduler), None
    if jobs:
        n = workers or (1 if engine == 'graph' else (os.cpu_count() or 1))
        return _local_futures(fn, jobs, max(1, min(n, len(jobs))),
                              threads=engine == 'graph'), None
    return iter(()), None


def _jobs(todo: Sequence[Case], engine: str, out_dir: Path, timeout: float | None
          ) -> list[tuple[Case, tuple[Any, ...]]]:
    """The arguments of the case function per case (a graph case gets its own directory)."""
    if engine == 'graph':
        return [(c, (c.doc, engine, str((out_dir / 'cases' / c.case_id).resolve()), timeout,
                     *c.extra)) for c in todo]
    return [(c, (c.doc, engine, None, None, *c.extra) if c.extra else (c.doc, engine))
            for c in todo]


class _Sink:
    """Writes each finished case as a row (flushed), counts them, reports progress."""

    def __init__(self, varied: Sequence[str], prog: Progress, rows: list[dict[str, str]],
                 on_row: Callable[[dict[str, Any]], None] | None,
                 metric_columns: Sequence[str] = METRIC_COLUMNS) -> None:
        self.varied, self.prog, self.rows, self.on_row = varied, prog, rows, on_row
        self.metric_columns = metric_columns
        self.ran = 0
        self.broken = False

    def take(self, it: _Done, writer: csv.DictWriter[str], f: TextIO) -> None:
        for case, _, result in it:
            try:
                res = result()
            except cf.process.BrokenProcessPool:
                # a pool process died (killed, out of memory, Ctrl-C in it): the cases
                # still pending never ran, so none of them gets a row; a rerun resumes
                self.broken = True
                self.prog.stream.write(f'\n{self.prog.label}: a worker process died; the '
                                       'cases not yet done have no row (rerun to resume)\n')
                break
            except Exception as exc:  # a case that fails on its worker is a row too
                res = CaseResult('error', dict.fromkeys(self.metric_columns, math.nan),
                                 f'{type(exc).__name__}: {exc}')
            row = _row(case, self.varied, res)
            writer.writerow({k: _cell(v) for k, v in row.items()})
            f.flush()
            self.rows.append({k: _cell(v) for k, v in row.items()})
            self.ran += 1
            self.prog.update(res.status)
            if self.on_row is not None:
                self.on_row(row)


def iter_numbers(rows: Iterable[Mapping[str, str]], key: str) -> list[float]:
    """Column ``key`` as floats (NaN for empty / text cells)."""
    out = []
    for r in rows:
        try:
            out.append(float(r.get(key, '') or 'nan'))
        except ValueError:
            out.append(math.nan)
    return out
