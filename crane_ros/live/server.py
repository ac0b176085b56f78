"""The Foxglove WebSocket server of the live view (``foxglove-sdk``), with the bag's schemas.

One channel per served topic, as the recorder writes it: schema name ``pkg/msg/Type``,
schema encoding ``ros2msg`` with the full definition
(:func:`crane_ros.bag.msgdefs.message_definition`), message encoding ``cdr``, the same bytes
the publisher wrote. So the shipped layout (``config/foxglove/crane_layout.json``) shows a
running graph and a bag alike. Each channel's metadata says how it is sent (``decimation``:
``none`` or at most N Hz, ``source_rate``). Clients may publish (capability
``clientPublish``, encodings ``cdr`` and ``json``): see :mod:`crane_ros.live.client_input`.
Each client has its own bounded queue in the server (``client_backlog`` messages; a slow or
stalled client loses its oldest).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from crane_ros.bag.msgdefs import message_definition
from crane_ros.contract import names
from crane_ros.live.client_input import ClientInput, ENCODINGS
from crane_ros.live.config import DECIMATED_TOPICS, LiveParams

__all__ = ['SERVER_NAME', 'LiveServer', 'channel_metadata']

#: ``name`` in the server's ``serverInfo``.
SERVER_NAME = 'crane_ros'


def channel_metadata(topic: str, params: LiveParams) -> dict[str, str]:
    """How ``topic`` is sent, as channel metadata (strings)."""
    if topic in DECIMATED_TOPICS:
        return {'decimation': f'at most {params.rate:g} Hz of wall time: the first message '
                              f'at least {1e3 / params.rate:g} ms after the last one sent',
                'source_rate': '1 kHz', 'type': names.TOPIC_TYPES[topic]}
    return {'decimation': 'none: every message', 'type': names.TOPIC_TYPES[topic]}


class LiveServer:
    """The WebSocket server and its channels.

    Parameters
    ----------
    params
        Host, port, per-client backlog, decimation rate (for the metadata).
    topics
        Topics to serve (contract topics; a type whose definition is not installed is left
        out and named in :attr:`missing`).
    listener
        The clients' input (setpoints).

    Raises
    ------
    OSError
        If the server cannot listen on ``host:port`` (the SDK's error as text).
    """

    def __init__(self, params: LiveParams, topics: Iterable[str], listener: ClientInput):
        import foxglove
        from foxglove.websocket import Capability

        self.params = params
        self.context = foxglove.Context()
        self.channels: dict[str, Any] = {}
        self.missing: list[str] = []
        for topic in topics:
            msgtype = names.TOPIC_TYPES[topic]
            try:
                definition = message_definition(msgtype)
            except LookupError:
                self.missing.append(topic)
                continue
            schema = foxglove.Schema(name=msgtype, encoding='ros2msg',
                                     data=definition.encode('utf-8'))
            self.channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding='cdr', context=self.context,
                metadata=channel_metadata(topic, params))
        try:
            self.server: Any = foxglove.start_server(
                name=SERVER_NAME, host=params.host, port=params.port,
                capabilities=[Capability.ClientPublish], supported_encodings=list(ENCODINGS),
                server_listener=listener, context=self.context,
                message_backlog_size=params.client_backlog)
        except Exception as exc:   # the SDK raises its own error type
            for ch in self.channels.values():
                ch.close()
            raise OSError(f'cannot listen on {params.host}:{params.port}: {exc}') from None
        self.port = int(self.server.port)

    def send(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Log one message on its channel (dropped by the SDK when no client subscribed)."""
        channel = self.channels.get(topic)
        if channel is not None:
            channel.log(data, log_time=log_time_ns)

    def status(self, text: str, warning: bool = False) -> None:
        """Show ``text`` to every connected client (the app's problems list)."""
        from foxglove import StatusLevel
        self.server.publish_status(text, StatusLevel.Warning if warning else StatusLevel.Info)

    def stop(self) -> None:
        """Stop the server and close the channels; idempotent."""
        server, self.server = getattr(self, 'server', None), None
        if server is not None:
            server.stop()
        for ch in self.channels.values():
            ch.close()
        self.channels = {}
