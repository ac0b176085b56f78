"""The live view's options of ``crane-sil run`` / ``up``, and ``crane-sil layout``.

``--live`` (``up``: on unless ``--no-live``) adds the node ``crane_live`` to the graph: a
Foxglove WebSocket server (``ws://127.0.0.1:8765`` by default) serving the graph's topics in
the bag's schemas (:mod:`crane_ros.live`). ``crane-sil layout`` prints where the shipped
Foxglove layout is (``--out FILE``: writes a copy), since an editable install keeps it in the
source tree, not under the environment's ``share/``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import socket
import sys

from crane_ros.runconfig import paths

__all__ = ['LAYOUT_FILE', 'add_live_options', 'cmd_layout', 'layout_path', 'live_params',
           'register']

#: The shipped Foxglove layout, relative to the config directory.
LAYOUT_FILE = Path('foxglove') / 'crane_layout.json'


def add_live_options(p: argparse.ArgumentParser) -> None:
    """``--live`` / ``--no-live``, ``--live-host``, ``--live-port``, ``--live-rate``."""
    from crane_ros.live.config import LiveParams
    d = LiveParams()
    p.add_argument('--live', action=argparse.BooleanOptionalAction, default=None,
                   help='serve the running graph to Foxglove over WebSocket (default: on for '
                        'up, off for run)')
    p.add_argument('--live-host', default=d.host, metavar='ADDR',
                   help=f'address the live view listens on (default {d.host}; another lets '
                        'anyone on that network watch and command the crane)')
    p.add_argument('--live-port', type=int, default=d.port, metavar='PORT',
                   help=f'TCP port of the live view (default {d.port})')
    p.add_argument('--live-rate', type=float, default=d.rate, metavar='HZ',
                   help=f'the 1 kHz topics are sent at most this often (default {d.rate:g} Hz)')


def live_params(args: argparse.Namespace, *, default: bool) -> object | None:
    """The live view's :class:`~crane_ros.live.config.LiveParams`, or None (off).

    Raises
    ------
    ValueError
        Naming the option: a bad value, or a port that is already in use.
    """
    from crane_ros.live.config import LiveParams
    from crane_ros.parameters.fields import ParameterError

    live = args.live if args.live is not None else default
    if not live:
        return None
    try:
        params = LiveParams(host=args.live_host, port=args.live_port, rate=args.live_rate)
    except ParameterError as exc:
        option = {'host': '--live-host', 'port': '--live-port', 'rate': '--live-rate'}
        name = next((o for k, o in option.items() if f"'{k}'" in str(exc)), '--live')
        raise ValueError(f'{name}: {exc}') from None
    _check_free(params.host, params.port)
    return params


def _check_free(host: str, port: int) -> None:
    """Refuse a port something already listens on (before the graph starts)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise ValueError(f'--live-host: cannot resolve {host!r}: {exc}') from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as exc:
            raise ValueError(f'--live-port: cannot listen on {host}:{port} ({exc.strerror}); '
                             'give another --live-port, or --no-live') from None


# ----------------------------------------------------------------------------- layout

def layout_path() -> Path:
    """The shipped Foxglove layout (``config/foxglove/crane_layout.json``).

    Raises
    ------
    FileNotFoundError
        If it is not installed.
    """
    path = paths.config_dir() / LAYOUT_FILE
    if not path.is_file():
        raise FileNotFoundError(f'the Foxglove layout is not installed: no {path}')
    return path


def cmd_layout(args: argparse.Namespace) -> int:
    """``crane-sil layout``: print the layout's path, or write a copy with ``--out``."""
    try:
        path = layout_path()
    except FileNotFoundError as exc:
        print(f'crane-sil: error: {exc}', file=sys.stderr)
        return 1
    if args.out is None:
        print(path)
        return 0
    out = Path(args.out)
    if out.is_dir():
        out = out / path.name
    try:
        shutil.copyfile(path, out)
    except OSError as exc:
        print(f'crane-sil: error: cannot write {out}: {exc}', file=sys.stderr)
        return 1
    print(out)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``layout`` to the crane-sil parser."""
    p = subparsers.add_parser(
        'layout', help='print the path of the shipped Foxglove layout (or write a copy)',
        description='Print the path of the shipped Foxglove layout (3D scene, plots of the '
                    'joints against their reference, swing, efforts, lambda1, node health, a '
                    'setpoint Publish panel), for Foxglove\'s "Layout > Import from file"; '
                    'it works on a bag and on the live view of "crane-sil up" alike. With '
                    '--out FILE (or a directory) write a copy there instead.')
    p.add_argument('--out', type=Path, metavar='FILE', help='write a copy to FILE')
    p.set_defaults(func=cmd_layout)
