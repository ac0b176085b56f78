"""Parameters of ``crane_live`` (defaults equal ``config/live.yaml``) and what it serves."""

from __future__ import annotations

import dataclasses
import ipaddress

from crane_ros.contract import names
from crane_ros.parameters.fields import ParameterError, require_positive

__all__ = ['DECIMATED_TOPICS', 'LiveParams', 'is_loopback', 'served_topics']

#: The 1 kHz topics: sent at most ``rate`` times a second each. Every other topic (the scene
#: at its own 40 Hz, targets, setpoints, faults, disturbance edges, ``/diagnostics``) is sent
#: whole.
DECIMATED_TOPICS: frozenset[str] = names.DEEP_PUBLISHER_TOPICS


def served_topics() -> tuple[str, ...]:
    """Every contract topic (the recorder's, :data:`crane_ros.contract.names.ALL_TOPICS`)."""
    return names.ALL_TOPICS


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) only listens on this machine."""
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclasses.dataclass(frozen=True)
class LiveParams:
    """Parameters of ``crane_live``."""

    host: str = dataclasses.field(default='127.0.0.1', metadata={
        'doc': 'address the WebSocket server listens on (not loopback: anyone on that network '
               'can watch and command the crane)'})
    port: int = dataclasses.field(default=8765, metadata={
        'doc': 'TCP port of the WebSocket server (Foxglove: ws://HOST:PORT)'})
    rate: float = dataclasses.field(default=50.0, metadata={
        'doc': 'the 1 kHz topics are sent at most this often each: the first message at least '
               '1/rate s of wall time after the last one sent [Hz]'})
    client_backlog: int = dataclasses.field(default=256, metadata={
        'doc': "messages queued per client; a slow or stalled client's oldest are dropped"})
    queue: int = dataclasses.field(default=1024, metadata={
        'doc': "messages handed from the graph's threads to the server, at most; beyond it "
               'the oldest are dropped'})

    def __post_init__(self) -> None:
        if not str(self.host).strip():
            raise ParameterError("parameter 'host' must name an address, got ''")
        if not 1 <= int(self.port) <= 65535:
            raise ParameterError(f"parameter 'port' must be in 1..65535, got {self.port!r}")
        require_positive('rate', self.rate)
        if self.rate > 1000.0:
            raise ParameterError(f"parameter 'rate' must be <= 1000 Hz (the plant's rate), "
                                 f'got {self.rate!r}')
        require_positive('client_backlog', self.client_backlog)
        require_positive('queue', self.queue)

    @property
    def url(self) -> str:
        """The address to open in Foxglove."""
        host = f'[{self.host}]' if ':' in self.host else self.host
        return f'ws://{host}:{self.port}'

    @property
    def period_ns(self) -> int:
        """Least wall time between two messages sent of a decimated topic [ns]."""
        return round(1e9 / self.rate)
