"""Benchmark: bag writer throughput, this tree against another tree's, alternated in one run.

Each round writes the same synthetic 1 kHz contract mix (joint states, swing states, effort
command, clock, payload, lambda1, reference, surfaces: CDR bytes made once) through
:class:`crane_ros.bag.writer.BagWriter` of each tree (a child process per measurement, with
that tree first on ``PYTHONPATH``), and once through the ``mcap`` package's public
``Writer.add_message`` and through this tree's
:class:`crane_ros.bag.mcap_file.ChunkedMcapWriter` with the same calls (the file layer alone,
without the bag writer's stamp parsing and counts). Rounds alternate the variants, so
machine load affects all alike; the table gives the median per variant and its ratio to
this tree.

    python bench/bench_bag_writer.py [--old DIR] [--messages 200000] [--rounds 5]
                                     [--compression zstd]

``--old`` is a source tree holding another ``crane_ros`` package, e.g. one made with
``git worktree add /tmp/old <commit>`` or ``git archive <commit> | tar -x -C /tmp/old``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent


def _mix(n: int) -> list[tuple[str, bytes]]:
    """``n`` messages of the contract topics in the order a 1 kHz graph sends them."""
    from crane_ros.contract import cdr, names
    act, sw = names.ACTUATED_JOINTS, names.SWING_JOINTS
    one = [
        (names.TOPIC_CLOCK, cdr.clock(1_000_000)),
        (names.TOPIC_JOINT_STATES, cdr.joint_state(1_000_000, act, [1.0, 2.0, 3.0],
                                                   [0.1, 0.2, 0.3], [10.0, 20.0, 30.0])),
        (names.TOPIC_SWING_STATES, cdr.joint_state(1_000_000, sw, [0.01, 0.02, 0.0],
                                                   [0.0, 0.0, 0.0])),
        (names.TOPIC_EFFORT_COMMAND, cdr.joint_state(1_000_000, act, (), (), [1.0, 2.0, 3.0])),
        (names.TOPIC_PAYLOAD, cdr.point_stamped(1_000_000, (1.0, 2.0, 10.0))),
        (names.TOPIC_LAMBDA1, cdr.vector3_stamped(1_000_000, (1.0, 2.0, 3.0))),
        (names.TOPIC_REFERENCE, cdr.joint_state(1_000_000, act, [1.0, 2.0, 3.0],
                                                [0.0, 0.0, 0.0])),
        (names.TOPIC_SURFACES, cdr.float64_multi_array([0.1] * 9, [('surface', 3, 9),
                                                                   ('axis', 3, 3)])),
    ]
    return [one[k % len(one)] for k in range(n)]


def _child(variant: str, n: int, compression: str) -> dict[str, object]:
    """One measurement in this process: write ``n`` messages, close; times [s]."""
    from mcap.writer import CompressionType, Writer

    import crane_ros
    from crane_ros.bag.recording import contract_qos
    from crane_ros.bag.writer import BagWriter
    from crane_ros.contract import names
    if variant == 'file-writer':   # not in an old tree: imported only where measured
        from crane_ros.bag.mcap_file import ChunkedMcapWriter
    msgs = _mix(n)
    with tempfile.TemporaryDirectory() as d:
        t0, c0 = time.perf_counter(), time.process_time()
        if variant == 'file-writer':
            with open(Path(d) / 'ours.mcap', 'wb') as f:
                cw = ChunkedMcapWriter(f, compression=compression)
                cw.start(profile='ros2', library='bench')
                sid = cw.register_schema('s', 'ros2msg', b'')
                ids = {t: cw.register_channel(t, 'cdr', sid) for t in names.TOPIC_TYPES}
                for k, (topic, data) in enumerate(msgs):
                    cw.add(ids[topic], k, 10**18 + k, k, data)
                cw.finish()
        elif variant == 'mcap-writer':
            kinds = {'none': CompressionType.NONE, 'lz4': CompressionType.LZ4,
                     'zstd': CompressionType.ZSTD}
            with open(Path(d) / 'plain.mcap', 'wb') as f:
                w = Writer(f, compression=kinds[compression])
                w.start(profile='ros2', library='bench')
                sid = w.register_schema('s', 'ros2msg', b'')
                ids = {t: w.register_channel(t, 'cdr', sid) for t in names.TOPIC_TYPES}
                for k, (topic, data) in enumerate(msgs):
                    w.add_message(ids[topic], 10**18 + k, data, k, k)
                w.finish()
        else:
            bag = BagWriter(Path(d) / 'bag', compression=compression, flush_interval=0.0)
            for t, msgtype in names.TOPIC_TYPES.items():
                bag.add_topic(t, msgtype, contract_qos(t))
            for k, (topic, data) in enumerate(msgs):
                bag.write(topic, data, 10**18 + k)
            bag.close()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {'variant': variant, 'wall_s': wall, 'cpu_s': cpu, 'n': n,
            'crane_ros': str(Path(crane_ros.__file__).parent.parent)}


def _measure(tree: Path, variant: str, n: int, compression: str) -> dict[str, object]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, __file__, '--child', variant, '--messages', str(n),
                          '--compression', compression], env=env, cwd=tree,
                         capture_output=True, text=True, check=True)
    res: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    if Path(str(res['crane_ros'])).resolve() != tree.resolve():
        raise RuntimeError(f'{variant}: imported crane_ros from {res["crane_ros"]}, not {tree}')
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--old', type=Path, help='another source tree to compare with')
    ap.add_argument('--messages', type=int, default=200_000)
    ap.add_argument('--rounds', type=int, default=5)
    ap.add_argument('--compression', default='zstd', choices=['none', 'lz4', 'zstd'])
    ap.add_argument('--child', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.child, args.messages, args.compression)))
        return 0
    variants = [('this tree', ROOT, 'bag-writer')]
    if args.old:
        variants.append((f'old tree ({args.old})', args.old, 'bag-writer'))
    # the file layer alone, ours and the library's, the same calls (no BagWriter bookkeeping)
    variants.append(('file layer: ChunkedMcapWriter.add', ROOT, 'file-writer'))
    variants.append(('file layer: mcap Writer.add_message', ROOT, 'mcap-writer'))
    rates: dict[str, list[float]] = {name: [] for name, _, _ in variants}
    cpu: dict[str, list[float]] = {name: [] for name, _, _ in variants}
    for _ in range(args.rounds):
        for name, tree, variant in variants:
            r = _measure(tree, variant, args.messages, args.compression)
            rates[name].append(args.messages / float(str(r['wall_s'])))
            cpu[name].append(float(str(r['cpu_s'])) * 1e6 / args.messages)
    base = statistics.median(rates['this tree'])
    print(f'Bag writer: {args.messages} messages of the contract mix, {args.compression}, '
          f'{args.rounds} alternated rounds; load average at the end '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n')
    base_cpu = min(cpu['this tree'])
    print('| writer | msgs/s (median) | min-max | CPU per message [us], median | least | '
          'throughput vs this tree | least CPU vs this tree |')
    print('|---|---|---|---|---|---|---|')
    for name, _, _ in variants:
        med = statistics.median(rates[name])
        print(f'| {name} | {med:.0f} | {min(rates[name]):.0f}-{max(rates[name]):.0f} | '
              f'{statistics.median(cpu[name]):.2f} | {min(cpu[name]):.2f} | '
              f'{med / base:.2f} | {min(cpu[name]) / base_cpu:.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
